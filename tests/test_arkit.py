"""ARKit-52 and Oculus visemes: the table, Live Link Face CSVs, the round trip through FAPs, the
exported GLB (names, counts, the Khronos validator, Blender) and the CLI's exits and outputs."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from conftest import FIXTURE_FACE, REPO
from test_exports import decoded, sphere_mesh, synthetic_rig
from test_fap_glb_robustness import _validator, khronos_errors

from autofdp.animate.arkit import (
    ARKIT_NAMES,
    OCULUS_NAMES,
    arkit_matrix,
    faps_to_weights,
    load_shapes,
    parse_faps,
    weights_to_faps,
)
from autofdp.animate.fapfile import read_fap, write_fap
from autofdp.animate.gltf import build_target_glb
from autofdp.animate.highlevel import load_profiles
from autofdp.animate.livelink import (
    LIVE_LINK_COLUMNS,
    LiveLinkError,
    format_live_link,
    is_live_link,
    read_live_link,
    take_to_stream,
    values_to_take,
)
from autofdp.animate.targets import build_targets, parse_sets
from autofdp.cli import main
from autofdp.errors import AutofdpError

TAKE = REPO / "fixtures" / "live_link_take.csv"
DEMO_FAP = REPO / "autofdp" / "data" / "demo" / "demo_talk.fap"

#: Apple's names as ARFaceAnchor.BlendShapeLocation documents them, spelt here apart from the
#: module so a typo in either fails.
APPLE = """eyeBlinkLeft eyeLookDownLeft eyeLookInLeft eyeLookOutLeft eyeLookUpLeft eyeSquintLeft
eyeWideLeft eyeBlinkRight eyeLookDownRight eyeLookInRight eyeLookOutRight eyeLookUpRight
eyeSquintRight eyeWideRight jawForward jawLeft jawRight jawOpen mouthClose mouthFunnel
mouthPucker mouthLeft mouthRight mouthSmileLeft mouthSmileRight mouthFrownLeft mouthFrownRight
mouthDimpleLeft mouthDimpleRight mouthStretchLeft mouthStretchRight mouthRollLower
mouthRollUpper mouthShrugLower mouthShrugUpper mouthPressLeft mouthPressRight
mouthLowerDownLeft mouthLowerDownRight mouthUpperUpLeft mouthUpperUpRight browDownLeft
browDownRight browInnerUp browOuterUpLeft browOuterUpRight cheekPuff cheekSquintLeft
cheekSquintRight noseSneerLeft noseSneerRight tongueOut""".split()
OCULUS = ("sil PP FF TH DD kk CH SS nn RR aa E I O U").split()

#: FAP l_ <-> r_ twins; the starred ones also change sign when mirrored (x or yaw motions).
TWINS = {6: 7, 8: 9, 10: 11, 12: 13, 19: 20, 21: 22, 23: 24, 25: 26, 31: 32, 33: 34, 35: 36,
         37: 38, 39: 40, 41: 42, 53: 54, 55: 56, 57: 58, 59: 60, 61: 62, 65: 66, 67: 68}
FLIPS = {15, 23, 24, 43, 64}  # shift_jaw, eyeball yaws, shift_tongue_tip, bend_nose


def mirror(values: np.ndarray) -> np.ndarray:
    """FAP values of the mirror-image face (left and right swapped)."""
    out = values.copy()
    for a, b in TWINS.items():
        out[a], out[b] = values[b], values[a]
    for fap in FLIPS:
        out[fap] = -out[fap]
    return out


# --- the table -------------------------------------------------------------------------------

def test_table_holds_exactly_apples_52_and_the_15_visemes():
    shapes = load_shapes()
    assert [s.name for s in shapes if s.set == "arkit"] == APPLE
    assert [s.name for s in shapes if s.set == "oculus"] == [f"viseme_{v}" for v in OCULUS]
    assert tuple(APPLE) == ARKIT_NAMES and len(OCULUS_NAMES) == 15
    assert all(s.note.strip() for s in shapes)
    assert all(np.any(s.values) for s in shapes if s.name != "viseme_sil")


def test_left_and_right_shapes_are_mirror_images():
    """...Right is ...Left on the mirrored face: a FAP of the wrong side or sign fails here."""
    values = {s.name: s.values for s in load_shapes()}
    for name in APPLE:
        if name.endswith("Left"):
            twin = name[:-4] + "Right"
            np.testing.assert_array_equal(mirror(values[name]), values[twin], err_msg=name)
        elif not name.endswith("Right"):  # both sides at once: its own mirror image
            np.testing.assert_array_equal(mirror(values[name]), values[name], err_msg=name)


def test_left_shapes_move_the_faces_own_left():
    """ARKit's Left is the face's own left, MPEG-4's l_: eyeBlinkLeft closes lid 19 (l)."""
    values = {s.name: s.values for s in load_shapes()}
    assert values["eyeBlinkLeft"][19] > 0 and values["eyeBlinkLeft"][20] == 0
    assert values["mouthSmileLeft"][12] > 0 and values["mouthSmileLeft"][13] == 0
    assert values["eyeLookOutLeft"][23] > 0  # yaw > 0 turns it to the face's left, away
    assert values["jawLeft"][15] < 0  # shift_jaw > 0 moves the jaw to the face's right
    assert values["tongueOut"][45] > 0


