"""The labelling's self-check and the five-point hints.

The self-check must stay silent on good labellings (the corpus, the bundled face: no false
alarms) and speak on a labelling with points off their features: made here by moving a good
rig's points the way the issue's failures moved them (onto the side of the head, the mouth far
below the nose, a collapsed eye). The hints are tested on the file format (one line, exit 2)
and on heads the detector misses: the bundled face seen upside down with nothing to orient
it, and Blender's Suzanne (built at test time when Blender is installed).
"""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURE_FACE, labelled, needs_shared

from autofdp.cli import main
from autofdp.errors import RigError
from autofdp.fapu import FaceFrame
from autofdp.io.hints import HINT_NAMES, HintError, parse_hints, read_hints
from autofdp.io.rigfile import validate_rig
from autofdp.label import selfcheck
from autofdp.label.selfcheck import Doubt, check_labelling


def _moved(rig: dict, change) -> dict:
    """A copy of ``rig`` whose FDPs, in the face frame in ES0, are changed by ``change(p)``."""
    out = copy.deepcopy(rig)
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = rig["fapu"]["ES0"]
    for fdp, entry in out["fdp"].items():
        p = frame.to_face(np.asarray(entry["position"])[None])[0] / es0
        p = change(fdp, p)
        entry["position"] = (frame.origin + es0 * p @ frame.axes).tolist()
    return out


def test_no_doubt_on_the_bundled_face():
    _, rig = labelled("fixture")
    assert rig["labelling"]["doubts"] == []
    validate_rig(rig)


@needs_shared
@pytest.mark.parametrize("name", ["ict", "canonical", "lps", "makehuman"])
def test_no_doubt_on_the_corpus(name):
    """No false alarms (measured also in the invariance tests' rotations: README)."""
    _, rig = labelled(name)
    assert rig["labelling"]["doubts"] == [], rig["labelling"]["doubts"]


def test_doubts_on_points_off_their_features():
    _, rig = labelled("fixture")
    assert check_labelling(rig) == []

    # The mouth far below the nose (the monkey's side-of-head labelling: MNS0 1.05 ES0).
    def drop_mouth(fdp, p):
        return p - np.array([0, 0.8, 0]) if fdp.startswith(("2.", "8.")) else p

    codes = {d.code for d in check_labelling(_moved(rig, drop_mouth) | {
        "fapu": dict(rig["fapu"], MNS0=1.05 * rig["fapu"]["ES0"])})}
    assert "order" not in codes and "proportions" in codes

    # One eye's points collapsed onto the nose (the koala of the issue).
    def collapse_eye(fdp, p):
        return np.array([-0.1, -0.5, 0.4]) if fdp in ("3.6", "3.8", "3.12", "3.2", "3.4") else p

    doubts = check_labelling(_moved(rig, collapse_eye))
    mirror = [d for d in doubts if d.code == "mirror"]
    assert mirror and {"3.12", "3.8"} & set(mirror[0].fdps), doubts

    # The nose tip up between the eyes (the Irrlicht dwarf from its shape: its "nose" on its
    # helmet's brim, 0.33 of the way down to the mouth; the corpus 0.51-0.60).
    assert selfcheck.nose_tip_drop(selfcheck.face_points(rig)) > 0.5

    def raise_nose(fdp, p):
        return p + np.array([0, 0.25, 0]) if fdp == "9.3" else p

    doubts = check_labelling(_moved(rig, raise_nose))
    nose = [d for d in doubts if d.code == "proportions"]
    assert nose and "9.3" in nose[0].fdps and "nose tip" in nose[0].message, doubts

    # Upside down: the mouth above the eyes.
    doubts = check_labelling(_moved(rig, lambda fdp, p: p * np.array([1, -1, 1])))
    assert "order" in {d.code for d in doubts}

    # The detector unsure, the views disagreeing, the head not mirrored about the face's plane.
    unsure = copy.deepcopy(rig)
    for entry in unsure["fdp"].values():
        entry["confidence"] = 0.2
    assert [d.code for d in check_labelling(unsure)] == ["confidence"]
    spread = {fdp: 0.1 for fdp in rig["fdp"]}
    assert [d.code for d in check_labelling(rig, spread=spread)] == ["views"]
    assert [d.code for d in check_labelling(rig, asymmetry=0.4)] == ["symmetry"]
    assert check_labelling(rig, asymmetry=0.02, spread={f: 0.02 for f in rig["fdp"]}) == []


