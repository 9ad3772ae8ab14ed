"""How the rig moves: each FAP means what Table C-1 says, fields are smooth, parts are carried.

The bundled face (always there) and, when ../shared is present, ICT FaceKit and MakeHuman: real
meshes made by others. The artist-made expression shapes are not read here (they measure the
motion in the README; the product and its tests never learn from them).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import labelled

from autofdp.animate.deform import Deformer, unidirectional_faps
from autofdp.fapu import FaceFrame
from autofdp.geometry.components import connected_parts
from autofdp.resources import fap_table
from autofdp.rig.facedeftable import SHEPARD_FLOOR, blend_group, field_directions, translation_faps
from autofdp.rig.regions import Region
from autofdp.workflow import add_animation_data

_rigs: dict[str, tuple] = {}


def rigged(name: str):
    """(mesh, rig with animation data, Deformer) of a labelled mesh, once per session."""
    if name not in _rigs:
        mesh, labels = labelled(name)
        rig = add_animation_data(mesh, copy.deepcopy(labels))
        _rigs[name] = (mesh, rig, Deformer(mesh.vertices, rig))
    return _rigs[name]


def _move(deformer: Deformer, fap: int, value: float) -> np.ndarray:
    values = np.zeros((1, 69))
    values[0, fap] = value
    return deformer.deform(values)[0].astype(float) - deformer.neutral


def _table_axis(rig: dict, fap: int) -> np.ndarray:
    row = fap_table()[fap]
    axis = FaceFrame.from_dict(rig["frame"]).to_mesh_direction(
        np.array([float(row["dx"]), float(row["dy"]), float(row["dz"])]))
    return axis / np.linalg.norm(axis)


# Table C-1: a FAP of value v moves its FDP by v x FAPU / 1024 along the table's direction. The
# jaw's rotation is linear in its angle, so its chin is checked at a small value, where an arc
# and its chord differ by far less than this; a lid's angle is set for the full closure.
ALONG_TOLERANCE = 0.05


@pytest.mark.parametrize("name", ["fixture", "ict"])
def test_every_fap_moves_its_fdp_by_its_value_along_table_c1(name):
    mesh, rig, deformer = rigged(name)
    fdp = rig["fdp"]
    checked = []
    for fap, (point, unit, _) in translation_faps().items():
        if point not in fdp or (str(fap) not in rig["facedeftables"]
                                and str(fap) not in rig["rotations"]):
            continue
        # A lid turns about the eyeball: its angle is set so that 1024 closes the opening.
        is_lid = rig["rotations"].get(str(fap), {}).get("kind") == "lid"
        value = 1024.0 if is_lid else 64.0
        expected = value * rig["fapu"][unit + "0"] / 1024.0
        moved = _move(deformer, fap, value)[fdp[point]["vertex"]] @ _table_axis(rig, fap)
        assert moved == pytest.approx(expected, rel=ALONG_TOLERANCE), (fap, point)
        checked.append(fap)
    assert len(checked) >= 40, checked


@pytest.mark.parametrize("name", ["fixture", "ict"])
def test_fields_are_blended_so_equal_values_do_not_add_up(name):
    # All the FAPs that move points the same way (e.g. every lip point down), at one value: no
    # vertex moves further than that value's distance along their common direction.
    mesh, rig, deformer = rigged(name)
    groups: dict[tuple, list[int]] = {}
    # Thrust and shift move the jaw's bone, which carries the lips: pushing a lip as well adds
    # to it, as it should (different actions, not two points of one feature).
    carried = (14, 15) if "3" in rig["rotations"] else ()
    # The lids turn (their tables are only the blink's pull on the bottom lid, sideways).
    for fap, (_, unit, direction) in translation_faps().items():
        if str(fap) in rig["facedeftables"] and fap not in carried \
                and str(fap) not in rig["rotations"]:
            groups.setdefault((unit, direction), []).append(fap)
    for (unit, _), faps in groups.items():
        if len(faps) < 2:
            continue
        values = np.zeros((1, 69))
        values[0, faps] = 256.0
        moved = deformer.deform(values)[0].astype(float) - deformer.neutral
        along = moved @ _table_axis(rig, faps[0])
        limit = 256.0 * rig["fapu"][unit + "0"] / 1024.0
        # Unblended, the inner and outer lip points (a millimetre or two apart) move the lip
        # twice as far; blended, never beyond the value but for the share each FAP keeps in its
        # partner's valley (SHEPARD_FLOOR; 2 %: tables stored to 6 digits, played in float32).
        assert along.max() <= limit * (1.02 + SHEPARD_FLOOR), (faps, along.max() / limit)


def test_blend_group_is_exact_at_each_fdp_and_a_partition_between():
    # Two regions on a line of vertices 0..20, FDPs at 5 and 9, radius 8: each weight is 1 at
    # its own FDP, 0 at the other's, and the two never sum above 1.
    x = np.arange(21.0)

    def region(center: int) -> Region:
        d = np.abs(x - center)
        ids = np.flatnonzero(d < 8)
        w = 0.5 * (1 + np.cos(np.pi * d[ids] / 8))
        return Region(str(center), center, 8.0, "cosine", ids, d[ids], w)

    a, b = region(5), region(9)
    wa, wb = blend_group([a, b])
    full = np.zeros((2, 21))
    full[0, a.vertices], full[1, b.vertices] = wa, wb
    assert full[0, 5] == 1.0 and full[1, 9] == 1.0
    # At the other's point each FAP keeps the floor of its own weight: the point is not left
    # wholly to its own FAP (a still vertex when the other moves alone on a coarse mesh).
    phi = 0.5 * (1 + np.cos(np.pi * 4 / 8))
    assert full[0, 9] == pytest.approx(SHEPARD_FLOOR * phi)
    assert full[1, 5] == pytest.approx(SHEPARD_FLOOR * phi)
    assert full.sum(axis=0).max() <= 1.0 + SHEPARD_FLOOR + 1e-12  # equal values barely add up
    # A valley, not a pinned vertex: beside the other's point each field is still small (the
    # motion check calls a vertex pinned when it moves < 20 % of neighbours that move > 30 %).
    for w, other in ((full[0], 9), (full[1], 5)):
        assert max(w[other - 1], w[other + 1]) < 0.3 * w.max(), w[other - 1:other + 2]


def test_a_field_keeps_the_table_component_exactly():
    axis, depth = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    normals = np.array([[0.6, 0.0, 0.8], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                        [0.6, 0.48, 0.64]])
    for field in ("tangent", "normal"):
        d = field_directions(axis, normals, field, depth)
        assert np.allclose(d @ axis, 1.0)
        assert np.allclose(d[:, 1], 0.0)  # never up or down: only depth is added
    tangent = field_directions(axis, normals, "tangent", depth)
    assert np.allclose(tangent[0], [1.0, 0.0, -0.75])  # along the surface, kept at x = 1
    assert np.allclose(field_directions(axis, normals, "normal", depth)[0], [1.0, 0.0, 4 / 3])
    # The normal field of a surface edge-on to x (normal along z) falls back to x itself.
    assert np.allclose(field_directions(axis, normals, "normal", depth)[1], axis)
    # A FAP along the depth itself (a lip push) gains nothing.
    assert np.allclose(field_directions(depth, normals, "normal", depth), depth)


def test_unidirectional_faps_do_not_move_below_zero():
    mesh, rig, deformer = rigged("fixture")
    assert {3, 14, 41, 42} <= set(unidirectional_faps().tolist())
    for fap in (3, 14):
        assert np.abs(_move(deformer, fap, -300)).max() == 0.0
        assert np.abs(_move(deformer, fap, 300)).max() > 0.0


@pytest.mark.parametrize("name", ["ict", "makehuman"])
def test_the_top_lids_close_the_eye(name):
    # FAP 19/20 at 1024 (IRISD0: the whole opening) bring each top lid's FDP down to the
    # bottom lid's; the lid margin travels as one, so the middle of the opening closes too.
    mesh, rig, deformer = rigged(name)
    fdp = rig["fdp"]
    frame = FaceFrame.from_dict(rig["frame"])
    moved = mesh.vertices + _move(deformer, 19, 1024) + _move(deformer, 20, 1024)
    for top, bottom in (("3.1", "3.3"), ("3.2", "3.4")):
        y = frame.to_face(np.stack([mesh.vertices[fdp[top]["vertex"]],
                                    mesh.vertices[fdp[bottom]["vertex"]],
                                    moved[fdp[top]["vertex"]]]))[:, 1]
        gap = y[0] - y[1]
        assert gap > 0.1 * rig["fapu"]["ES0"], f"{name} {top}: the eye is not open"
        # 20 %: what the ray count allows to stay visible of the opening.
        assert abs(y[2] - y[1]) < 0.2 * gap, (name, top, (y[2] - y[1]) / gap)


@pytest.mark.parametrize("name", ["ict", "makehuman"])
def test_a_raised_brow_leaves_the_lid_margin(name):
    # The brow drags the lid's fold with it, not its margin (the levator's, FAPs 19-22): a brow
    # raised through the margin opened the eye (ICT: 3.1 rose by 0.28 of the middle brow's
    # raise). Along the whole top lid cut, each brow FAP moves the margin by less than 2 % of
    # the brow's own raise; the skin between them moves (the fold goes with the brow).
    mesh, rig, deformer = rigged(name)
    fdp = rig["fdp"]
    regions = rig["regions"]
    for fap, brow, lid in ((31, "4.1", "3.1"), (33, "4.3", "3.1"), (35, "4.5", "3.1"),
                           (32, "4.2", "3.2"), (34, "4.4", "3.2"), (36, "4.6", "3.2")):
        motion = np.linalg.norm(_move(deformer, fap, 300), axis=1)
        raise_ = motion[fdp[brow]["vertex"]]
        assert raise_ > 0
        assert motion[fdp[lid]["vertex"]] < 0.02 * raise_, (name, fap, lid)
        if brow not in ("4.3", "4.4"):  # the middle brow stands over the lid's midpoint
            continue
        between = 0.5 * (mesh.vertices[fdp[brow]["vertex"]] + mesh.vertices[fdp[lid]["vertex"]])
        nearest = np.argmin(np.linalg.norm(mesh.vertices[regions[brow]["vertices"]] - between,
                                           axis=1))
        assert motion[regions[brow]["vertices"][nearest]] > 0.1 * raise_, (name, fap)


@pytest.mark.parametrize("name", ["ict", "makehuman"])
def test_a_lifted_cheek_leaves_the_lids_margins(name):
    from autofdp.rig.regions import CHEEK_LID_SHARE

    # The cheekbone point's region (1 ES0) reached round the eye's corners onto the top lid:
    # lifting a cheek raised the top lid's margin by 0.25 of the cheek's own lift (MakeHuman;
    # ICT 0.15) and the bottom lid's by 0.72 (ICT 0.70). The top lid is the levator's: it moves
    # by less than 2 % of the lift (the brows' bound above). The bottom lid's margin is FAP
    # 21/22's: it keeps at most CHEEK_LID_SHARE of the lift (less where the eyelids' race and
    # the cheek group's blend take some of it: 0.08-0.09 here), and at least half of it, so
    # the lid still goes a little with the cheek; the skin under the lid rises with the cheek.
    mesh, rig, deformer = rigged(name)
    fdp = rig["fdp"]
    frame = FaceFrame.from_dict(rig["frame"])
    for fap, cheek, top, bottom in ((41, "5.3", "3.1", "3.3"), (42, "5.4", "3.2", "3.4")):
        motion = np.linalg.norm(_move(deformer, fap, 300), axis=1)
        lift = motion[fdp[cheek]["vertex"]]
        assert lift > 0
        assert motion[fdp[top]["vertex"]] < 0.02 * lift, (name, fap, motion[fdp[top]["vertex"]]
                                                          / lift)
        share = motion[fdp[bottom]["vertex"]] / lift
        assert 0.5 * CHEEK_LID_SHARE < share <= CHEEK_LID_SHARE + 1e-9, (name, fap, share)
        # Halfway from the bottom lid's point down to the cheek's, the skin goes with the cheek.
        face = frame.to_face(mesh.vertices.astype(float))
        a, b = face[fdp[bottom]["vertex"]], face[fdp[cheek]["vertex"]]
        between = np.argmin(np.linalg.norm(face - 0.5 * (a + b), axis=1))
        assert motion[between] > 0.3 * lift, (name, fap, motion[between] / lift)


def test_ict_eyeball_shells_lashes_and_lower_teeth_are_carried():
    mesh, rig, deformer = rigged("ict")
    labels = connected_parts(mesh.faces, len(mesh.vertices))
    fdp = rig["fdp"]
    # Both shells of the left eyeball (the two largest parts within the eye's radius of its
    # centre) turn together with FAP 23.
    center = np.asarray(rig["rotations"]["23"]["center"])
    reach = np.linalg.norm(mesh.vertices - center, axis=1)
    far = np.zeros(labels.max() + 1)
    np.maximum.at(far, labels, reach)
    inside = np.flatnonzero(far < 0.3 * rig["fapu"]["ES0"])  # parts wholly within the eye
    sizes = np.bincount(labels)[inside]
    shells = inside[np.argsort(-sizes)][:2]  # ICT: the sclera and the clear outer shell
    turn = np.linalg.norm(_move(deformer, 23, 20000), axis=1)
    for shell in shells:
        assert np.median(turn[labels == shell]) > 0.5 * turn.max(), shell
    # The upper lashes near 3.1 come down with the top lid.
    skin = labels[fdp["3.1"]["vertex"]]
    lid = np.linalg.norm(_move(deformer, 19, 1024), axis=1)
    lash = (labels != skin) & ~np.isin(labels, shells) & \
        (np.linalg.norm(mesh.vertices - mesh.vertices[fdp["3.1"]["vertex"]], axis=1)
         < 0.05 * rig["fapu"]["ES0"])
    assert lash.any() and np.median(lid[lash]) > 0.5 * lid[fdp["3.1"]["vertex"]]
    # A lower tooth (a part below the mouth, behind the lips) follows the opening jaw.
    jaw = np.linalg.norm(_move(deformer, 3, 512), axis=1)
    carried = np.asarray(rig["rotations"]["3"]["vertices"])
    teeth = np.unique(labels[carried][labels[carried] != skin])
    assert len(teeth) >= 4 and all(np.median(jaw[labels == t]) > 0 for t in teeth)


def test_ict_thrust_moves_the_eyeball_as_one_and_dilate_widens_the_pupil():
    mesh, rig, deformer = rigged("ict")
    es0, irisd0 = rig["fapu"]["ES0"], rig["fapu"]["IRISD0"]
    ball = np.asarray(rig["rotations"]["23"]["vertices"])
    # Thrust: every vertex of the eyeball (both shells) moves by the FAP's amount along z.
    moved = _move(deformer, 27, 64)
    step = 64 * es0 / 1024 * _table_axis(rig, 27)
    np.testing.assert_allclose(moved[ball], np.tile(step, (len(ball), 1)), atol=1e-4 * es0)
    # Dilate: the pupil widens about its axis, the iris's rim stays, nothing else moves.
    center = np.asarray(rig["rotations"]["23"]["center"])
    pupil = mesh.vertices[rig["fdp"]["3.5"]["vertex"]] - center
    look = pupil / np.linalg.norm(pupil)
    rel = mesh.vertices[ball] - center
    radial = rel - (rel @ look)[:, None] * look
    rho = np.linalg.norm(radial, axis=1)
    front = rel @ look > 0
    widened = _move(deformer, 29, 256)
    outward = np.einsum("ij,ij->i", widened[ball], radial) / np.maximum(rho, 1e-12)
    rim = front & (np.abs(rho - irisd0 / 6) < 0.02 * irisd0)  # the pupil's rim
    assert rim.any()
    # Its radius grows by half the value (IRISD), as the diameter by the value; 10 % because the
    # band of vertices taken as the rim straddles the turn from scaling to fading.
    assert np.median(outward[rim]) == pytest.approx(0.5 * 256 * irisd0 / 1024, rel=0.1)
    assert (np.abs(outward[front & (rho > 0.55 * irisd0)]) < 1e-6 * es0).all()
    assert not np.isin(np.flatnonzero(np.linalg.norm(widened, axis=1) > 0), ball,
                       invert=True).any()


@pytest.mark.parametrize("name", ["ict", "makehuman"])
def test_the_jaw_reaches_back_past_its_hinge_to_the_condyles(name):
    # The mandible's ramus goes on behind the axis the jaw opens about, up to the condyles
    # before the ears: the jaw's weight fades out there, not at the hinge. Faded out at the
    # hinge, MakeHuman's coarse throat took the whole fade in one half-ES0 edge under the chin,
    # a still vertex beside moving ones at every thrust and shift.
    from autofdp.rig.rotations import HINGE_BEFORE_EARS

    mesh, rig, _ = rigged(name)
    jaw = rig["rotations"]["3"]
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = rig["fapu"]["ES0"]
    hinge = frame.to_face(np.asarray(jaw["center"], float)[None])[0]
    weight = np.zeros(len(mesh.vertices))
    weight[jaw["vertices"]] = jaw["weights"]
    face = frame.to_face(mesh.vertices.astype(float))
    corner = face[rig["fdp"]["2.13"]["vertex"]]
    behind = hinge[2] - face[:, 2]
    # Over the ramus: between the jaw corner's height and the hinge's, just behind the hinge.
    ramus = (face[:, 1] > corner[1]) & (face[:, 1] < hinge[1])
    near = ramus & (behind > 0.05 * es0) & (behind < 0.5 * HINGE_BEFORE_EARS * es0)
    far = behind > 1.2 * HINGE_BEFORE_EARS * es0
    assert near.any()
    assert np.median(weight[near]) > 0.05, name
    assert weight[far].max() == 0.0, name


def test_ict_lash_strips_bend_smoothly_as_the_lid_closes():
    # Each lash vertex used to copy one skin vertex's motion: at the eye's corners one lash's
    # skin is on the closing top lid and the next's on the still bottom lid, and at a full
    # blink the strips folded into spikes (|Laplacian| of the motion up to 0.43 of the strip's
    # largest motion). Averaged along each strip they bend as one piece (0.07 measured on the
    # lashes, 0.03 on the film; a strip bent smoothly round its lid's arc stays below 0.15).
    mesh, rig, deformer = rigged("ict")
    labels = connected_parts(mesh.faces, len(mesh.vertices))
    motion = _move(deformer, 19, 1024)
    n = len(mesh.vertices)
    edges = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    mean = np.zeros((n, 3))
    count = np.zeros(n)
    for a, b in ((edges[:, 0], edges[:, 1]), (edges[:, 1], edges[:, 0])):
        np.add.at(mean, a, motion[b])
        np.add.at(count, a, 1)
    laplacian = np.linalg.norm(motion - mean / np.maximum(count, 1)[:, None], axis=1)
    skin = labels[rig["fdp"]["3.1"]["vertex"]]
    eye = np.asarray(rig["fdp"]["3.5"]["position"], float)
    near = np.linalg.norm(mesh.vertices - eye, axis=1) < 0.4 * rig["fapu"]["ES0"]
    lid = np.linalg.norm(motion[rig["fdp"]["3.1"]["vertex"]])
    # The strips and films that move with the lid (100-400 vertices: not the eyeballs, nor
    # the 24-vertex piece in the inner corner, too coarse for a Laplacian to show a fold).
    strips = [p for p in np.unique(labels[near]) if p != skin and
              100 <= (labels == p).sum() < 400 and
              np.linalg.norm(motion[labels == p], axis=1).max() > 0.1 * lid]
    assert strips
    for part in strips:
        own = labels == part
        size = np.linalg.norm(motion[own], axis=1).max()
        assert laplacian[own].max() < 0.15 * size, part


def test_ict_teeth_are_rigid_top_with_the_skull_bottom_with_the_jaw():
    # The jaw's fade across its plane is the skin's, half a cheek wide: played on the teeth it
    # turned ICT's top teeth by a third of the jaw and bent each one (weights 0.03-0.68 within
    # a tooth), and the top gums, moved part way, stood in the open mouth as spikes. Each tooth
    # is bone: weight 0 or 1, the same on all its vertices.
    mesh, rig, _ = rigged("ict")
    labels = connected_parts(mesh.faces, len(mesh.vertices))
    jaw = rig["rotations"]["3"]
    weight = np.zeros(len(mesh.vertices))
    weight[jaw["vertices"]] = jaw["weights"]
    frame = FaceFrame.from_dict(rig["frame"])
    face = frame.to_face(mesh.vertices.astype(float))
    fdp = rig["fdp"]
    lip_line = 0.5 * (face[fdp["2.2"]["vertex"], 1] + face[fdp["2.3"]["vertex"], 1])
    corners = np.abs(face[fdp["8.3"]["vertex"], 0] - face[fdp["8.4"]["vertex"], 0])
    sizes = np.bincount(labels)
    teeth = [p for p in range(len(sizes)) if 50 <= sizes[p] < 400
             and np.abs(face[labels == p, 0]).max() < 0.7 * corners
             and face[labels == p, 2].mean() < face[fdp["2.2"]["vertex"], 2]
             and abs(face[labels == p, 1].mean() - lip_line) < 0.5 * corners]
    assert len(teeth) >= 28  # ICT has 32
    still, turned = [], []
    for part in teeth:
        w = weight[labels == part]
        assert np.ptp(w) < 1e-6, part
        assert w[0] in (0.0, 1.0), part
        (still if w[0] == 0.0 else turned).append(face[labels == part, 1].mean())
    # Half stay (the top row), half turn (the bottom row), and the top row is the higher.
    assert len(still) >= 14 and len(turned) >= 14, (len(still), len(turned))
    assert np.mean(still) > np.mean(turned) + 0.1 * corners


def _pinned(mesh, deformer: Deformer, fap: int, only: np.ndarray | None = None) -> np.ndarray:
    """The motion check's pinned vertices of ``fap`` alone at 512 (among ``only``, if given): a
    vertex moving < 20 % of its neighbours' mean where that mean is > 30 % of the largest
    motion."""
    faces = mesh.faces
    n = len(mesh.vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    mean = np.zeros(n)
    count = np.zeros(n)
    motion = np.linalg.norm(_move(deformer, fap, 512), axis=1)
    for a, b in ((edges[:, 0], edges[:, 1]), (edges[:, 1], edges[:, 0])):
        np.add.at(mean, a, motion[b])
        np.add.at(count, a, 1.0)
    mean /= np.maximum(count, 1.0)
    pinned = (mean > 0.3 * motion.max()) & (motion < 0.2 * mean)
    if only is not None:
        pinned &= np.isin(np.arange(n), only)
    return np.flatnonzero(pinned)


@pytest.mark.parametrize("name", ["ict", "canonical"])
@pytest.mark.parametrize("fap", [55, 56])
def test_no_vertex_is_held_still_beside_a_mouth_corner(name, fap):
    # Beside a corner both lips are far and nearly as far: the side race turned from one lip's
    # to the other's within one edge, and ICT held a vertex still beside each corner when the
    # upper lip's side was lowered (the side factors are now averaged over two edges there).
    # On the MediaPipe face the cut went on past the corner along the inner lip's last edge,
    # which climbs out of the mouth, and cut the upper lip off the cheek above the corner.
    mesh, _, deformer = rigged(name)
    assert len(_pinned(mesh, deformer, fap)) == 0, _pinned(mesh, deformer, fap)


def test_a_large_brow_raise_spreads_over_the_forehead_instead_of_bunching_it():
    # VREng's surprise (its apex, autofdp/data/expressions.csv) raises the brows 250-410
    # ENS0/1024: with their regions alone the demo head's skin bunched into one ridge where the
    # regions end, an edge there squeezed to 0.27 of its length. Above BROW_SHEET_BORDER the
    # raises reach up the forehead (0.53); half of it is the limit, the skin's own ridge.
    from autofdp.rig.assemble import BROW_RAISES, BROW_SHEET_BORDER

    mesh, rig, deformer = rigged("head")
    assert all(rig["facedeftables"][str(f)]["interval_border"] == BROW_SHEET_BORDER
               for f in BROW_RAISES)
    values = np.zeros((1, 69))
    values[0, list(BROW_RAISES)] = [356, 410, 321, 392, 321, 249]
    moved = deformer.deform(values)[0].astype(float)
    edges = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    shift = np.linalg.norm(moved - mesh.vertices, axis=1)
    edges = edges[(shift[edges[:, 0]] > 0) | (shift[edges[:, 1]] > 0)]
    rest = np.linalg.norm(np.subtract(*mesh.vertices[edges.T]), axis=1)
    now = np.linalg.norm(np.subtract(*moved[edges.T]), axis=1)
    assert (now / rest).min() > 0.5, (now / rest).min()


@pytest.mark.parametrize("fap", [6, 7, 12, 13])
def test_an_inner_lip_corner_moved_alone_drags_its_outer_twin(fap):
    # MediaPipe's inner and outer lip corners (2.4 / 8.3, 2.5 / 8.4) are one edge apart: left
    # wholly to its own FAP (53, 54, 59, 60), the outer corner stood still while everything
    # around it moved with the inner corner's FAP.
    mesh, _, deformer = rigged("canonical")
    assert len(_pinned(mesh, deformer, fap)) == 0, _pinned(mesh, deformer, fap)


@pytest.mark.parametrize("fap", [19, 20, 21, 22])
def test_a_closed_lid_turned_alone_holds_no_vertex_still(fap):
    # The bundled face's eyes are shut (its lids joined): the lids' side factors are averaged
    # over two edges as the lips' are (regions.SIDE_SMOOTHING); with the lips' alone, a lid
    # FAP at 512 held 3-6 of its vertices still beside moving ones.
    mesh, _, deformer = rigged("fixture")
    assert len(_pinned(mesh, deformer, fap)) == 0


@pytest.mark.parametrize("fap", [14, 15])
def test_the_jaw_fades_over_more_than_one_edge_of_a_coarse_throat(fap):
    # MakeHuman's throat edges are half an ES0 long under the chin; the jaw's fade to the neck
    # fitted within one of them, a still vertex beside moving ones at every thrust and shift
    # (the jaw's weights are now averaged over two edges within the fade). Its skin only: a
    # helper strip's end (helper-hair, 18 vertices from neck to crown) spans the whole fade.
    mesh, _, deformer = rigged("makehuman")
    skin = connected_parts(mesh.faces, len(mesh.vertices))
    largest = np.flatnonzero(skin == np.bincount(skin).argmax())
    assert len(_pinned(mesh, deformer, fap, largest)) == 0


def test_the_jaw_moves_no_vertex_that_no_kept_face_uses():
    # MakeHuman's hidden helpers (helper-hair: strips from the crown to the neck, faces the
    # loader drops) took the jaw's weights by position alone: a strip's front edge the jaw's,
    # its back edge the neck's, an end held still beside moving ones at thrust and shift.
    mesh, rig, _ = rigged("makehuman")
    used = np.zeros(len(mesh.vertices), bool)
    used[mesh.faces.ravel()] = True
    assert (~used).sum() > 0  # the hidden helpers are there
    moved = [np.asarray(rig["rotations"]["3"]["vertices"])] + [
        np.asarray(rig["facedeftables"][str(fap)]["vertices"]) for fap in (14, 15)]
    for ids in moved:
        assert used[ids].all(), np.flatnonzero(~used[ids])[:5]


def test_an_iris_without_an_eyeball_turns_and_thrusts_as_one_and_rides_no_lid():
    # MediaPipe's face with iris models each iris alone (a centre and four rim points, no
    # ball): the gaze turned nothing, thrust moved the centre and left the rim (a spike), and
    # the iris rode on the top lid as an attached part, shutting with it.
    mesh, rig, deformer = rigged("iris")
    parts = connected_parts(mesh.faces, len(mesh.vertices))
    for pupil, gaze, thrust, lid in (("3.5", 23, 27, 19), ("3.6", 24, 28, 20)):
        iris = np.flatnonzero(parts == parts[rig["fdp"][pupil]["vertex"]])
        assert 2 <= len(iris) < 50
        turned = np.linalg.norm(_move(deformer, gaze, 100000)[iris], axis=1)
        assert turned.min() > 0.5 * turned.max() > 0
        pushed = _move(deformer, thrust, 512)[iris]
        assert np.allclose(pushed, pushed[0], atol=1e-6 * rig["fapu"]["ES0"])
        assert np.linalg.norm(pushed[0]) > 0
        assert len(_pinned(mesh, deformer, thrust)) == 0
        assert np.abs(_move(deformer, lid, 1024)[iris]).max() == 0.0


@pytest.mark.parametrize("fap", [34, 38])
def test_a_brow_beside_a_shut_eye_holds_no_cheek_vertex_still(fap):
    # The eyelids' guard (regions._guard) zeroes an upper-side weight below the lower lid's
    # line between the eye's corners, in the face's x and y alone. Lee Perry-Smith's eyes are
    # shut and sunk 0.24 ES0 behind his cheek, and the cheek vertex in front of the right
    # eye's outer corner fell inside the corners' span: the right brow's raise and squeeze
    # moved its neighbours by 0.46-0.47 of their largest motion and it not at all.
    mesh, _, deformer = rigged("lps")
    assert len(_pinned(mesh, deformer, fap)) == 0, _pinned(mesh, deformer, fap)


@pytest.mark.parametrize("fap", [33, 34])
def test_a_raised_middle_brow_leaves_no_vertex_still_beside_the_outer_brow(fap):
    # blend_group's valley around another point of the group: each share falls as the
    # distance's SHEPARD_POWER; squared, the valley around MakeHuman's outer brow point (a long
    # and a short edge beside it) held the vertex on the short edge still while the ones beyond
    # moved (0.06 against 0.58-0.76 of the largest motion).
    mesh, _, deformer = rigged("makehuman")
    assert len(_pinned(mesh, deformer, fap)) == 0


@pytest.mark.parametrize("name", ["fixture", "ict"])
def test_a_lowered_lower_lip_slides_back_and_out_a_raised_one_does_not(name):
    # The lower lip's tables have a second interval (rig.assemble.lowered_lip_slides): lowered,
    # the lip rolls down round the teeth (back by LOWER_LIP_BACK of its drop) and out along the
    # depressor (LOWER_LIP_OUT, whole beyond LOWER_LIP_OUT_RAMP MW0 from the midline); raised,
    # it moves as before. Both ways the FDP moves by exactly the value along Table C-1's y.
    from autofdp.rig.assemble import LOWER_LIP_BACK, LOWER_LIP_OUT, LOWER_LIP_OUT_RAMP

    mesh, rig, deformer = rigged(name)
    frame = FaceFrame.from_dict(rig["frame"])
    axes = np.asarray(frame.axes, float)
    step = rig["fapu"]["MNS0"] * 200.0 / 1024.0
    for fap, point in ((57, "8.7"), (58, "8.8")):
        vertex = rig["fdp"][point]["vertex"]
        lowered = axes @ _move(deformer, fap, -200.0)[vertex]
        raised = axes @ _move(deformer, fap, 200.0)[vertex]
        assert lowered[1] == pytest.approx(-step, rel=ALONG_TOLERANCE), (fap, lowered)
        assert raised[1] == pytest.approx(step, rel=ALONG_TOLERANCE), (fap, raised)
        # What lowering adds to the mirror image of raising: back, and out on the lip's side.
        x = frame.to_face(mesh.vertices[vertex][None].astype(float))[0, 0]
        out = np.clip(x / (LOWER_LIP_OUT_RAMP * rig["fapu"]["MW0"]), -1.0, 1.0)
        extra = lowered + raised
        assert extra[2] == pytest.approx(-LOWER_LIP_BACK * step, rel=0.05), (fap, extra)
        assert extra[0] == pytest.approx(LOWER_LIP_OUT * out * step, rel=0.05), (fap, extra)
        assert abs(out) > 0.3  # the mid points are well off the midline


@pytest.mark.parametrize("name", ["fixture", "ict"])
def test_a_lower_lip_pulled_back_rolls_in_over_the_teeth(name):
    # push_b_lip below 0 (rig.assemble.lips_roll_in): the contact line 2.3 goes back by exactly
    # the value, the vermilion turns in and the skin under the vermilion border comes forward,
    # where a plain mirror of the push moves every vertex back. The upper lip's push keeps one
    # interval: pulled back, it is the push's mirror image.
    mesh, rig, deformer = rigged(name)
    frame = FaceFrame.from_dict(rig["frame"])
    axes = np.asarray(frame.axes, float)
    step = rig["fapu"]["MNS0"] * 200.0 / 1024.0
    pulled = _move(deformer, 16, -200.0) @ axes.T
    pushed = _move(deformer, 16, 200.0) @ axes.T
    contact = rig["fdp"]["2.3"]["vertex"]
    assert pulled[contact] == pytest.approx([0.0, 0.0, -step], abs=ALONG_TOLERANCE * step)
    face = frame.to_face(mesh.vertices.astype(float))
    border = face[rig["fdp"]["8.2"]["vertex"], 1]
    under = face[:, 1] < border - 0.5 * (face[contact, 1] - border)
    # Forward by a tenth of the pull at least (0.15 on the fixture, 0.27 on ICT); the mirror of
    # the push moves all of it back (or not at all).
    assert pulled[under, 2].max() > 0.1 * step
    assert pushed[:, 2].min() > -1e-6 * step  # pushed, nothing goes back: one roll only
    upper_pulled, upper_pushed = _move(deformer, 17, -200.0), _move(deformer, 17, 200.0)
    np.testing.assert_allclose(upper_pulled, -upper_pushed, atol=1e-6 * step)


@pytest.mark.parametrize("name", ["fixture", "ict"])
def test_a_lifted_cheek_or_inner_brow_comes_forward_as_it_rises_and_not_as_it_falls(name):
    # lift_l/r_cheek (41/42), raise_l/r_i_eyebrow (31/32): Table C-1's up plus the share of the
    # face's z that motion_fields.csv's `forward` column gives, at every vertex; the FDP's up
    # stays exact. A lowered brow follows the table alone (the table's interval below 0).
    from autofdp.rig.facedeftable import forward_shares

    mesh, rig, deformer = rigged(name)
    axes = np.asarray(FaceFrame.from_dict(rig["frame"]).axes, float)
    assert {31, 32, 41, 42} <= set(forward_shares())
    for fap in forward_shares():
        moved = _move(deformer, fap, 150.0) @ axes.T
        rising = moved[:, 1] > 1e-3 * np.abs(moved[:, 1]).max()
        assert rising.sum() > 10, fap
        # 1 %: the tables' 6 digits and float32 play, on the smallest motions kept.
        np.testing.assert_allclose(moved[rising, 2] / moved[rising, 1], forward_shares()[fap],
                                   rtol=1e-2)
        lowered = _move(deformer, fap, -150.0) @ axes.T  # 41/42 are unidirectional: still
        assert np.abs(lowered[:, 2]).max() <= 1e-3 * np.abs(lowered[:, 1]).max(), fap
        assert (np.abs(lowered).max() > 0) == (fap in (31, 32)), fap


def test_a_top_lid_opened_wider_moves_skin_that_a_closing_one_leaves():
    # A closing top lid turns the skin up to its crease (rotations.LID_REACH); opened wider,
    # the fold above goes up with it, to LID_OPEN_REACH (assemble.lids_open_wider). With one
    # set of weights for both directions, what stays still closing would stay still opening.
    mesh, rig, deformer = rigged("ict")
    for fap, point in ((19, "3.1"), (20, "3.2")):
        opening, closing = _move(deformer, fap, -300.0), _move(deformer, fap, 300.0)
        lid = np.linalg.norm(opening[rig["fdp"][point]["vertex"]])
        still = np.linalg.norm(closing, axis=1) < 1e-6 * lid
        # 0.12 of the lid's own motion on ICT, at the foot of the wider fade; 0 with one set.
        assert np.linalg.norm(opening[still], axis=1).max() > 0.05 * lid, fap


@pytest.mark.parametrize("name", ["ict", "makehuman"])
def test_a_closing_top_lid_draws_its_lining_a_widened_one_leaves_it(name):
    # The socket's roof behind the top lid (facing the eyeball, above its centre, behind the
    # margin by more than half the lid's reach) turns with a closing lid
    # (rotations.lid_lining_weights) and stays when the lid opens wider (assemble.lids_open_wider
    # takes it back), as both artists' blinks and widened eyes do. Before, the closing lid's
    # 0.2 ES0 reach left it still: ICT 0.015 of the lid point's motion, MakeHuman 0.
    from autofdp.geometry.normals import vertex_normals

    mesh, rig, deformer = rigged(name)
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = rig["fapu"]["ES0"]
    face = frame.to_face(mesh.vertices)
    normals = vertex_normals(mesh.vertices, mesh.faces)
    for fap, point, corners in ((19, "3.1", ("3.7", "3.11")), (20, "3.2", ("3.8", "3.12"))):
        center = np.asarray(rig["rotations"][str(fap)]["center"], float)
        c = frame.to_face(center[None])[0]
        inward = center - mesh.vertices
        radius = np.linalg.norm(inward, axis=1)
        lid = rig["fdp"][point]["vertex"]
        xa, xb = sorted(face[rig["fdp"][k]["vertex"], 0] for k in corners)
        across = (face[:, 0] - xa) / (xb - xa)
        roof = ((normals * inward).sum(1) > 0.9 * radius) & (face[:, 1] > c[1] + 0.1 * es0) \
            & (face[:, 2] > c[2]) & (face[:, 2] < face[lid, 2] - 0.1 * es0) \
            & (np.abs(across - 0.5) < 0.25) & (radius < 0.4 * es0)
        assert roof.sum() >= 5, (name, fap)
        closing, opening = _move(deformer, fap, 600.0), _move(deformer, fap, -300.0)
        closing_share = np.linalg.norm(closing[roof], axis=1).mean() / np.linalg.norm(closing[lid])
        opening_share = np.linalg.norm(opening[roof], axis=1).mean() / np.linalg.norm(opening[lid])
        # 0.17 (ICT) and 0.28-0.30 (MakeHuman) now; 0.1 leaves room, far above 0.015 before.
        assert closing_share > 0.1, (name, fap, closing_share)
        # ICT's widened fold reaches a few of these vertices (0.05 of the lid, as before); the
        # lining turned both ways would move them more opening than closing.
        assert opening_share < 0.5 * closing_share, (name, fap, opening_share, closing_share)


def test_a_blink_draws_no_bottom_lid_of_an_eye_shut_at_rest():
    # The scan's eyes are surfaced over (its pupils' notes say shut): its bottom lid drawn
    # alone sheared the seam where the lids meet, one vertex still beside moving ones.
    mesh, rig, deformer = rigged("lps")
    assert all("shut" in rig["fdp"][p].get("note", "") for p in ("3.5", "3.6"))
    assert not {"19", "20"} & set(rig["facedeftables"])
    assert {"19", "20"} <= set(rig["rotations"])  # the lids still turn


def test_a_blink_draws_the_bottom_lid_toward_the_nose_only_when_closing():
    # FAP 19/20 also have a table (rig.assemble.blink_draws_lower_lid): closing, the bottom
    # lid's margin goes BLINK_NASAL_DRIFT ES0 toward the nose at 1024; opening wider (a negative
    # value) leaves it where it is. Without it, the ICT artists' blink left 54 % unexplained.
    from autofdp.rig.assemble import BLINK_NASAL_DRIFT

    mesh, rig, deformer = rigged("ict")
    axes = np.asarray(FaceFrame.from_dict(rig["frame"]).axes, float)
    es0 = rig["fapu"]["ES0"]
    for fap, bottom, side in ((19, "3.3", 1.0), (20, "3.4", -1.0)):
        vertex = rig["fdp"][bottom]["vertex"]
        closing = axes @ _move(deformer, fap, 1024.0)[vertex]
        opening = _move(deformer, fap, -400.0)[vertex]
        assert -side * closing[0] == pytest.approx(BLINK_NASAL_DRIFT * es0, rel=0.1)
        assert np.linalg.norm(opening) < 1e-4 * es0


@pytest.mark.parametrize("fap", [14, 15, 16, 17])
def test_a_sliding_lip_drags_the_closed_lips_other_edge(fap):
    # The MediaPipe face's mouth is closed: triangles join the lips' edges. When the jaw thrust
    # or shifted, or a lip was pushed, the other lip's edge stayed still beside the moving one
    # (the motion check's rule: a vertex moving < 20 % of its neighbours' mean where that mean
    # is > 30 % of the largest motion; 19 such vertices over these four FAPs). Its edge now goes
    # LIP_DRAG of the way, and the driven lip's point still moves exactly by the value.
    mesh, rig, deformer = rigged("canonical")
    pinned = _pinned(mesh, deformer, fap)
    assert len(pinned) == 0, pinned


def test_a_lid_point_placed_on_an_eyelash_strip_moves_the_strip_once():
    # A reviewer (or the labeller, before it kept to the skin) can put the top lid's point on
    # MakeHuman's eyelash strip. The lid's region then covered the strip, and carrying the
    # attached parts gave the strip's vertices a second row: closing the lid moved them twice,
    # a flap of lashes hanging below the shut eye.
    mesh, labels = labelled("makehuman")
    parts = connected_parts(mesh.faces, len(mesh.vertices))
    lid = labels["fdp"]["3.1"]["vertex"]
    near = np.linalg.norm(mesh.vertices - mesh.vertices[lid], axis=1)
    sizes = np.bincount(parts)
    small = (parts != parts[lid]) & (sizes[parts] < 400) & np.isin(np.arange(len(parts)),
                                                                 mesh.faces.ravel())
    on_lash = int(np.flatnonzero(small)[np.argmin(near[small])])
    assert near[on_lash] < 0.1 * labels["fapu"]["ES0"]
    moved = copy.deepcopy(labels)
    moved["fdp"]["3.1"]["vertex"] = on_lash
    rig = add_animation_data(mesh, moved)
    for key, entry in rig["rotations"].items():
        if key != "notes" and "vertices" in entry:
            assert len(np.unique(entry["vertices"])) == len(entry["vertices"]), key
    for key, table in rig["facedeftables"].items():
        assert len(np.unique(table["vertices"])) == len(table["vertices"]), key
    strip = np.flatnonzero(parts == parts[on_lash])
    closed = np.linalg.norm(_move(Deformer(mesh.vertices, rig), 19, 1024), axis=1)
    skin_lid = np.flatnonzero((parts == parts[lid]) & (near < 0.25 * labels["fapu"]["ES0"]))
    # The strip rides on the lid: no part of it travels much further than the lid does.
    assert closed[strip].max() < 1.3 * closed[skin_lid].max()