def test_visemes_are_the_mpeg4_profiles():
    profiles = load_profiles(kind="viseme")
    visemes = [s for s in load_shapes() if s.set == "oculus"]
    assert sorted(s.mpeg4 for s in visemes) == list(range(15))
    for s in visemes:
        expected = profiles[s.mpeg4] if s.mpeg4 else np.zeros(69)
        np.testing.assert_array_equal(s.values, expected, err_msg=s.name)


def test_fap_tokens():
    values = parse_faps("3:1536 4+51:-30")
    assert values[3] == 1536 and values[4] == values[51] == -30 and np.count_nonzero(values) == 3
    for bad in ("3", "3:x", "2:5", "3:1 3:2", "69:1"):
        with pytest.raises(ValueError):
            parse_faps(bad)


def test_single_shapes_come_back_from_their_faps():
    """A shape alone at 0.7 is found again within 0.01 (the ridge's cost), but for the corners'
    stretches and dimples: a mouth corner has two FAP directions (out, up) for five shapes, and
    mouthStretchLeft's FAPs are also exactly mouthLeft plus a little of the other corner's
    shapes, which the fit prefers (smaller weights). Their FAPs are still reproduced."""
    weights = 0.7 * np.eye(52)
    back, residual = faps_to_weights(weights_to_faps(weights))
    ambiguous = [ARKIT_NAMES.index(f"mouth{kind}{side}") for kind in ("Stretch", "Dimple")
                 for side in ("Left", "Right")]
    clear = np.setdiff1d(np.arange(52), ambiguous)
    assert np.abs(back - weights)[clear].max() < 0.01
    assert np.abs(back - weights)[ambiguous].max() < 0.15
    assert residual.max() < 1e-3


def test_weights_stay_in_0_1():
    back, _ = faps_to_weights(3 * arkit_matrix()[:5] - arkit_matrix()[5:10])
    assert back.min() >= 0 and back.max() <= 1


# --- Live Link Face CSV ----------------------------------------------------------------------

def test_fixture_is_read_with_its_rate_and_columns():
    assert is_live_link(TAKE) and not is_live_link(DEMO_FAP)
    take = read_live_link(TAKE)
    assert (take.n_frames, take.fps, take.timecode_rate) == (90, 60.0, 60)
    assert take.start == "00:12:34:20.417"
    header = TAKE.read_text().splitlines()[0].split(",")
    assert tuple(header) == LIVE_LINK_COLUMNS
    np.testing.assert_allclose(np.diff(take.times), 1 / 60, atol=1e-4)  # sub-frames jitter
    blink = take.weights[:, ARKIT_NAMES.index("eyeBlinkLeft")]
    assert 0.95 < blink.max() <= 1.0


