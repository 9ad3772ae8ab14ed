"""Tests of autofdp.animate.fapfile: the real corpus, every variant, every malformed case, the
writer."""

from __future__ import annotations

import json
import os
import stat
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import needs_shared, profile_stream

from autofdp.animate.animation import stream_values
from autofdp.animate.fapfile import (
    fap_info,
    format_info,
    read_fap,
    write_fap,
)
from autofdp.animate.fapstream import fill_lip_pairs, lip_pairs
from autofdp.errors import FapFormatError, OutputError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus" / "fap"

# Every corpus file with the fps SOURCES.md gives for it, and the frame count it states.
CORPUS_FILES = {
    "xface/anger.fap": (25, 108),
    "xface/beg.fap": (25, 107),
    "xface/disgust.fap": (25, 107),
    "xface/fear.fap": (25, 107),
    "xface/happy-for.fap": (25, 107),
    "xface/hate.fap": (25, 107),
    "xface/joy.fap": (25, 108),
    "xface/pride.fap": (25, 107),
    "xface/test.fap": (25, 43),
    "vreng/anger.fap": (10, None),
    "vreng/fear.fap": (10, None),
    "vreng/joy.fap": (10, None),
    "vreng/sad.fap": (10, None),
    "vreng/surp.fap": (10, None),
    "vreng/eyes.fap": (2, 52),
    "vreng/jag.fap": (5, 169),
    "greta/AU Interpolation_1111.fap": (25, 1),
    "greta/AU Interpolation_1200.fap": (25, 1),
    "greta/AU Interpolation_1272.fap": (25, 1),
    "greta/AU Interpolation_2.fap": (25, 1),
    "greta/AU Interpolation_3.fap": (25, 1),
    "greta/UniqueId_214.fap": (25, 1),
}

MASK_ZERO = ["0"] * 68


def corpus_file(name: str) -> Path:
    """Path of a corpus file; skips the test when ../shared is not beside the checkout."""
    if not CORPUS.is_dir():
        pytest.skip(f"corpus not available: {CORPUS} is absent (../shared is not checked out)")
    return CORPUS / name


def mask_line(*faps: int, n: int = 68) -> str:
    """A mask line with the given FAP numbers set."""
    flags = ["0"] * n
    for fap in faps:
        flags[fap - 1] = "1"
    return " ".join(flags)


def header_frames(path: Path) -> int:
    """The frame count of a header, read independently of the module (last token)."""
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            return int(line.split()[-1])
    raise AssertionError(f"{path} has no header")


# ----------------------------------------------------------------------------------------------
# The corpus


def test_corpus_has_exactly_the_listed_files():
    corpus_file("xface")  # skip if absent
    found = {p.relative_to(CORPUS).as_posix() for p in CORPUS.rglob("*.fap")}
    assert found == set(CORPUS_FILES)


@pytest.mark.parametrize("name", sorted(CORPUS_FILES))
def test_corpus_file_parses(name):
    path = corpus_file(name)
    fps, frames = CORPUS_FILES[name]
    stream = read_fap(path)
    assert stream.n_frames == header_frames(path)
    if frames is not None:
        assert stream.n_frames == frames
    assert stream.fps == fps
    assert stream.values.shape == stream.mask.shape == (stream.n_frames, 69)
    assert stream.values.dtype == np.float64 and stream.mask.dtype == bool
    assert stream.frame_numbers.dtype == np.int64
    assert not stream.mask[:, 0].any()
    assert np.isfinite(stream.values).all()
    assert stream.faps_used, "every corpus file transmits some FAP"
    assert stream.duration == pytest.approx(stream.n_frames / fps)
    # Every real file has integer values (fap_format.md section 4).
    assert np.array_equal(stream.values, np.round(stream.values))


