"""Heads made by others: characters from Debian's ``assimp-testmodels``, converted at test time.

Each model is converted into ``tmp_path`` with ``assimp export`` (``assimp-utils``), labelled
with ``--auto-orient``, and checked against what its overview showed when looked at (the
README's stylized-heads table): the mannequin's face labels (exit 0, no doubt, the key points
near points picked by eye); the dwarf under a horned helmet and the bison do not, and say so
(exit 2), where the dwarf was exit 0 with every point off its feature (its "eyes" on its horns'
bases, its "nose" on its helmet's brim: the self-check's nose-tip drop, ``selfcheck.py``).
The tests skip when ``assimp`` or the package is absent (``install.sh --test`` installs both).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from autofdp.cli import main

MODELS = Path("/usr/share/assimp/models")


def _converted(tmp: Path, model: str) -> Path:
    """``model`` (a path under :data:`MODELS`) exported by assimp as an OBJ in ``tmp``."""
    source = MODELS / model
    if shutil.which("assimp") is None:
        pytest.skip("assimp is not installed (install.sh --test installs assimp-utils)")
    if not source.is_file():
        pytest.skip(f"{source} is not available (install.sh --test installs assimp-testmodels)")
    out = tmp / (source.stem.lower() + ".obj")
    subprocess.run(["assimp", "export", str(source), str(out)], check=True,
                   capture_output=True, timeout=120)
    return out


def _label(mesh: Path, capsys) -> tuple[int, dict | None, str]:
    """``autofdp label MESH --auto-orient``: the exit status, the rig (None when none was
    written) and the error output."""
    rig_path = mesh.with_suffix(".rig.json")
    status = main(["label", str(mesh), "-o", str(rig_path), "--auto-orient", "--no-regions",
                   "--no-overview", "-q"])
    rig = json.loads(rig_path.read_text()) if rig_path.is_file() else None
    return status, rig, capsys.readouterr().err


#: Points picked by eye on renders of the converted mannequin (``BLEND/HUMAN.blend``, (c) 2010
#: Tobias Rittig; assimp keeps Blender's axes: +Z up, the face toward -Y): the nose tip is the
#: tip of its profile in a side view (the head's most forward vertex); the eyes the middles of
#: the hollows under the brow in a front view (no eyeballs are modelled: the hollow is about
#: 0.2 units = half an eye distance across); the chin the bottom of the chin's front in the side
#: view; each put on the surface by a ray from in front. Mesh units; the face's own left is +X.
MANNEQUIN_PICKED = {"3.5": [0.2, -0.367, 4.95], "3.6": [-0.2, -0.367, 4.95],
                    "9.3": [0.0, -0.586, 4.711], "2.1": [0.0, -0.458, 4.22]}

#: How near (in the labelling's ES0) each labelled point must be to its pick: the nose tip is a
#: sharp feature (measured 0.07); the chin's bottom and the eyes' hollows are broad (half an
#: eye distance across), whose middles a click finds only to about a third of that (measured
#: 0.10, and 0.03 / 0.11). A point on the next feature (the eye on the brow, the nose tip on
#: the upper lip) is 0.4 ES0 or more away.
MANNEQUIN_TOLERANCE = {"3.5": 0.2, "3.6": 0.2, "9.3": 0.15, "2.1": 0.2}


@pytest.mark.slow
def test_the_mannequin_labels_with_auto_orient(tmp_path, capsys):
    """A stylized human head without eyeballs or lips (a smooth mannequin, whole body, +Z up):
    with --auto-orient it labels on the occlusion-curvature look (exit 0, no doubt); the eyes,
    brows, nose and chin on their features (the overview and a close render looked at)."""
    mesh = _converted(tmp_path, "BLEND/HUMAN.blend")
    status, rig, err = _label(mesh, capsys)
    assert status == 0, err
    assert rig["labelling"]["doubts"] == []
    es0 = rig["fapu"]["ES0"]
    for fdp, picked in MANNEQUIN_PICKED.items():
        gap = np.linalg.norm(np.asarray(rig["fdp"][fdp]["position"]) - picked) / es0
        assert gap < MANNEQUIN_TOLERANCE[fdp], (fdp, gap)
    p = {fdp: np.asarray(e["position"]) for fdp, e in rig["fdp"].items()}
    # No lips are modelled: the mouth's corners lie where a mouth would be, either side of the
    # midline between the nose tip and the chin.
    for corner, side in (("8.3", 1), ("8.4", -1)):
        assert side * p[corner][0] > 0.05 and p["2.1"][2] < p[corner][2] < p["9.3"][2], corner


@pytest.mark.slow
def test_the_horned_dwarf_says_it_cannot_label(tmp_path, capsys):
    """Irrlicht's dwarf (``COB/dwarf.cob``, low-poly, its eyes barely cut under a helmet's brim,
    no texture in the package): no look finds its face, and the shape's first five points put
    the eyes on the horns' bases and the nose tip on the brim between them, which labelled
    without doubt (exit 0) before the self-check measured how high the nose tip is (0.33 of
    the way from the eyes to the mouth, against 0.43-0.73 on the corpus, Suzanne and the
    goat). Now every set is doubted or turned away: exit 2, no rig."""
    mesh = _converted(tmp_path, "COB/dwarf.cob")
    status, rig, err = _label(mesh, capsys)
    assert status == 2, (status, rig and rig["labelling"]["doubts"])
    assert rig is None
    assert "no face found" in err


#: Points picked by eye on renders of the converted bison (``OBJ/WusonOBJ.obj``: +Y up, the
#: face toward -Z, a whole body; mesh units, ES about 0.29): the eyes the middles of the
#: sockets' rings in a side view (mirrored), the nose tip the snout's most forward point in the
#: side view, the mouth's corners the back ends of its open gape; the eyes are put on the surface
#: by a ray from in front (+Z) in the test, as the hints are.
BISON_PICKED = {"right_eye": [0.146, 0.917, -1.342], "left_eye": [-0.146, 0.917, -1.342],
                "nose_tip": [0.0, 0.666, -1.619], "right_mouth_corner": [0.13, 0.65, -1.30],
                "left_mouth_corner": [-0.13, 0.65, -1.30]}

#: Where the muzzle's lower front edge (the upper lip of its gape) crosses the midline on the
#: converted bison (mesh units): the column trace's 8.1, checked by eye on close-up renders
#: (front, side and below) to sit on that edge, not picked independently of the code.
BISON_UPPER_LIP = [0.0, 0.58, -1.476]

#: Where the bison's lower jaw's front ends at the bottom on the midline (mesh units): the
#: trace's 8.2 (the chin boss 2.10 with it), checked by eye on close-up renders (front, side,
#: below, three-quarter) to sit on the jaw's front below the overhanging muzzle, not on the
#: gape by the corners (0.31 ES behind it) nor on the dewlap (2.1 was 1.5 ES away).
BISON_LOWER_LIP = [0.0, 0.523, -1.371]


#: The middles of the bison's ears (mesh units, its own left ear at -X): the mean of the ear
#: points 10.1-10.9 (odd) and 10.2-10.10 (even) that the ear search beside its broad neck
#: found (``head_points.ear_bump``), checked by eye on close-up renders (front, side, below,
#: three-quarter) to sit on its small ears behind the horns, not on the neck or shoulders.
#: Every ear point lies within 0.22 ES of its ear's middle (the ears are about 0.3 ES high).
BISON_EARS = {"left": [-0.313, 1.037, -1.144], "right": [0.313, 1.037, -1.145]}

#: The top of the bison's head 11.4 (mesh units): the head's top on the midline straight above
#: its ears, behind its horns (``head_points._skull_on_head``; the ray down the middle of the
#: whole body had met its back's hump, 4.17 ES0 from the pupils), checked by eye on close-ups
#: (front, side, below, three-quarter), not picked independently of the code.
BISON_HEAD_TOP = [0.0, 1.225, -1.189]


@pytest.mark.slow
def test_the_bison_says_it_cannot_label(tmp_path, capsys):
    """The Wuson bison (``OBJ/WusonOBJ.obj``, whole body, untextured): the landmark model sees
    no face in any look or orientation. The shape's first set of five points is its face (the
    eyes in their sockets, the nose tip on the snout's front, the mouth's corners at the back
    of its open gape: within 0.15 ES of the points picked by eye, a third of the eye sockets'
    width; the tail, tried first before MOUTH_REACH, was 7.3 ES away). Its lips, which the
    sweep traced onto the cheeks (``lips`` doubt, 1.31 ES0 behind the corners), are traced in
    columns seen from in front: the upper lip's middle 8.1 on the muzzle's lower front edge
    (within 0.15 ES of :data:`BISON_UPPER_LIP`; the sweep put it 0.83 ES away, behind the
    corners). The lower lip, traced by the corners under the overhanging muzzle (0.54 ES0
    behind 8.1: a ``lips`` doubt), goes onto the lower jaw's front (8.2 within 0.1 ES of
    :data:`BISON_LOWER_LIP`), the chin, which the template put on the hanging dewlap (a
    ``chin`` doubt: the profile below the lower lip breaks), onto the jaw's underside
    (within 0.1 ES of the lower lip's height, in front of the corners). Its ears, which the
    side search put on its shoulders (``ears``: a neck and shoulders broader than the ears),
    are the bumps beside them (every ear point within 0.3 ES of :data:`BISON_EARS`). Its jaw
    corners on the cheek at the mouth's height, in front of the neck (``jaw``: the head
    behind them 0.94 ES0 farther out) are not yet placed: exit 2, no rig. Its skull's
    points, which went onto its back's hump and its body's back end (``skull``), are the top
    of its head above its ears (within 0.15 ES of :data:`BISON_HEAD_TOP`) and missing (the
    back of its head joins its body)."""
    from autofdp.geometry.normals import vertex_normals
    from autofdp.io.mesh import load_mesh
    from autofdp.label.geometry_hints import shape_hint_sets
    from autofdp.render.raycast import SurfaceCaster
    from autofdp.render.shading import ambient_occlusion

    mesh_path = _converted(tmp_path, "OBJ/WusonOBJ.obj")
    mesh = load_mesh(mesh_path)
    vertices, faces = np.asarray(mesh.vertices, float), mesh.surface.faces
    sets = shape_hint_sets(vertices, faces, vertex_normals(vertices, faces),
                           ambient_occlusion(vertices, faces), SurfaceCaster(vertices, faces))
    assert sets
    caster = SurfaceCaster(vertices, faces)
    picks = dict(BISON_PICKED)
    for name in ("right_eye", "left_eye"):
        origin = np.array([[*picks[name][:2], -3.0]])
        picks[name] = caster.cast(origin, np.array([[0.0, 0.0, 1.0]])).point[0]
    es = np.linalg.norm(np.subtract(picks["left_eye"], picks["right_eye"]))
    for name, picked in picks.items():
        gap = np.linalg.norm(sets[0].points[name] - picked) / es
        assert gap < 0.15, (name, gap)
    from autofdp.label import labeller

    options = labeller.LabelOptions(hints=sets[0].points, hint_source="the shape")
    shaped = labeller._label_with_hints(mesh, labeller.LandmarkDetector(), options,
                                        labeller._Stage(options), from_shape=True)
    upper_lip = np.asarray(shaped["fdp"]["8.1"]["position"])
    assert np.linalg.norm(upper_lip - BISON_UPPER_LIP) / es < 0.15, upper_lip
    lower_lip = np.asarray(shaped["fdp"]["8.2"]["position"])
    assert np.linalg.norm(lower_lip - BISON_LOWER_LIP) / es < 0.1, lower_lip
    chin = np.asarray(shaped["fdp"]["2.1"]["position"])
    corners_z = 0.5 * (picks["left_mouth_corner"][2] + picks["right_mouth_corner"][2])
    assert abs(chin[1] - lower_lip[1]) / es < 0.1 and chin[2] < corners_z, chin  # -Z: front
    for side, ids in (("left", range(1, 11, 2)), ("right", range(2, 11, 2))):
        for k in ids:
            ear = np.asarray(shaped["fdp"][f"10.{k}"]["position"])
            assert np.linalg.norm(ear - BISON_EARS[side]) / es < 0.3, (k, ear)
    doubts = {d["code"]: d["fdps"] for d in shaped["labelling"]["doubts"]}
    assert doubts == {"jaw": ["2.13", "2.14"]}, doubts
    head_top = np.asarray(shaped["fdp"]["11.4"]["position"])
    assert np.linalg.norm(head_top - BISON_HEAD_TOP) / es < 0.15, head_top
    assert "11.6" not in shaped["fdp"] and "joins a body" in shaped["missing"]["11.6"]
    status, rig, err = _label(mesh_path, capsys)
    assert status == 2, (status, rig and rig["labelling"]["doubts"])
    assert "no face found" in err