def test_columns_are_found_by_name(tmp_path):
    lines = [line.split(",") for line in TAKE.read_text().splitlines()]
    order = [0, 1] + list(range(len(lines[0]) - 1, 1, -1))  # every data column reversed
    shuffled = tmp_path / "shuffled.csv"
    shuffled.write_text("\n".join(",".join(row[k] for k in order) for row in lines) + "\n")
    a, b = read_live_link(TAKE), read_live_link(shuffled)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.angles, b.angles)


def test_rate_of_a_written_25_fps_take(tmp_path):
    values = np.zeros((40, 69))
    values[:, 3] = np.linspace(0, 1536, 40)
    take = values_to_take(values, np.arange(40), 25.0)
    path = tmp_path / "t.csv"
    path.write_text(format_live_link(take))
    back = read_live_link(path)
    assert (back.fps, back.timecode_rate, back.n_frames) == (25.0, 25, 40)
    assert path.read_text().splitlines()[1].startswith("00:00:00:00.000,61,")


def _edited(tmp_path: Path, name: str, edit) -> Path:
    lines = TAKE.read_text().splitlines()
    lines = edit(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    return path


BAD_TAKES = {
    "empty": (lambda lines: [], "empty"),
    "header only": (lambda lines: lines[:1], "no frames"),
    "column missing": (lambda lines: [",".join(r.split(",")[:-1]) for r in lines],
                       "header lacks RightEyeRoll"),
    "timecode": (lambda lines: lines[:3] + ["12:34," + lines[3].split(",", 1)[1]] + lines[4:],
                 ":4: timecode '12:34'"),
    "number": (lambda lines: lines[:5] + [lines[5].replace(",61,", ",61,abc", 1)] + lines[6:],
               ":6: "),
    "weight": (lambda lines: lines[:2] + [lines[2].replace(",61,", ",61,7", 1)] + lines[3:],
               ":3: a blend-shape weight outside"),
    "short row": (lambda lines: lines[:2] + [lines[2][:40]] + lines[3:], ":3: "),
    "backwards": (lambda lines: [lines[0], lines[5], lines[2]], "goes back"),
}


@pytest.mark.parametrize("case", sorted(BAD_TAKES))
def test_bad_takes_get_one_line(tmp_path, case):
    edit, words = BAD_TAKES[case]
    path = _edited(tmp_path, "bad.csv", edit)
    with pytest.raises(LiveLinkError) as err:
        read_live_link(path)
    message = str(err.value)
    assert words in message and "\n" not in message and message.startswith(str(path))


def test_round_trip_through_a_fap_file_keeps_every_coefficient(tmp_path):
    """CSV -> .fap (rounded to whole FAP units) -> CSV: every weight within 0.05 (the issue's
    bound). What is lost: shapes whose FAPs only their sum can be told from (the eyelids' seven
    shapes live in four FAPs per eye); the fixture's tracker jitter of 0.004 on all 52 is where
    it shows (measured 0.034 at most)."""
    take = read_live_link(TAKE)
    write_fap(take_to_stream(take), tmp_path / "take.fap")
    stream = read_fap(tmp_path / "take.fap")
    assert stream.fps == 60 and stream.n_frames == 90
    back = values_to_take(stream.values, stream.frame_numbers, stream.fps)
    assert np.abs(back.weights - take.weights).max() < 0.05
    np.testing.assert_allclose(back.angles[:, [0, 1, 2, 3, 4, 6, 7]],
                               take.angles[:, [0, 1, 2, 3, 4, 6, 7]], atol=1e-5)  # 1 AU


def test_head_and_eyes_go_to_their_faps():
    """Radians to AU, mirrored: -HeadYaw -> 49, HeadPitch -> 48, -LeftEyeYaw -> 24 (r_)."""
    take = read_live_link(TAKE)
    stream = take_to_stream(take)
    np.testing.assert_allclose(stream.values[:, 49], np.round(-take.angles[:, 0] * 1e5))
    np.testing.assert_allclose(stream.values[:, 48], np.round(take.angles[:, 1] * 1e5))
    np.testing.assert_allclose(stream.values[:, 24], np.round(-take.angles[:, 3] * 1e5))
    np.testing.assert_allclose(stream.values[:, 25], np.round(take.angles[:, 7] * 1e5))
    assert stream.mask[:, [3, 23, 48, 49, 50]].all()


def _one_row_take(tmp_path: Path, weights: dict, angles: dict) -> Path:
    """A two-row take (the same row twice) with the given columns set, the rest 0."""
    cells = {name: 0.0 for name in LIVE_LINK_COLUMNS[2:]} | weights | angles
    row = ",".join(f"{cells[n]:.6f}" for n in LIVE_LINK_COLUMNS[2:])
    path = tmp_path / "real.csv"
    path.write_text(",".join(LIVE_LINK_COLUMNS) + "\n" + f"00:00:01:00.000,61,{row}\n"
                    + f"00:00:01:01.000,61,{row}\n")
    return path


#: Rows of real Live Link Face takes (the README's sources): eye weights and the app's angles.
REAL_ROWS = {
    # S07-001.csv: a look toward the weights' Left (its left eye out, its right eye in).
    "look to the left": ({"EyeLookOutLeft": 0.100, "EyeLookInRight": 0.212,
                          "EyeLookUpLeft": 0.379, "EyeLookUpRight": 0.377},
                         {"LeftEyeYaw": -0.1243, "RightEyeYaw": -0.0603,
                          "LeftEyePitch": -0.1656, "RightEyePitch": -0.1656}),
    # facial.csv: an extreme look the same way, the weights at about 1.
    "extreme look": ({"EyeLookOutLeft": 0.988, "EyeLookInRight": 1.0,
                      "EyeLookUpLeft": 0.667, "EyeLookUpRight": 0.649},
                     {"LeftEyeYaw": -0.6141, "RightEyeYaw": -0.5754,
                      "LeftEyePitch": -0.3488, "RightEyePitch": -0.3488}),
    # alex_rom_3.csv: eyes converging on the phone, looking down.
    "converge and down": ({"EyeLookInLeft": 0.0557, "EyeLookInRight": 0.0519,
                           "EyeLookDownLeft": 0.280, "EyeLookDownRight": 0.280},
                          {"LeftEyeYaw": -0.0313, "RightEyeYaw": 0.0335,
                           "LeftEyePitch": 0.1713, "RightEyePitch": 0.1713}),
}


@pytest.mark.parametrize("case", sorted(REAL_ROWS))
def test_real_takes_eye_angles_agree_with_their_weights(tmp_path, case):
    """Read as radians and mirrored, a real take's eye angles turn each eyeball the way (and
    about as far as) its own eyeLook* weights do through arkit.csv (30 degrees sideways at 1):
    same sign, within a factor of 2 (ARKit's weights are not linear in the angle). Read as
    named (LeftEyeYaw -> l_ eyeball) or as half-turns the sideways cases fail."""
    weights, angles = REAL_ROWS[case]
    take = read_live_link(_one_row_take(tmp_path, weights, angles))
    from_angles = take_to_stream(take).values[0, 23:27]
    from_weights = (take.weights @ arkit_matrix())[0, 23:27]
    for fap, a, w in zip((23, 24, 25, 26), from_angles, from_weights, strict=True):
        if abs(w) > 3000:  # below 1.7 degrees the trackers' noise decides the sign
            assert np.sign(a) == np.sign(w) and 0.5 < a / w < 2, (fap, a, w)


# --- targets and the GLB ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def sphere():
    mesh = sphere_mesh()
    return mesh, synthetic_rig(mesh.vertices)


def test_target_sets():
    assert parse_sets("arkit, VISEMES") == ("arkit", "visemes")
    for bad in ("", "arkit,arkit", "blendshapes"):
        with pytest.raises(AutofdpError):
            parse_sets(bad)


def test_glb_names_counts_and_normals(sphere):
    mesh, rig = sphere
    targets = build_targets(mesh.vertices, rig, ("arkit", "visemes", "faps"))
    assert targets.names[:67] == list(ARKIT_NAMES + OCULUS_NAMES)
    assert sorted(targets.names[67:]) == ["fap03_open_jaw", "fap23_yaw_l_eyeball_sin",
                                          "fap23_yaw_l_eyeball_vers", "fap25_pitch_l_eyeball_sin",
                                          "fap25_pitch_l_eyeball_vers",
                                          "fap31_raise_l_i_eyebrow"]
    gltf = pygltflib.GLTF2.load_from_bytes(build_target_glb(mesh, targets.names,
                                                            targets.displacements))
    (primitive,) = gltf.meshes[0].primitives
    assert gltf.meshes[0].extras["targetNames"] == targets.names
    assert len(primitive.targets) == len(targets.names) == 73
    assert primitive.attributes.NORMAL is not None
    assert all(set(t) == {"POSITION", "NORMAL"} for t in primitive.targets)
    jaw = ARKIT_NAMES.index("jawOpen")
    moved = np.linalg.norm(targets.displacements[jaw], axis=1).max()
    motion = np.linalg.norm(rig["facedeftables"]["3"]["motion"], axis=1).max()
    assert moved == pytest.approx(1.5 * rig["fapu"]["MNS0"] * motion, rel=1e-4)  # 1536 MNS


def _targets(data: bytes) -> tuple[pygltflib.GLTF2, list[dict[str, np.ndarray]]]:
    gltf = pygltflib.GLTF2.load_from_bytes(data)
    (primitive,) = gltf.meshes[0].primitives
    return gltf, [{k: decoded(gltf, v) for k, v in t.items()} for t in primitive.targets]


def test_sparse_targets_hold_exactly_the_dense_ones(sphere):
    """Sparse accessors lose nothing: every target (positions and normals) decodes to the dense
    file's values bit for bit, and the file is smaller."""
    mesh, rig = sphere
    targets = build_targets(mesh.vertices, rig, ("arkit", "visemes", "faps"))
    dense = build_target_glb(mesh, targets.names, targets.displacements, sparse=False)
    sparse = build_target_glb(mesh, targets.names, targets.displacements)
    gltf, sparse_targets = _targets(sparse)
    _, dense_targets = _targets(dense)
    for name, a, b in zip(targets.names, sparse_targets, dense_targets, strict=True):
        for attribute in ("POSITION", "NORMAL"):
            np.testing.assert_array_equal(a[attribute], b[attribute], err_msg=name)
    kinds = [gltf.accessors[i].sparse is not None
             for t in gltf.meshes[0].primitives[0].targets for i in t.values()]
    assert any(kinds) and len(sparse) < len(dense)
    np.testing.assert_array_equal(sparse_targets[ARKIT_NAMES.index("jawOpen")]["POSITION"],
                                  targets.displacements[ARKIT_NAMES.index("jawOpen")])


def test_sparse_only_where_smaller():
    """Dense when most vertices move (sparse's index would make it larger), sparse with one
    listed vertex for a target that moves nothing (glTF requires sparse.count >= 1)."""
    from autofdp.animate.gltf import _Blob

    gltf = pygltflib.GLTF2()
    blob = _Blob(gltf)
    moving = np.ones((100, 3), np.float32)
    moving[:10] = 0  # 90 % move: 90 * 14 bytes > 100 * 12
    few = np.zeros((100, 3), np.float32)
    few[[3, 50]] = 1.0
    acc = [gltf.accessors[blob.morph_accessor(a, bounds=True)]
           for a in (moving, few, np.zeros((100, 3), np.float32))]
    gltf.buffers.append(pygltflib.Buffer(byteLength=blob.size))
    gltf.set_binary_blob(blob.bytes())
    assert acc[0].sparse is None and acc[1].sparse.count == 2 and acc[2].sparse.count == 1
    for k, want in enumerate((moving, few, np.zeros((100, 3)))):
        np.testing.assert_array_equal(decoded(gltf, gltf.accessors.index(acc[k])), want)
    assert acc[1].min == [0.0, 0.0, 0.0] and acc[1].max == [1.0, 1.0, 1.0]


def test_animation_glb_targets_are_sparse_and_exact(sphere):
    """The FAP-animation GLB (build_glb) shares the writer: same targets, sparse or not."""
    from autofdp.animate.deform import Deformer
    from autofdp.animate.gltf import build_glb

    mesh, rig = sphere
    deformer = Deformer(mesh.vertices, rig)
    values = np.zeros((3, 69))
    values[:, 3] = [0, 300, 600]
    args = (mesh, deformer, values, np.arange(3), 25.0)
    gltf_a, a = _targets(build_glb(*args))
    gltf_b, b = _targets(build_glb(*args, sparse=False))
    assert len(a) == len(b) > 0
    # the jaw moves part of the sphere: its targets are stored sparse, and dense when asked
    for gltf, sparse in ((gltf_a, True), (gltf_b, False)):
        (primitive,) = gltf.meshes[0].primitives
        assert all((gltf.accessors[t["POSITION"]].sparse is not None) == sparse
                   for t in primitive.targets)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["POSITION"], y["POSITION"])