def test_mirror_residuals_are_zero_on_a_mirrored_face():
    left = {"3.5": np.array([0.5, 0.0, 0.0]), "3.6": np.array([-0.5, 0.0, 0.0]),
            "8.3": np.array([0.42, -1.1, 0.1]), "8.4": np.array([-0.40, -1.1, 0.1])}
    residual = selfcheck.mirror_residuals(left, set(left))
    assert residual["3.5/3.6"] == pytest.approx(0.01, abs=1e-9)  # the plane moves by 0.005
    assert residual["8.3/8.4"] == pytest.approx(0.01, abs=1e-9)


def test_doubts_in_the_rig_are_validated():
    _, rig = labelled("fixture")
    rig = copy.deepcopy(rig)
    rig["labelling"]["doubts"] = [Doubt("mirror", "left and right differ", ("3.5",)).as_dict()]
    validate_rig(rig)
    rig["labelling"]["doubts"][0]["fdps"] = ["99.1"]
    with pytest.raises(RigError, match=r"labelling\.doubts\[0\]\.fdps\[0\]"):
        validate_rig(rig)
    rig["labelling"]["doubts"][0] = {"code": "mirror", "message": "two\nlines", "fdps": []}
    with pytest.raises(RigError, match="one-line"):
        validate_rig(rig)


# ------------------------------------------------------------------------------------- hints

GOOD = {"right_eye": [-1.0, 0.0, 0.0], "left_eye": [1.0, 0.0, 0.0], "nose_tip": [0.0, -0.8, 0.6],
        "right_mouth_corner": [-0.5, -1.6, 0.1], "left_mouth_corner": [0.5, -1.6, 0.1]}


@pytest.mark.parametrize("content, expected", [
    ([1, 2], "must be a JSON object"),
    ({k: v for k, v in GOOD.items() if k != "nose_tip"}, "nose_tip missing"),
    (dict(GOOD, nose=[0, 0, 0]), "unknown key 'nose'"),
    (dict(GOOD, nose_tip=[0, 0]), r"nose_tip must be \[x, y, z\]"),
    (dict(GOOD, nose_tip=[0, "a", 0]), r"nose_tip must be \[x, y, z\]"),
    (dict(GOOD, left_mouth_corner=GOOD["right_mouth_corner"]), "are the same point"),
    (dict(GOOD, right_mouth_corner=[-0.5, 0, 0], left_mouth_corner=[0.5, 0, 0]),
     "in line with the eyes"),
])
def test_bad_hint_content_is_one_clear_error(content, expected):
    with pytest.raises(HintError, match=expected):
        parse_hints(content, "h.json")


def test_hints_by_fdp_id_and_from_a_file(tmp_path):
    ids = {HINT_NAMES[k]: v for k, v in GOOD.items()}
    assert set(parse_hints(ids)) == set(HINT_NAMES)
    path = tmp_path / "h.json"
    path.write_text("{not json")
    with pytest.raises(HintError, match="not JSON"):
        read_hints(path)
    with pytest.raises(HintError, match="no such hint file"):
        read_hints(tmp_path / "none.json")