def test_xface_anger_frame_3_as_quoted():
    stream = read_fap(corpus_file("xface/anger.fap"))
    k = int(np.flatnonzero(stream.frame_numbers == 3)[0])
    assert k == 3  # Xface numbers frames from 0
    assert stream.mask[k].sum() == 48
    assert stream.values[k, 3] == 0  # open_jaw
    assert stream.values[k, 4] == -10  # lower_t_midlip
    assert stream.values[k, 48:51].tolist() == [24, -52, -23]  # head pitch, yaw, roll
    expected = [*range(3, 21), *range(23, 27), *range(31, 43), *range(48, 61), 63]
    assert stream.faps_used == expected
    assert stream.name == r"C:\Users\balci\Work\FACE\exml2fap\files\TempFile"


def test_vreng_eyes_frame_numbers_start_at_1():
    stream = read_fap(corpus_file("vreng/eyes.fap"))
    assert stream.version == "2.0"
    assert stream.frame_numbers.tolist() == list(range(1, 53))
    assert stream.faps_used == list(range(19, 27))


def test_vreng_jag_crlf_tabs_all_faps():
    path = corpus_file("vreng/jag.fap")
    assert b"\r\n" in path.read_bytes() and b"\t" in path.read_bytes()
    stream = read_fap(path)
    assert (stream.n_frames, stream.fps, stream.version, stream.name) == (169, 5, "2.0", "jag")
    assert stream.values[:, 49].max() == 56298  # head_yaw, ~32 degrees (56298e-5 rad)
    assert stream.mask[:, 3:].all() and not stream.mask[:, 1:3].any()
    assert stream.values[0, 3] == 57 and stream.values[0, 4] == 26  # first value line


def test_greta_69_token_masks_and_name_with_space():
    path = corpus_file("greta/AU Interpolation_1111.fap")
    assert len(path.read_text().splitlines()[1].split()) == 69
    stream = read_fap(path)
    assert stream.name == "AU Interpolation_1111.fap"
    assert stream.faps_used == [19, 20, 21, 22]


def test_greta_single_field_viseme():
    path = corpus_file("greta/UniqueId_214.fap")
    lines = path.read_text().splitlines()
    assert len(lines[1].split()) == 69 and lines[2].split() == ["0", "0"]
    stream = read_fap(path)
    assert stream.faps_used == [1]
    # One field = viseme_select1 alone: select2 0, blend 63 (all of select1), def 0.
    assert stream.viseme.tolist() == [[0, 0, 63, 0]]
    assert stream.expression.tolist() == [[-1] * 6]


@pytest.mark.parametrize("name", sorted(CORPUS_FILES))
def test_corpus_round_trip(name, tmp_path):
    original = read_fap(corpus_file(name))
    out = tmp_path / "copy.fap"
    write_fap(original, out)
    copy = read_fap(out)
    assert copy.version == "2.1"
    assert copy.fps == original.fps
    assert np.array_equal(copy.frame_numbers, original.frame_numbers)
    assert np.array_equal(copy.mask, original.mask)
    assert np.array_equal(copy.values, original.values)
    assert np.array_equal(copy.viseme, original.viseme)
    assert np.array_equal(copy.expression, original.expression)
    assert copy.name == original.name.replace(" ", "_")


# ----------------------------------------------------------------------------------------------
# Variants and policies on small synthetic files


def write(tmp_path: Path, text: str, name: str = "t.fap") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return path


HOLD_FILE = "\n".join([
    "2.1 policy 25 3",
    mask_line(3), "0 100",
    mask_line(4), "1 5",
    mask_line(3), "2 -20",
]) + "\n"


def test_unmasked_hold_keeps_last_value(tmp_path):
    stream = read_fap(write(tmp_path, HOLD_FILE))
    assert stream.values[:, 3].tolist() == [100, 100, -20]
    assert stream.values[:, 4].tolist() == [0, 5, 5]  # 0 before the first transmission
    assert stream.mask[:, 3].tolist() == [True, False, True]


def test_unmasked_zero_sets_zero(tmp_path):
    stream = read_fap(write(tmp_path, HOLD_FILE), unmasked="zero")
    assert stream.values[:, 3].tolist() == [100, 0, -20]
    assert stream.values[:, 4].tolist() == [0, 5, 0]


def test_unknown_policy_is_rejected(tmp_path):
    with pytest.raises(ValueError, match="unmasked"):
        read_fap(write(tmp_path, HOLD_FILE), unmasked="last")