def test_glb_passes_the_khronos_validator(tmp_path, sphere):
    if _validator() is None:
        pytest.skip("node or the npm package gltf-validator is not installed")
    mesh, rig = sphere
    targets = build_targets(mesh.vertices, rig)
    path = tmp_path / "head.glb"
    path.write_bytes(build_target_glb(mesh, targets.names, targets.displacements))
    assert khronos_errors(path) == []


BLENDER_SCRIPT = r"""
import bpy, json, sys
import numpy
if not hasattr(numpy, "bool"):
    numpy.bool = bool  # Debian 12's Blender 3.4.1 importer still calls np.bool (numpy >= 1.24)
for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=path)
    blocks = [k for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys
              for k in o.data.shape_keys.key_blocks]
    coords = {}
    for k in blocks:
        flat = numpy.zeros(3 * len(k.data))
        k.data.foreach_get("co", flat)
        coords[k.name] = flat.tolist()
    print("AUTOFDP_KEYS " + json.dumps({"names": [k.name for k in blocks], "co": coords}))
"""


@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed")
def test_blender_imports_every_name_as_a_shape_key(tmp_path, sphere):
    """All 67 names become shape keys, and the sparse file's shape keys are the dense file's
    (every vertex of every key equal to float32 precision: Blender expands the sparse
    accessors itself)."""
    mesh, rig = sphere
    targets = build_targets(mesh.vertices, rig)
    paths = [tmp_path / "sparse.glb", tmp_path / "dense.glb"]
    paths[0].write_bytes(build_target_glb(mesh, targets.names, targets.displacements))
    paths[1].write_bytes(build_target_glb(mesh, targets.names, targets.displacements,
                                          sparse=False))
    script = tmp_path / "check.py"
    script.write_text(BLENDER_SCRIPT)
    done = subprocess.run(["blender", "-b", "--factory-startup", "--python", str(script), "--",
                           *map(str, paths)], capture_output=True, text=True, timeout=300)
    lines = [x for x in done.stdout.splitlines() if x.startswith("AUTOFDP_KEYS ")]
    assert len(lines) == 2, done.stdout[-2000:] + done.stderr[-2000:]
    sparse, dense = (json.loads(x.split(" ", 1)[1]) for x in lines)
    assert sparse["names"] == ["Basis"] + list(ARKIT_NAMES + OCULUS_NAMES)
    assert dense["names"] == sparse["names"]
    for name in ("Basis", "jawOpen", "eyeBlinkLeft", "eyeLookOutLeft", "viseme_aa"):
        np.testing.assert_allclose(sparse["co"][name], dense["co"][name], rtol=0, atol=1e-6,
                                   err_msg=name)
    jaw = np.reshape(sparse["co"]["jawOpen"], (-1, 3)) - np.reshape(sparse["co"]["Basis"],
                                                                    (-1, 3))
    assert np.abs(jaw).max() > 0.1  # the key moves (Blender's axes differ from glTF's)


