"""Tests of autofdp.animate.highlevel: the bundled profiles, their provenance, and the blend
arithmetic."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import profile_stream

from autofdp.animate.fapfile import FapStream, read_fap
from autofdp.animate.highlevel import ProfileError, bundled_path, expand_highlevel, load_profiles

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus" / "fap"

# Jiang, Pu, Zhang 2005: joy at full intensity; every other FAP is 0.
JOY = {3: 11, 4: -69, 5: 7, 6: 34, 7: 34, 8: -69, 9: -69, 10: 7, 11: 7, 12: 119, 13: 119,
       19: 101, 20: 101, 21: 50, 22: 50, 41: 75, 42: 75, 51: -67, 52: 7, 53: 34, 54: 34,
       55: -67, 56: -67, 57: 7, 58: 7, 59: 119, 60: 119}
JOY_ID, SADNESS, ANGER, FEAR, DISGUST, SURPRISE = 1, 2, 3, 4, 5, 6
NOT_EXPRESSION = [*range(23, 31), 48, 49, 50]  # eyeballs, pupils, head


@pytest.fixture(scope="module")
def expressions():
    return load_profiles(kind="expression")


@pytest.fixture(scope="module")
def visemes():
    return load_profiles(kind="viseme")


def stream_with(n_frames: int = 1, *, expression=None, viseme=None, low=None) -> FapStream:
    """A stream of identical frames with the given FAP 2 / FAP 1 fields and low-level FAPs."""
    stream = profile_stream(low or {}, n_frames=n_frames)
    if expression is not None:
        stream.expression = np.tile(np.asarray(expression), (n_frames, 1))
        stream.mask[:, 2] = True
    if viseme is not None:
        stream.viseme = np.tile(np.asarray(viseme), (n_frames, 1))
        stream.mask[:, 1] = True
    return stream


# ----------------------------------------------------------------------------------------------
# Bundled profiles


def test_joy_is_exactly_the_papers_profile(expressions):
    expected = np.zeros(69)
    for fap, value in JOY.items():
        expected[fap] = value
    assert np.array_equal(expressions[JOY_ID], expected)


def test_bundled_tables_define_every_id(expressions, visemes):
    assert sorted(expressions) == [1, 2, 3, 4, 5, 6]
    assert sorted(visemes) == list(range(1, 15))
    for profile in [*expressions.values(), *visemes.values()]:
        assert profile.shape == (69,) and (profile[:3] == 0).all()
        assert np.any(profile != 0)


def test_expressions_follow_the_archetypes(expressions):
    # FAP sets and directions of Raouzaiou et al. 2002, signs per autofdp/data/fap_table.csv.
    e = expressions
    assert (e[SADNESS][[31, 32]] > 0).all()  # inner brows up
    assert (e[SADNESS][[19, 20]] > 0).all()  # top eyelids a little closed
    assert (e[SADNESS][[12, 13, 59, 60]] < 0).all()  # mouth corners down
    assert (e[SURPRISE][31:37] > 0).all()  # all brows up
    assert e[SURPRISE][3] > 0 and (e[SURPRISE][[19, 20]] < 0).all()  # jaw open, eyes wide
    assert (e[ANGER][31:37] < 0).all() and (e[ANGER][[37, 38]] > 0).all()  # brows down, squeezed
    assert (e[ANGER][[5, 52]] > 0).all()  # bottom lip pressed up
    assert (e[FEAR][[31, 32]] > 0).all() and (e[FEAR][[37, 38]] > 0).all()
    assert (e[FEAR][[19, 20]] < 0).all() and e[FEAR][3] > 0
    assert (e[DISGUST][[4, 51]] < 0).all() and (e[DISGUST][[61, 62]] > 0).all()
    for profile in e.values():
        assert (profile[NOT_EXPRESSION] == 0).all()


def test_expression_provenance_matches_the_corpus():
    """Every value whose source is a corpus file is what that file holds (see the CSV header)."""
    if not CORPUS.is_dir():
        pytest.skip(f"corpus not available: {CORPUS} is absent (../shared is not checked out)")
    take_b = ["fear", "disgust", "hate", "beg", "pride", "happy-for"]
    xface = {f: read_fap(CORPUS / f"xface/{f}.fap", unmasked="zero").values for f in take_b}
    speech = np.median(np.stack(list(xface.values())), axis=0)  # the shared speech track
    speech_faps = [*range(3, 19), 41, 42, *range(51, 61)]
    checked = 0
    with bundled_path("expression").open(encoding="utf-8") as handle:
        lines = [line for line in handle if line.strip() and not line.startswith("#")]
    for row in csv.DictReader(lines):
        fap, value, source = int(row["fap"]), float(row["value"]), row["source"]
        if match := re.fullmatch(r"(\S+\.fap) frame (\d+)(?: FAP (\d+))?", source):
            stream = read_fap(CORPUS / match[1])
            k = int(np.flatnonzero(stream.frame_numbers == int(match[2]))[0])
            assert stream.values[k, int(match[3] or fap)] == value, row
            # ...and that frame is the file's apex (largest total |value|).
            assert k == np.abs(stream.values).sum(axis=1).argmax(), row
            checked += 1
        elif match := re.fullmatch(r"xface/(\S+)\.fap plateau", source):
            name = match[1]
            values = (xface[name] if name in xface
                      else read_fap(CORPUS / f"xface/{name}.fap", unmasked="zero").values)
            if fap in speech_faps:
                assert name in xface, f"{row}: speech is only known for the take-B files"
                values = values - speech
            assert np.median(values[:, fap]) == value, row
            checked += 1
        else:
            assert source in ("jiang2005", "autofdp"), row
    assert checked > 100  # all but joy's 27 rows and sadness's 2 autofdp eyelids


def test_visemes_follow_articulation(visemes):
    v = visemes
    assert v[1][3] == 0 and v[1][4] > 0 and v[1][5] > 0  # p/b/m: lips pressed, jaw closed
    assert v[10][3] == max(p[3] for p in v.values())  # A: opens the jaw most
    for rounded in (13, 14):  # Q, U: narrow and protruded
        assert (v[rounded][[6, 7]] < 0).all() and (v[rounded][[16, 17]] > 0).all()
    for spread in (11, 12):  # e, I: spread
        assert (v[spread][[6, 7]] > 0).all()
    for profile in v.values():  # mouth only
        assert not profile[19:51].any() and not profile[61:].any()


# ----------------------------------------------------------------------------------------------
# Blend arithmetic


def test_expression_full_intensity_is_the_profile(expressions):
    out = expand_highlevel(stream_with(expression=[JOY_ID, 63, 0, 0, 0, 0]))
    assert np.array_equal(out[0], expressions[JOY_ID])


def test_expression_intensity_scales_linearly(expressions):
    third = expand_highlevel(stream_with(expression=[SURPRISE, 21, 0, 0, 0, 0]))
    np.testing.assert_allclose(third[0], expressions[SURPRISE] / 3, rtol=0, atol=1e-12)
    half = expand_highlevel(stream_with(expression=np.array([SURPRISE, 31.5, 0, 0, 0, 0])))
    np.testing.assert_allclose(half[0], expressions[SURPRISE] / 2, rtol=0, atol=1e-12)


def test_two_expressions_sum(expressions):
    out = expand_highlevel(stream_with(expression=[JOY_ID, 63, FEAR, 63, 0, 0]))
    np.testing.assert_allclose(out[0], expressions[JOY_ID] + expressions[FEAR], atol=1e-12)
    # e.g. open_jaw: joy 11 + fear 400
    assert out[0, 3] == 11 + expressions[FEAR][3]


def test_viseme_blend(visemes):
    only_first = expand_highlevel(stream_with(viseme=[1, 10, 63, 0]))
    assert np.array_equal(only_first[0], visemes[1])
    only_second = expand_highlevel(stream_with(viseme=[1, 10, 0, 0]))
    assert np.array_equal(only_second[0], visemes[10])
    mix = expand_highlevel(stream_with(viseme=[1, 10, 21, 0]))
    np.testing.assert_allclose(mix[0], visemes[1] / 3 + visemes[10] * 2 / 3, atol=1e-12)
    assert mix[0, 3] == pytest.approx(visemes[10][3] * 2 / 3)


def test_viseme_and_expression_add(expressions, visemes):
    out = expand_highlevel(stream_with(expression=[SADNESS, 63, 0, 0, 0, 0],
                                       viseme=[10, 0, 63, 0]))
    np.testing.assert_allclose(out[0], expressions[SADNESS] + visemes[10], atol=1e-12)


def test_transmitted_low_level_fap_wins(expressions):
    out = expand_highlevel(stream_with(expression=[JOY_ID, 63, 0, 0, 0, 0], low={3: 5, 49: 900}))
    assert out[0, 3] == 5  # transmitted open_jaw, not 5 + 11
    assert out[0, 49] == 900
    assert out[0, 12] == expressions[JOY_ID][12]


def test_untransmitted_values_keep_the_reader_policy(tmp_path, expressions):
    # Frame 0 sends open_jaw 100; frame 1 sends joy only: with "hold" the jaw stays at 100 and
    # joy adds its 11; with "zero" only joy's 11 remains.
    zeros = " ".join(["0"] * 68)
    mask_jaw = zeros[:4] + "1" + zeros[5:]
    mask_expr = zeros[:2] + "1" + zeros[3:]
    path = tmp_path / "t.fap"
    path.write_text(f"2.1 t 25 2\n{mask_jaw}\n0 100\n{mask_expr}\n1 1 63 0 0 0 0\n")
    assert expand_highlevel(read_fap(path))[:, 3].tolist() == [100, 111]
    assert expand_highlevel(read_fap(path, unmasked="zero"))[:, 3].tolist() == [100, 11]


def test_greta_single_field_viseme_is_select1_at_full_blend(tmp_path, visemes):
    path = tmp_path / "greta.fap"
    mask = " ".join(["1"] + ["0"] * 68)  # 69 tokens, FAP 1 only
    path.write_text(f"2.1 AU Interpolation_9.fap 25 1\n{mask}\n0 10\n")
    assert np.array_equal(expand_highlevel(read_fap(path))[0], visemes[10])


def test_no_highlevel_leaves_values_unchanged():
    stream = profile_stream({3: 7, 60: -2}, n_frames=3)
    out = expand_highlevel(stream, expressions={}, visemes={})  # empty tables: never consulted
    assert np.array_equal(out, stream.values) and out is not stream.values


def test_selecting_an_undefined_profile_fails():
    only_joy = {1: np.zeros(69)}
    with pytest.raises(ProfileError, match="selects expression 4"):
        expand_highlevel(stream_with(expression=[1, 63, 4, 10, 0, 0]), expressions=only_joy)


# ----------------------------------------------------------------------------------------------
# User profile tables


def test_user_table_with_a_subset(tmp_path):
    path = tmp_path / "mine.csv"
    path.write_text("# mine\nviseme,id,fap,value\nU,14,16,250\nU,14,3,80.5\n")
    profiles = load_profiles(path, kind="viseme")
    assert sorted(profiles) == [14]
    assert profiles[14][16] == 250 and profiles[14][3] == 80.5 and profiles[14].sum() == 330.5


BAD_TABLES = {
    # id: (text, line, fragment)
    "no-header": ("# only a comment\n", 1, "no header"),
    "wrong-header": ("name,id,fap,value\njoy,1,3,1\n", 1, "lacks expression"),
    "no-rows": ("expression,id,fap,value\n", 1, "no profile rows"),
    "field-count": ("expression,id,fap,value\njoy,1,3\n", 2, "3 fields"),
    "id-range": ("expression,id,fap,value\nmad,7,3,1\n", 2, "id is 7"),
    "id-text": ("expression,id,fap,value\njoy,one,3,1\n", 2, "'one', not an integer"),
    "fap-highlevel": ("expression,id,fap,value\njoy,1,2,1\n", 2, "fap is 2"),
    "value-text": ("# c\nexpression,id,fap,value\njoy,1,3,big\n", 3, "'big', not a number"),
    "duplicate": ("expression,id,fap,value\njoy,1,3,1\njoy,1,3,0\n", 3, "given twice (line 2)"),
    "two-names": ("expression,id,fap,value\njoy,1,3,1\nhappy,1,4,1\n", 3, "one name per id"),
}


@pytest.mark.parametrize("case", sorted(BAD_TABLES))
def test_bad_user_table_names_file_and_line(case, tmp_path):
    text, line, fragment = BAD_TABLES[case]
    path = tmp_path / f"{case}.csv"
    path.write_text(text)
    with pytest.raises(ProfileError) as info:
        load_profiles(path)
    assert f"{case}.csv:{line}:" in str(info.value)
    assert fragment in str(info.value)


def test_missing_table(tmp_path):
    with pytest.raises(ProfileError, match="no such file"):
        load_profiles(tmp_path / "absent.csv")
    with pytest.raises(ValueError, match="kind"):
        load_profiles(kind="emotion")