def test_cli_bad_hint_file_exit_2_and_nothing_written(tmp_path, capsys):
    hints = tmp_path / "h.json"
    hints.write_text(json.dumps({"left_eye": [0, 0, 0]}))
    out = tmp_path / "face.rig.json"
    assert main(["label", str(FIXTURE_FACE), "-o", str(out), "--hint", str(hints)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "HintError" in err[0] and "missing" in err[0]
    assert not out.exists()


def _face_hints(mesh_vertices: np.ndarray) -> dict:
    """Hints from the bundled face's own landmark vertices (vertex i = landmark i)."""
    lids_r = [33, 133, 159, 145]
    lids_l = [362, 263, 386, 374]
    return {"right_eye": mesh_vertices[lids_r].mean(0).tolist(),
            "left_eye": mesh_vertices[lids_l].mean(0).tolist(),
            "nose_tip": mesh_vertices[4].tolist(),
            "right_mouth_corner": mesh_vertices[61].tolist(),
            "left_mouth_corner": mesh_vertices[291].tolist()}


def test_hints_frame_a_face_the_detector_misses(tmp_path):
    """The bundled face turned upside down and on its side, with nothing else to orient it: five
    hints frame it, and the points are the plain labelling's, turned (the detector finds the
    face in the view the hints frame)."""
    from scipy.spatial.transform import Rotation

    from autofdp.label.labeller import LabelOptions, label_mesh

    mesh, base = labelled("fixture")
    rotation = Rotation.from_euler("xyz", (170, 80, 0), degrees=True).as_matrix()
    turned = copy.copy(mesh)
    turned.vertices = mesh.vertices @ rotation.T
    hints = parse_hints(_face_hints(turned.vertices))
    rig = label_mesh(turned, LabelOptions(hints=hints))
    errors = [np.linalg.norm(np.asarray(rig["fdp"][f]["position"]) @ rotation
                             - np.asarray(e["position"])) / base["fapu"]["ES0"]
              for f, e in base["fdp"].items() if f in rig["fdp"]]
    assert np.median(errors) < 0.02 and rig["labelling"]["doubts"] == []
    assert "hints" in rig["labelling"]


def test_template_labels_when_the_detector_sees_nothing(monkeypatch):
    """Where the detector finds no face even in the view the hints frame, the template is laid
    on the mesh: every point near its feature on the bundled face (within 0.15 ES0 of the
    plain labelling; the template is this face, so the warp is near the identity), the hinted
    points exactly where the hints are."""
    from autofdp.detect.landmarks import FaceLandmarks, LandmarkDetector
    from autofdp.label.labeller import LabelOptions, label_mesh

    mesh, base = labelled("fixture")
    monkeypatch.setattr(LandmarkDetector, "detect",
                        lambda self, image, **kw: FaceLandmarks.none("no face (test)"))
    hints = parse_hints(_face_hints(mesh.vertices))
    rig = label_mesh(mesh, LabelOptions(hints=hints))
    es0 = base["fapu"]["ES0"]
    errors = {f: np.linalg.norm(np.asarray(rig["fdp"][f]["position"])
                                - np.asarray(e["position"])) / es0
              for f, e in base["fdp"].items() if f in rig["fdp"] and not f.startswith("7.")}
    assert np.median(list(errors.values())) < 0.06, errors
    assert max(errors.values()) < 0.3, sorted(errors.items(), key=lambda kv: -kv[1])[:5]
    assert rig["fdp"]["3.5"]["method"] == "hint"
    assert rig["fdp"]["3.4"]["method"].startswith("template")
    assert any("template" in n for n in rig["labelling"]["notes"])


def _suzanne(tmp: Path) -> Path:
    """Blender's Suzanne, subdivided twice, exported as OBJ (skips without Blender)."""
    if shutil.which("blender") is None:
        pytest.skip("blender is not installed (install.sh --test installs it)")
    path = tmp / "suzanne.obj"
    script = (
        "import bpy\n"
        "bpy.ops.wm.read_factory_settings(use_empty=True)\n"
        "bpy.ops.mesh.primitive_monkey_add(size=2)\n"
        "m = bpy.context.active_object.modifiers.new('s', 'SUBSURF'); m.levels = 2\n"
        f"bpy.ops.wm.obj_export(filepath={str(path)!r}, export_materials=False)\n"
    )
    subprocess.run(["blender", "-b", "--python-expr", script], check=True, capture_output=True,
                   timeout=300)
    return path


SUZANNE_HINTS = {"right_eye": [-0.38689, 0.23076, 0.80755], "left_eye": [0.38213, 0.23069, 0.80896],
                 "nose_tip": [0.0, -0.18852, 0.81522],
                 "right_mouth_corner": [-0.11866, -0.81372, 0.7074],
                 "left_mouth_corner": [0.11866, -0.81372, 0.7074]}


def test_suzanne_labels_from_its_shape_and_from_hints(tmp_path, capsys):
    """The issue's monkey: the detector labels the side of its head and an ear (doubted); the
    five points its shape gives (geometry_hints) label it without doubt, with --auto-orient as
    plainly (checked on the overview); five hints (picked by eye on a render) label it too."""
    mesh = _suzanne(tmp_path)
    out = tmp_path / "s.rig.json"
    status = main(["label", str(mesh), "-o", str(out), "--auto-orient", "--no-regions", "-q"])
    assert status == 0, capsys.readouterr().err
    rig = json.loads(out.read_text())
    assert rig["labelling"]["doubts"] == []
    assert any("the shape gives" in n for n in rig["labelling"]["notes"])
    p = selfcheck.face_points(rig)
    eyes = np.array(SUZANNE_HINTS["left_eye"]) - np.array(SUZANNE_HINTS["right_eye"])
    # The shape's eyes within 0.1 hand-picked eye distances of the hand-picked ones (the
    # socket's middle against a click on the eyeball).
    for fdp, name in (("3.5", "left_eye"), ("3.6", "right_eye"), ("9.3", "nose_tip")):
        gap = np.linalg.norm(np.asarray(rig["fdp"][fdp]["position"])
                             - SUZANNE_HINTS[name]) / np.linalg.norm(eyes)
        assert gap < 0.1, (fdp, gap)
    assert abs(p["9.3"][0]) < 0.02  # the nose tip on the plane of symmetry
    assert p["4.3"][1] > p["3.5"][1] > p["9.3"][1] > p["8.1"][1] > p["8.2"][1]
    hints = tmp_path / "h.json"
    hints.write_text(json.dumps(SUZANNE_HINTS))
    out2 = tmp_path / "h.rig.json"
    assert main(["label", str(mesh), "-o", str(out2), "--hint", str(hints), "--no-regions",
                 "-q"]) == 0, capsys.readouterr().err
    rig = json.loads(out2.read_text())
    p = selfcheck.face_points(rig)
    assert p["3.5"][0] > 0.3 and p["3.6"][0] < -0.3  # the eyes on their sides
    assert p["4.3"][1] > p["3.5"][1] > p["9.3"][1] > p["8.1"][1] > p["8.2"][1]
    assert {"10.1", "10.2"} <= set(rig["fdp"])  # its ears


#: The goat's five points picked by eye on a render of the file (mesh coordinates).
GOAT_HINTS = {"right_eye": [-0.62534, 3.08657, -2.13173], "left_eye": [-0.88827, 3.2095, 3.28978],
              "nose_tip": [-5.15724, 0.15222, 0.57586],
              "right_mouth_corner": [-3.25285, -1.40765, -0.69604],
              "left_mouth_corner": [-3.1873, -1.41546, 1.89257]}


def _goat():
    from conftest import MESHES

    goat = MESHES / "goathead" / "goathead.obj"
    if not goat.is_file():
        pytest.skip(f"{goat} is not available")
    return goat


@needs_shared
def test_goat_with_hints_writes_a_rig(tmp_path):
    """The corpus's goat with five hints (picked by eye on a render of the file) labels without
    doubt (exit 0; it was 4 before the lips were traced along its slit): the eyes, brows and
    nose on their features, the lips along the mouth (the overview and close renders looked
    at), in a face's order."""
    goat = _goat()
    hints = tmp_path / "h.json"
    hints.write_text(json.dumps(GOAT_HINTS))
    out = tmp_path / "goat.rig.json"
    assert main(["label", str(goat), "-o", str(out), "--hint", str(hints), "--no-regions",
                 "-q"]) == 0
    rig = json.loads(out.read_text())
    assert rig["labelling"]["doubts"] == []
    p = selfcheck.face_points(rig)
    assert p["4.3"][1] > p["3.5"][1] > p["9.3"][1] > p["9.15"][1] > p["8.1"][1] > p["8.2"][1]
    assert p["8.2"][1] > p["2.1"][1]
    assert rig["fdp"]["8.1"]["method"] == "template+lip_line"
    # The lips' middles on the snout's front, within the mouth's width of the corners' middle
    # (the template's bunched 0.1 ES0 under the snout's tip, behind the slit).
    corners = 0.5 * (p["8.3"] + p["8.4"])
    assert np.linalg.norm(p["8.1"] - corners) < np.linalg.norm(p["8.3"] - p["8.4"])
    assert p["3.7"][0] > p["3.11"][0] > 0 > p["3.8"][0] > p["3.12"][0]


@needs_shared
def test_goat_labels_from_its_shape(tmp_path, capsys):
    """The goat labels automatically, plainly and with --auto-orient (exit 0, no doubt; it
    was exit 2: its mouth shows as two corner pockets, no cluster crosses the plane): the
    mouth from the mirrored pockets, its lips traced along the slit between them (the
    overview and close renders of the snout and eyes looked at)."""
    goat = _goat()
    hand = {name: np.asarray(p) for name, p in GOAT_HINTS.items()}
    es = np.linalg.norm(hand["left_eye"] - hand["right_eye"])
    rigs = {}
    for flags in ((), ("--auto-orient",)):
        out = tmp_path / f"goat{len(flags)}.rig.json"
        status = main(["label", str(goat), "-o", str(out), "--no-regions", "-q", *flags])
        assert status == 0, (flags, capsys.readouterr().err)
        rigs[flags] = rig = json.loads(out.read_text())
        assert rig["labelling"]["doubts"] == []
        assert any("the shape gives" in n for n in rig["labelling"]["notes"])
    rig = rigs[()]
    at = {fdp: np.asarray(e["position"]) for fdp, e in rig["fdp"].items()}
    # The corners at the pockets' bottom-back ends, within two of the goat's vertex spacings
    # (0.08 eye distances each) of the corners picked by eye (measured 0.07 and 0.09).
    assert np.linalg.norm(at["8.4"] - hand["right_mouth_corner"]) < 0.15 * es
    assert np.linalg.norm(at["8.3"] - hand["left_mouth_corner"]) < 0.15 * es
    # The eyes in their sockets: the middle of the sockets' rings against a click on the
    # eyeball (measured 0.14 and 0.15).
    assert np.linalg.norm(at["3.6"] - hand["right_eye"]) < 0.25 * es
    assert np.linalg.norm(at["3.5"] - hand["left_eye"]) < 0.25 * es
    assert rig["fdp"]["8.1"]["method"] == "template+lip_line"
    p = selfcheck.face_points(rig)
    # The lips' middles between the corners' pockets, on the midline, in a face's order.
    for fdp in ("8.1", "2.2", "2.3", "8.2"):
        assert p["8.4"][0] < p[fdp][0] < p["8.3"][0] and abs(p[fdp][0]) < 0.05, fdp
    assert p["4.3"][1] > p["3.5"][1] > p["9.3"][1] > p["9.15"][1] > p["8.1"][1] > p["8.2"][1]
    # On the slit: within 0.1 eye distances of the lips traced from the corners picked by
    # eye (measured 0.03-0.07; the traced lines share the slit, not their corners).
    hints = tmp_path / "h.json"
    hints.write_text(json.dumps(GOAT_HINTS))
    out = tmp_path / "hinted.rig.json"
    assert main(["label", str(goat), "-o", str(out), "--hint", str(hints), "--no-regions",
                 "-q"]) == 0
    hinted = json.loads(out.read_text())["fdp"]
    for fdp in ("8.1", "8.2", "2.2", "2.3"):
        gap = np.linalg.norm(at[fdp] - hinted[fdp]["position"]) / es
        assert gap < 0.1, (fdp, gap)
    # With --auto-orient, the same points.
    turned = rigs[("--auto-orient",)]["fdp"]
    assert max(np.linalg.norm(at[f] - turned[f]["position"]) for f in at) < 1e-3 * es


def test_lips_behind_the_mouth_corners_are_doubted():
    """The bundled face's outer upper-lip points moved 0.6 ES0 back from the corners (as the
    bison's lips traced along its open snout's gape went, 1.31 behind them, on its cheeks):
    a ``lips`` doubt naming them; the face as labelled has none (its lips at most 0.1 ES0
    behind the corners)."""
    _, rig = labelled("fixture")
    p = selfcheck.face_points(rig)
    assert max(selfcheck.lips_off_corners(p).values()) < 0.1
    moved = _moved(rig, lambda fdp, q: q - [0.0, 0.0, 0.6] if fdp in ("8.5", "8.6") else q)
    doubts = check_labelling(moved)
    assert [d.code for d in doubts] == ["lips"], doubts
    assert set(doubts[0].fdps) == {"8.5", "8.6"}


def test_ears_beyond_the_head_are_doubted():
    """ICT's ear lobes moved 1.5 ES0 farther back (as the Wuson bison's ear search went, onto
    its shoulders, 2.58-3.22 ES0 from the pupils): an ``ears`` doubt naming them; as labelled
    ICT has none (its ears at most 2.01 ES0 from the nearer pupil)."""
    _, rig = labelled("ict")
    p = selfcheck.face_points(rig)
    assert max(selfcheck.ears_from_pupils(p).values()) < 2.2
    moved = _moved(rig, lambda fdp, q: q - [0.0, 0.0, 1.5] if fdp in ("10.5", "10.6") else q)
    doubts = check_labelling(moved)
    assert [d.code for d in doubts] == ["ears"], doubts
    assert set(doubts[0].fdps) == {"10.5", "10.6"}


def test_skull_points_beyond_the_head_are_doubted():
    """ICT's back of the head 11.6 moved 2 ES0 farther back (as the Wuson bison's went, onto
    the back of its body, 6.44 ES0 from the pupils' middle): a ``skull`` doubt naming it; as
    labelled ICT has none (11.4 2.36, 11.6 2.70 ES0 from the pupils' middle)."""
    _, rig = labelled("ict")
    p = selfcheck.face_points(rig)
    reach = selfcheck.skull_from_eyes(p)
    assert set(reach) == {"11.4", "11.6"} and max(reach.values()) < 2.8
    moved = _moved(rig, lambda fdp, q: q - [0.0, 0.0, 2.0] if fdp == "11.6" else q)
    doubts = check_labelling(moved)
    assert [d.code for d in doubts] == ["skull"], doubts
    assert doubts[0].fdps == ("11.6",)


def test_a_lower_lip_behind_the_upper_lip_is_doubted():
    """The bundled face's lower lip's middle 8.2 and 2.3 moved 0.6 ES0 back (as the Wuson
    bison's stayed by its mouth corners under its overhanging muzzle, 0.54 behind the upper
    lip): a ``lips`` doubt naming them; as labelled the face has none (0.11 ES0 behind 8.1),
    nor with 8.2 alone moved back (2.3, then in front of it, is on the lip)."""
    _, rig = labelled("fixture")
    assert selfcheck.lower_lip_setback(selfcheck.face_points(rig)) < 0.15
    moved = _moved(rig, lambda fdp, q: q - [0.0, 0.0, 0.6] if fdp in ("8.2", "2.3") else q)
    doubts = check_labelling(moved)
    assert [d.code for d in doubts] == ["lips"], doubts
    assert doubts[0].fdps == ("2.3", "8.2")
    alone = _moved(rig, lambda fdp, q: q - [0.0, 0.0, 0.6] if fdp == "8.2" else q)
    assert selfcheck.lower_lip_setback(selfcheck.face_points(alone)) < 0.15


def test_profile_break_is_the_largest_step_back():
    """Steps forward (a chin's bulge) are no break; a step back is, a ray that misses after a
    hit is an infinite one, two misses in a row add none."""
    assert selfcheck.profile_break(np.array([0.1, 0.05, 0.0, 0.08, 0.1])) == pytest.approx(0.05)
    assert selfcheck.profile_break(np.array([0.2, 0.18, -0.2, -0.2])) == pytest.approx(0.38)
    assert selfcheck.profile_break(np.array([0.2, -np.inf, -np.inf])) == np.inf
    assert selfcheck.profile_break(np.array([0.2])) == 0.0


def _chin_profile(mesh, rig) -> np.ndarray:
    from autofdp.label.labeller import chin_profile
    from autofdp.render.raycast import SurfaceCaster

    frame = FaceFrame.from_dict(rig["frame"])
    p = selfcheck.face_points(rig)
    plane = selfcheck.plane_of_symmetry(p, set(selfcheck.landmark_points(rig)))
    caster = SurfaceCaster(mesh.vertices, mesh.surface.faces)
    return chin_profile(caster, p, plane, frame.origin, frame.axes, float(rig["fapu"]["ES0"]))


def test_a_chin_off_the_lower_jaw_is_doubted():
    """The bundled face's profile from the lower lip down to the chin is one surface (steps
    back at most 0.05 ES0); its chin 2.1 moved 1 ES0 down, below the jaw (as the Wuson bison's
    went onto its hanging dewlap: a step back of 0.40 ES0), breaks it: a ``chin`` doubt."""
    mesh, rig = labelled("fixture")
    assert selfcheck.profile_break(_chin_profile(mesh, rig)) < 0.05
    moved = _moved(rig, lambda fdp, q: q - [0.0, 1.0, 0.0] if fdp == "2.1" else q)
    profile = _chin_profile(mesh, moved)
    assert selfcheck.profile_break(profile) > selfcheck.PROFILE_BREAK_LIMIT
    doubts = check_labelling(moved, chin_profile=profile)
    assert "chin" in [d.code for d in doubts], doubts


def _jaw_widths(mesh, rig) -> dict[str, np.ndarray]:
    from autofdp.label.labeller import jaw_widths
    from autofdp.render.raycast import SurfaceCaster

    frame = FaceFrame.from_dict(rig["frame"])
    caster = SurfaceCaster(mesh.vertices, mesh.surface.faces)
    return jaw_widths(caster, selfcheck.face_points(rig), frame.origin, frame.axes,
                      float(rig["fapu"]["ES0"]))


def test_jaw_corners_in_front_of_a_broader_head_are_doubted():
    """The bundled face's jaw corners are the widest of its head at their height (its mask
    reaches at most 0.33 ES0 farther out behind them, toward its ears); moved 0.5 ES0 in toward
    the midline (as the Wuson bison's sat on its cheek, its neck and shoulders 0.94 ES0 farther
    out behind them): a ``jaw`` doubt naming both."""
    mesh, rig = labelled("fixture")
    widths = _jaw_widths(mesh, rig)
    assert set(widths) == {"2.13", "2.14"}
    assert max(selfcheck.jaw_widening(selfcheck.face_points(rig), widths).values()) < 0.35
    assert check_labelling(rig, jaw_widths=widths) == []

    def inward(fdp, q):
        return q * [1.0 - 0.5 / abs(q[0]), 1.0, 1.0] if fdp in ("2.13", "2.14") else q

    moved = _moved(rig, inward)
    widths = _jaw_widths(mesh, moved)
    assert min(selfcheck.jaw_widening(selfcheck.face_points(moved), widths).values()) > 0.7
    doubts = check_labelling(moved, jaw_widths=widths)
    assert [d.code for d in doubts] == ["jaw"], doubts
    assert doubts[0].fdps == ("2.13", "2.14")


def _front_depths(vertices, faces, rig) -> dict[str, float]:
    from autofdp.label.labeller import front_depths
    from autofdp.render.raycast import SurfaceCaster

    frame = FaceFrame.from_dict(rig["frame"])
    points = selfcheck.face_points(rig)
    looked = {i: points[i] for i in selfcheck.landmark_points(rig) if i in points}
    return front_depths(SurfaceCaster(vertices, faces), looked, frame.origin, frame.axes,
                        float(rig["fapu"]["ES0"]))


def test_a_face_hidden_from_its_front_is_doubted():
    """The bundled face's landmark points are seen from in front (a ray along the face's -z
    meets each first); behind a plate 0.5 ES0 in front of the face (as Panda3D's sample panda's
    were, labelled from its shape with the face frame looking up into its cut neck: 0.05 of
    them seen, exit 0 and no doubt before this check) none is: a ``front`` doubt."""
    mesh, rig = labelled("fixture")
    faces = np.asarray(mesh.surface.faces)
    depths = _front_depths(mesh.vertices, faces, rig)
    p = selfcheck.face_points(rig)
    assert len(selfcheck.front_hidden(p, depths)) <= 0.1 * len(depths)
    assert check_labelling(rig, front_depths=depths) == []

    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    z = max(q[2] for q in p.values()) + 0.5
    corners = np.array([[-4.0, -4.0, z], [4.0, -4.0, z], [4.0, 4.0, z], [-4.0, 4.0, z]])
    plate = frame.origin + es0 * corners @ frame.axes
    n = len(mesh.vertices)
    vertices = np.vstack([mesh.vertices, plate])
    faces = np.vstack([faces, [[n, n + 1, n + 2], [n, n + 2, n + 3]]])
    depths = _front_depths(vertices, faces, rig)
    assert selfcheck.front_hidden(p, depths) == sorted(depths, key=selfcheck._sort_key)
    doubts = check_labelling(rig, front_depths=depths)
    assert [d.code for d in doubts] == ["front"], doubts
    assert set(doubts[0].fdps) == set(depths)


def _crown(vertices, faces, rig) -> np.ndarray:
    from autofdp.label.labeller import crown_heights
    from autofdp.render.raycast import SurfaceCaster

    frame = FaceFrame.from_dict(rig["frame"])
    return crown_heights(SurfaceCaster(vertices, faces), selfcheck.face_points(rig),
                         frame.origin, frame.axes, float(rig["fapu"]["ES0"]))


def _pyramid(apex: np.ndarray, base: float, half: float, start: int):
    """A four-sided pyramid (face frame, ES0) standing on y = ``base`` up to ``apex``: its
    vertices and triangles (indices from ``start``)."""
    x, _, z = apex
    corners = [[x - half, base, z - half], [x + half, base, z - half],
               [x + half, base, z + half], [x - half, base, z + half]]
    v = np.array([*corners, apex], float)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4], [0, 2, 1], [0, 3, 2]]) + start
    return v, f