# --- the CLI ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def face_rig(tmp_path_factory):
    folder = tmp_path_factory.mktemp("face")
    rig = folder / "face.rig.json"
    assert main(["label", str(FIXTURE_FACE), "-o", str(rig), "--no-overview", "-q"]) == 0
    return rig


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_export_glb_and_obj_folder(tmp_path, face_rig, capsys):
    out = tmp_path / "head.glb"
    assert main(["export", str(FIXTURE_FACE), str(face_rig), "-o", str(out), "-q"]) == 0
    gltf = pygltflib.GLTF2().load(str(out))
    assert gltf.meshes[0].extras["targetNames"] == list(ARKIT_NAMES + OCULUS_NAMES)
    assert gltf.textures and gltf.images  # the mesh's texture
    objs = tmp_path / "objs"
    assert main(["export", str(FIXTURE_FACE), str(face_rig), "-o", f"{objs}/",
                 "--targets", "visemes", "-q"]) == 0
    assert _listing(objs) == sorted(f"{n}.obj" for n in OCULUS_NAMES)
    assert _listing(tmp_path) == ["head.glb", "objs"]  # no staging folder left


@pytest.mark.parametrize("args, words", [
    (["--targets", "arkit,smiles"], "--targets"),
    (["-o", "{tmp}/head.fbx"], "must end in .glb"),
    (["-o", "{tmp}/nofolder/head.glb"], "does not exist"),
])
def test_export_refusals_leave_nothing(tmp_path, face_rig, capsys, args, words):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in args:
        args += ["-o", str(tmp_path / "head.glb")]
    assert main(["export", str(FIXTURE_FACE), str(face_rig), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err
    assert _listing(tmp_path) == []


def test_export_never_overwrites_its_rig(tmp_path, face_rig, capsys):
    copy = tmp_path / "face.glb"
    copy.write_bytes(face_rig.read_bytes())
    assert main(["export", str(FIXTURE_FACE), str(copy), "-o", str(copy)]) == 2
    assert "input" in capsys.readouterr().err
    assert copy.read_bytes() == face_rig.read_bytes()


def test_convert_both_ways_and_fap_info(tmp_path, capsys):
    fap, csv = tmp_path / "take.fap", tmp_path / "back.csv"
    assert main(["convert", str(TAKE), "-o", str(fap), "-q"]) == 0
    assert main(["convert", str(fap), "-o", str(csv), "-q"]) == 0
    assert _listing(tmp_path) == ["back.csv", "take.fap"]
    assert np.abs(read_live_link(csv).weights - read_live_link(TAKE).weights).max() < 0.05
    capsys.readouterr()
    assert main(["fap-info", str(TAKE), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert (info["format"], info["frames"], info["fps"]) == ("live-link-face", 90, 60.0)
    assert "eyeBlinkLeft" in info["shapes"] and "HeadYaw" in info["angles"]
    assert main(["fap-info", str(fap)]) == 0
    assert "90 at 60 fps" in capsys.readouterr().out


@pytest.mark.parametrize("source, out, words", [
    ("take", "x.csv", "must end in .fap"),
    ("demo", "x.fap", "must end in .csv"),
    ("bad", "x.fap", "bad.csv:3:"),
])
def test_convert_refusals_leave_nothing(tmp_path, capsys, source, out, words):
    bad = _edited(tmp_path, "bad.csv", lambda lines: lines[:2] + [lines[2][:50]] + lines[3:])
    path = {"take": TAKE, "demo": DEMO_FAP, "bad": bad}[source]
    assert main(["convert", str(path), "-o", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert _listing(tmp_path) == ["bad.csv"]


def test_animate_plays_a_live_link_take(tmp_path, face_rig):
    glb = tmp_path / "take.glb"
    assert main(["animate", str(FIXTURE_FACE), str(face_rig), str(TAKE), "--glb", str(glb),
                 "-q"]) == 0
    gltf = pygltflib.GLTF2().load(str(glb))
    times = gltf.accessors[gltf.animations[0].samplers[0].input]
    assert times.count == 90 and times.max[0] == pytest.approx(89 / 60, rel=1e-6)