def test_every_variant_at_once(tmp_path):
    # Comments anywhere (indented too), blank lines, CRLF, tabs, no name, a decimal value,
    # frame numbers from 1, FAP 1 (4 fields) and FAP 2 (6 fields) before the low-level values.
    text = "\r\n".join([
        "# written by hand",
        "",
        "2.0 10 2",
        "   # between header and mask",
        mask_line(1, 2, 3, 48),
        "1\t10 14 21 1\t3 42 6 21 0 1\t-12.5\t300",
        "",
        mask_line(2, 68),
        "# before a value line",
        "2 0 0 0 0 1 0  7",
    ]) + "\r\n"
    stream = read_fap(write(tmp_path, text))
    assert (stream.version, stream.name, stream.fps, stream.n_frames) == ("2.0", "", 10, 2)
    assert stream.frame_numbers.tolist() == [1, 2]
    assert stream.viseme.tolist() == [[10, 14, 21, 1], [-1, -1, -1, -1]]
    assert stream.expression.tolist() == [[3, 42, 6, 21, 0, 1], [0, 0, 0, 0, 1, 0]]
    assert stream.values[0, 3] == -12.5 and stream.values[0, 48] == 300
    assert stream.values[1, 68] == 7 and stream.values[1, 48] == 300  # held
    assert stream.faps_used == [1, 2, 3, 48, 68]
    assert stream.duration == pytest.approx(0.2)


def test_header_name_with_spaces_uses_last_two_tokens(tmp_path):
    stream = read_fap(write(tmp_path, f"2.1 my  long name 30 1\n{mask_line(3)}\n0 1\n"))
    assert (stream.name, stream.fps, stream.n_frames) == ("my long name", 30, 1)


def test_header_only_file_has_no_frames(tmp_path):
    stream = read_fap(write(tmp_path, "2.1 none 25 0\n"))
    assert stream.n_frames == 0 and stream.values.shape == (0, 69) and stream.faps_used == []


# ----------------------------------------------------------------------------------------------
# Malformed files: each raises FapFormatError naming file:line