@needs_shared
def test_ears_on_the_cheeks_of_a_head_whose_ears_stand_on_top_are_doubted():
    """ICT's head seen from above is a dome (its top falls from the face's plane outward:
    no rise, its ears where the side search put them: no doubt). With two ears standing on
    its top, 1 ES0 out from the plane (as Panda3D's low-poly walking panda's do: its ears on
    top, the side search's ear points on its cheeks, exit 0 and no doubt before this check:
    the panda's mesh is in panda3d's 53 MB wheel, not installed for the tests), the same ear
    points are on the side of the head below the ears: an ``ears`` doubt naming them all."""
    mesh, rig = labelled("ict")
    faces = np.asarray(mesh.surface.faces)
    crown = _crown(mesh.vertices, faces, rig)
    assert all(rise < 0.05 for rise, _, _ in selfcheck.ears_on_top(crown).values())
    assert check_labelling(rig, crown=crown) == []

    p = selfcheck.face_points(rig)
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    # The top of the head on the plane at the ears' depth, where they stand.
    depth = p["3.7"][2] - 1.2
    top = float(np.nanmax(crown[np.argmin(np.abs(selfcheck.CROWN_XS))]))
    vertices, all_faces = [mesh.vertices], [faces]
    n = len(mesh.vertices)
    for side in (1.0, -1.0):
        v, f = _pyramid(np.array([side * 1.0, top + 0.8, depth]), top - 0.6, 0.3, n)
        vertices.append(frame.origin + es0 * v @ frame.axes)
        all_faces.append(f)
        n += len(v)
    crown = _crown(np.vstack(vertices), np.vstack(all_faces), rig)
    rises = selfcheck.ears_on_top(crown)
    assert all(rise > 2 * selfcheck.CROWN_EAR_RISE for rise, _, _ in rises.values()), rises
    doubts = check_labelling(rig, crown=crown)
    assert [d.code for d in doubts] == ["ears"], doubts
    assert set(doubts[0].fdps) == {i for i in selfcheck.EAR_POINTS if i in rig["fdp"]}