M3 = mask_line(3)
MALFORMED = {
    # id: (text, line of the error, fragment of the message)
    "empty": ("", 1, "empty"),
    "only-comments": ("# nothing\n\n", 1, "empty"),
    "header-2-tokens": ("2.1 25\n", 1, "header has 2 token"),
    "header-fps-text": ("2.1 name abc 1\n", 1, "fps"),
    "header-fps-zero": ("2.1 name 0 1\n", 1, "positive"),
    "header-frames-decimal": ("2.1 name 25 1.5\n", 1, "not an integer"),
    "header-version-text": ("v2 name 25 1\n", 1, "version"),
    "header-missing": (f"{mask_line(3)}\n0 1\n", 1, "header is missing"),
    "mask-67-tokens": (f"2.1 n 25 1\n{' '.join(['0'] * 67)}\n0\n", 2, "67 tokens"),
    "mask-token-2": (f"2.1 n 25 1\n{M3.replace('1', '2')}\n0 1\n", 2, "expected 0 or 1"),
    "mask-69th-token-1": (f"2.1 n 25 1\n{M3} 1\n0 1\n", 2, "token 69"),
    "value-too-few": (f"2.1 n 25 1\n{mask_line(3, 4)}\n0 1\n", 3, "2 tokens; expected 3"),
    "value-too-many": (f"2.1 n 25 1\n{M3}\n0 1 2\n", 3, "3 tokens; expected 2"),
    "value-not-numeric": (f"2.1 n 25 1\n{M3}\n0 x\n", 3, "'x', not a number"),
    "value-nan": (f"2.1 n 25 1\n{M3}\n0 nan\n", 3, "not a number"),
    "frame-number-decimal": (f"2.1 n 25 1\n{M3}\n0.5 1\n", 3, "frame number"),
    "viseme-out-of-range": (f"2.1 n 25 1\n{mask_line(1)}\n0 15 0 63 0\n", 3, "select1 is 15"),
    "expression-intensity": (f"2.1 n 25 1\n{mask_line(2)}\n0 1 64 0 0 0 0\n", 3, "intensity1"),
    "no-value-line": (f"2.1 n 25 1\n{M3}\n", 2, "ends after this mask line"),
    "fewer-frames": (f"2.1 n 25 2\n{M3}\n0 1\n", 3, "ends after 1 frames but the header"),
    "more-frames": (f"2.1 n 25 1\n{M3}\n0 1\n{M3}\n1 1\n", 4, "declares 1 frames"),
    "comment-shifts-lines": (f"# c\n2.1 n 25 1\n# c\n{M3}\n# c\n0 y\n", 6, "'y'"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_names_file_and_line(case, tmp_path):
    text, line, fragment = MALFORMED[case]
    path = write(tmp_path, text, name=f"{case}.fap")
    with pytest.raises(FapFormatError) as info:
        read_fap(path)
    message = str(info.value)
    assert f"{case}.fap:{line}:" in message
    assert fragment in message
    assert "; expected" in message


def test_fewer_frames_states_both_counts(tmp_path):
    path = write(tmp_path, f"2.1 n 25 5\n{M3}\n0 1\n{M3}\n1 1\n")
    with pytest.raises(FapFormatError, match=r"ends after 2 frames .* declares 5"):
        read_fap(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(FapFormatError, match="no such file"):
        read_fap(tmp_path / "absent.fap")
    with pytest.raises(FapFormatError, match="is a directory"):
        read_fap(tmp_path)


# ----------------------------------------------------------------------------------------------
# Writer


def test_write_format(tmp_path):
    stream = profile_stream({3: 100, 4: -12.5, 68: 7}, n_frames=2, fps=12.5)
    stream.name = "two words"
    stream.mask[1, 1] = True
    stream.viseme[1] = [10, 14, 21, 1]
    path = tmp_path / "out.fap"
    write_fap(stream, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "2.1 two_words 12.5 2"
    assert len(lines) == 5
    assert len(lines[1].split()) == 68 and lines[1].split()[2] == "1"
    assert lines[2] == "0 100 -12.5 7"
    assert lines[4] == "1 10 14 21 1 100 -12.5 7"


def test_write_replaces_existing_file_and_leaves_no_temp(tmp_path):
    path = tmp_path / "out.fap"
    path.write_text("old")
    write_fap(profile_stream({3: 1}), path)
    assert read_fap(path).values[0, 3] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.fap"]


def test_write_into_missing_directory(tmp_path):
    target = tmp_path / "nope" / "out.fap"
    with pytest.raises(OutputError, match="does not exist"):
        write_fap(profile_stream({3: 1}), target)
    assert not target.parent.exists()


def test_write_onto_a_directory_leaves_nothing(tmp_path):
    target = tmp_path / "dir.fap"
    target.mkdir()
    with pytest.raises(OutputError, match="is a directory"):
        write_fap(profile_stream({3: 1}), target)
    assert target.is_dir() and not any(target.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.fap"]  # no temp file left


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="permissions are not enforced for root (or off POSIX)")
def test_write_into_read_only_directory(tmp_path):
    directory = tmp_path / "ro"
    directory.mkdir()
    directory.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="cannot write"):
            write_fap(profile_stream({3: 1}), directory / "out.fap")
        assert not any(directory.iterdir())
    finally:
        directory.chmod(0o755)


def test_write_when_the_directory_refuses_files(tmp_path, monkeypatch):
    # What a read-only directory does to a non-root user, simulated so that it runs as root too.
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError, match="Permission denied"):
        write_fap(profile_stream({3: 1}), tmp_path / "out.fap")
    assert not any(tmp_path.iterdir())


def test_written_file_has_the_umask_mode(tmp_path):
    path = tmp_path / "out.fap"
    write_fap(profile_stream({3: 1}), path)
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask


def test_write_rejects_inconsistent_stream(tmp_path):
    stream = profile_stream({3: 1})
    stream.mask[0, 2] = True  # FAP 2 masked but expression fields are -1
    with pytest.raises(ValueError, match="expression"):
        write_fap(stream, tmp_path / "out.fap")
    assert not any(tmp_path.iterdir())


# ----------------------------------------------------------------------------------------------
# Summaries and construction


def test_fap_info_and_format_info():
    info = fap_info(read_fap(corpus_file("xface/test.fap")))
    assert info == json.loads(json.dumps(info))  # plain JSON types
    assert info["frames"] == 43 and info["fps"] == 25.0 and info["version"] == "2.1"
    assert info["duration"] == pytest.approx(43 / 25)
    assert len(info["faps"]) == 48
    text = format_info(info)
    assert "43 at 25 fps (1.72 s)" in text
    assert "3-20, 23-26, 31-42, 48-60, 63 (48 in all)" in text


def test_stream_properties():
    stream = profile_stream({3: 200, 19: -50}, n_frames=4, fps=10)
    assert stream.n_frames == 4 and stream.duration == pytest.approx(0.4)
    assert stream.faps_used == [3, 19]


# ----------------------------------------------------------------------------------------------
# lip FAPs a stream never sends (VREng's files drive the outer lip only)


def test_lip_pairs_are_table_c1s_inner_and_outer_twins():
    assert lip_pairs() == tuple((f, f + 47) for f in range(4, 14))


def test_a_lip_fap_never_sent_plays_as_its_twin():
    # Only the outer lower lip (52) and the outer corners' raise (59) are sent, as VREng's
    # surprise does: the inner ones (5, 12) take their values and mask, so the inner lip follows
    # the outer one instead of staying while it moves (the lip tore along the mouth).
    stream = profile_stream({52: -870.0, 59: -344.0, 3: 100.0}, n_frames=3)
    values = stream_values(stream)
    np.testing.assert_array_equal(values[:, 5], values[:, 52])
    np.testing.assert_array_equal(values[:, 12], values[:, 59])
    assert (values[:, 3] == 100.0).all() and (values[:, 4] == 0.0).all()
    _, mask, filled = fill_lip_pairs(stream.values, stream.mask)
    assert filled == [5, 12] and mask[:, 5].all() and mask[:, 12].all()
    # The stream itself is left as read.
    assert (stream.values[:, 5] == 0.0).all() and not stream.mask[:, 5].any()


def test_a_lip_fap_sent_at_zero_is_kept():
    # Sending the inner lip at 0 is a statement (keep it still), not a gap.
    stream = profile_stream({52: -870.0, 5: 0.0})
    assert stream_values(stream)[0, 5] == 0.0
    assert fill_lip_pairs(stream.values, stream.mask)[2] == []


@needs_shared
def test_vreng_outer_lip_files_fill_their_inner_lip():
    stream = read_fap(SHARED / "corpus" / "fap" / "vreng" / "surp.fap")
    assert fill_lip_pairs(stream.values, stream.mask)[2] == list(range(4, 14))
    stream = read_fap(SHARED / "corpus" / "fap" / "xface" / "happy-for.fap")
    assert fill_lip_pairs(stream.values, stream.mask)[2] == []


def test_convert_says_which_lip_faps_stand_in(tmp_path, capsys):
    # An outer-lip-only file (as VREng writes them): `convert` to ARKit weights reads the inner
    # lip from the outer one and says so in one line; a file with both contours says nothing.
    from autofdp.cli import main

    outer = tmp_path / "outer.fap"
    write_fap(profile_stream({52: -500.0, 59: -200.0}, n_frames=3), outer)
    assert main(["convert", str(outer), "-o", str(tmp_path / "outer.csv")]) == 0
    err = capsys.readouterr()
    lines = [line for line in (err.out + err.err).splitlines() if "never sent" in line]
    assert len(lines) == 1 and "lip FAPs 5 12 " in lines[0]
    both = tmp_path / "both.fap"
    write_fap(profile_stream({52: -500.0, 5: -500.0}, n_frames=3), both)
    assert main(["convert", str(both), "-o", str(tmp_path / "both.csv")]) == 0
    err = capsys.readouterr()
    assert "never sent" not in err.out + err.err