@needs_shared
def test_ear_points_go_onto_ears_that_stand_on_the_head_s_top(tmp_path):
    """An animal's ears stand on its head's top, above where the side search looks (Panda3D's
    walking panda: its ear points were on its cheeks, doubted since the check above). The
    labeller now puts each side's points on such an ear: here ICT's head with two pyramids
    on its top, the top of each ear at its apex, the rest on the pyramid, and no doubt."""
    from autofdp.io.mesh import load_mesh
    from autofdp.label.labeller import label_mesh

    mesh, rig = labelled("ict")
    faces = np.asarray(mesh.surface.faces)
    crown = _crown(mesh.vertices, faces, rig)
    p = selfcheck.face_points(rig)
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    # Short ears (as the panda's: tips 2.3 ES0 above the pupils; taller ones are beyond the
    # head for the ears check, 2.7 ES0 from the nearer pupil).
    depth = p["3.7"][2] - 1.0
    top = float(np.nanmax(crown[np.argmin(np.abs(selfcheck.CROWN_XS))]))
    vertices, all_faces, apexes = [mesh.vertices], [faces], {}
    n = len(mesh.vertices)
    for side, tip in ((1.0, "10.1"), (-1.0, "10.2")):
        apex = np.array([side * 0.8, top + 0.3, depth])
        v, f = _pyramid(apex, top - 0.6, 0.25, n)
        vertices.append(frame.origin + es0 * v @ frame.axes)
        all_faces.append(f)
        apexes[tip] = apex
        n += len(v)
    path = tmp_path / "eared.obj"
    with path.open("w") as out:
        out.writelines(f"v {x:.7g} {y:.7g} {z:.7g}\n" for x, y, z in np.vstack(vertices))
        out.writelines(f"f {a} {b} {c}\n" for a, b, c in np.vstack(all_faces) + 1)
    eared = label_mesh(load_mesh(path))
    assert [d["code"] for d in eared["labelling"]["doubts"]] == []
    q = selfcheck.face_points(eared)
    for tip, apex in apexes.items():
        assert np.linalg.norm(q[tip] - apex) < 0.15, (tip, q[tip], apex)
        ear = [i for i in selfcheck.EAR_POINTS[0 if tip == "10.1" else 1::2] if i in q]
        assert all(q[i][1] > top - 0.7 and abs(q[i][0] - apex[0]) < 0.4 for i in ear), \
            {i: q[i] for i in ear}
