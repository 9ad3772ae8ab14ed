"""Lip and eyelid barriers on the rigs ``autofdp label`` really produces, for every corpus mesh.

Issue 3's acceptance: no lower-lip vertex moves under an upper-lip FAP (4, 8, 9, 51, 55, 56) and
no upper-lip vertex under a lower-lip FAP (5, 10, 11, 52, 57, 58); the same for the eyelids
(19, 20 against 21, 22). The vertex sets here are derived without the region code:

* **an opening** (a boundary loop of the face's own surface whose two x-extremes are the
  labelled corners: Lee Perry-Smith's eye holes and mouth slit) is split at its extreme-x ends
  into an upper and a lower chain; the surface vertices near the loop, between the corners,
  fall into pieces by the mesh's own edges, and the pieces touching the upper (lower) chain are
  the upper (lower) set (a piece touching both fails the helper);
* **joined lips or lids, or a feature whose edge runs on into a socket** (MediaPipe's canonical
  face and the bundled fixture have lips joined by triangles and eyes surfaced over, MakeHuman's
  lips meet, ICT's slit and eye openings continue into the mouth and eye sockets): the vertices
  in the feature's area clearly above the polyline through the labelled upper contour points
  (face frame from ``rig["frame"]``: x the face's left, y up) are the upper set, those clearly
  below the lower contour's polyline the lower set.

Only the face's own surface (the connected component with most labelled FDPs) is checked:
eyeballs, teeth and eyelash strips are not lips or lids.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import closed_boundary_loops, labelled
from scipy.sparse.csgraph import connected_components

from autofdp.rig.assemble import animation_data
from autofdp.rig.regions import RegionBuilder

MESHES = ("ict", "canonical", "lps", "makehuman", "fixture")

UPPER_LIP_FAPS = (4, 8, 9, 51, 55, 56)
LOWER_LIP_FAPS = (5, 10, 11, 52, 57, 58)
#: Upper and lower lid FAPs: (left, right).
UPPER_LID_FAPS = {"left": 19, "right": 20}
LOWER_LID_FAPS = {"left": 21, "right": 22}

#: Per feature: the upper contour (corner, ..., corner), the lower contour, the FAPU of the sizes
#: below, the reach around the contour (the lip or lid itself, not the cheek or the brow), and
#: the margin either side of the contour line left out of both sets (the line itself belongs to
#: both lips where they are joined).
FEATURES = {
    "lips": (("2.5", "2.7", "2.2", "2.6", "2.4"), ("2.5", "2.9", "2.3", "2.8", "2.4"),
             "MW0", 0.25, 0.03),
    "right lids": (("3.12", "3.2", "3.8"), ("3.12", "3.4", "3.8"), "ES0", 0.15, 0.02),
    "left lids": (("3.11", "3.1", "3.7"), ("3.11", "3.3", "3.7"), "ES0", 0.15, 0.02),
}
#: Only the middle of a feature is tested: the corners belong to both sides.
CENTRAL = 0.75


def _face_coords(mesh, rig) -> np.ndarray:
    frame = rig["frame"]
    axes = np.array([frame["x"], frame["y"], frame["z"]], float)
    return (mesh.vertices - np.array(frame["origin"], float)) @ axes.T


def _edges(faces: np.ndarray) -> np.ndarray:
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def _skin(mesh, rig) -> np.ndarray:
    """Boolean mask of the connected component holding most labelled FDP vertices."""
    n = len(mesh.vertices)
    e = _edges(mesh.faces)
    graph = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    ids = [int(p["vertex"]) for p in rig["fdp"].values() if not p.get("interior")]
    return labels == np.bincount(labels[ids]).argmax()


def _polyline_y(points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """y of the polyline through ``points`` (face frame, sorted by x) at each x."""
    points = points[np.argsort(points[:, 0])]
    return np.interp(x, points[:, 0], points[:, 1])


def _opening(mesh, rig, local, skin, upper_ids, lower_ids, size, reach):
    """Upper and lower sets of a feature that is an opening of the skin, or None."""
    corners = np.array([local[rig["fdp"][i]["vertex"]] for i in (upper_ids[0], upper_ids[-1])])
    # The loop is the lip (lid) line only if it runs through both labelled midpoints (2.2 and
    # 2.3, 3.1 and 3.3): a mouth bag open at the throat also has a loop between the corners.
    mids = mesh.vertices[[rig["fdp"][upper_ids[len(upper_ids) // 2]]["vertex"],
                          rig["fdp"][lower_ids[len(lower_ids) // 2]]["vertex"]]]
    corners = corners[np.argsort(corners[:, 0])]
    width = corners[1, 0] - corners[0, 0]
    skin_faces = mesh.faces[skin[mesh.faces].all(axis=1)]
    best = None
    for loop in closed_boundary_loops(skin_faces):
        p = local[loop]
        lo, hi = p[np.argmin(p[:, 0])], p[np.argmax(p[:, 0])]
        err = max(np.linalg.norm(lo - corners[0]), np.linalg.norm(hi - corners[1]))
        gap = np.linalg.norm(mesh.vertices[loop][None] - mids[:, None], axis=2).min(axis=1)
        if np.ptp(p[:, 1]) < width and err < 0.3 * width and gap.max() < 0.02 * size and \
                (best is None or err < best[0]):
            best = (err, loop)
    if best is None:
        return None
    loop = best[1]
    x = local[loop, 0]
    a, b = sorted((int(np.argmin(x)), int(np.argmax(x))))
    chain1, chain2 = loop[a:b + 1], np.r_[loop[b:], loop[:a + 1]]
    upper, lower = (chain1, chain2) if local[chain1, 1].mean() > local[chain2, 1].mean() \
        else (chain2, chain1)
    centre, half = 0.5 * (x.min() + x.max()), 0.5 * (x.max() - x.min())
    band = np.flatnonzero(skin & (np.abs(local[:, 0] - centre) < CENTRAL * half))
    d_loop = np.min(np.linalg.norm(mesh.vertices[band][:, None] - mesh.vertices[loop][None],
                                   axis=2), axis=1)
    cand = np.zeros(len(local), bool)
    cand[band[d_loop < reach * size]] = True
    e = _edges(skin_faces)
    keep = cand[e[:, 0]] & cand[e[:, 1]]
    graph = sp.coo_matrix((np.ones(keep.sum()), (e[keep, 0], e[keep, 1])), shape=(len(local),) * 2)
    _, labels = connected_components(graph, directed=False)
    up_labels = set(labels[upper[cand[upper]]].tolist())
    low_labels = set(labels[lower[cand[lower]]].tolist())
    assert not up_labels & low_labels, "the two sides of the opening are joined near it"
    ids = np.flatnonzero(cand)
    return (ids[np.isin(labels[ids], list(up_labels))],
            ids[np.isin(labels[ids], list(low_labels))], "opening")


def _joined(rig, local, skin, upper_ids, lower_ids, size, reach, margin):
    """Upper and lower sets above/below the polylines through the labelled contour points."""
    up = np.array([local[rig["fdp"][i]["vertex"]] for i in upper_ids])
    low = np.array([local[rig["fdp"][i]["vertex"]] for i in lower_ids])
    contour = np.vstack([up, low])
    x0, x1 = contour[:, 0].min(), contour[:, 0].max()
    centre, half = 0.5 * (x0 + x1), 0.5 * (x1 - x0)
    ids = np.flatnonzero(skin & (np.abs(local[:, 0] - centre) < CENTRAL * half))
    # Near the contour (the lips or lids themselves, with their rolled-in rims), and not the
    # inside of a socket behind the feature.
    d = np.min(np.linalg.norm(local[ids][:, None] - contour[None], axis=2), axis=1)
    depth = _polyline_y(contour[:, [0, 2]], local[ids, 0]) - local[ids, 2]
    ids = ids[(d < reach * size) & (depth < 0.5 * reach * size)]
    y = local[ids, 1]
    upper = ids[y > _polyline_y(up, local[ids, 0]) + margin * size]
    lower = ids[y < _polyline_y(low, local[ids, 0]) - margin * size]
    return upper, lower, "polyline"


def feature_sets(mesh, rig, feature: str) -> tuple[np.ndarray, np.ndarray, str]:
    """``(upper ids, lower ids, how)`` of a feature ("lips", "right lids", "left lids")."""
    upper_ids, lower_ids, unit, reach, margin = FEATURES[feature]
    size = float(rig["fapu"][unit])
    local = _face_coords(mesh, rig)
    skin = _skin(mesh, rig)
    found = _opening(mesh, rig, local, skin, upper_ids, lower_ids, size, reach)
    if found is None:
        found = _joined(rig, local, skin, upper_ids, lower_ids, size, reach, margin)
    return found


_data: dict[str, tuple] = {}


def rig_data(name: str):
    """(mesh, rig, builder, animation data) of a corpus mesh's real labelled rig, once."""
    if name not in _data:
        mesh, rig = labelled(name)
        builder = RegionBuilder(mesh.vertices, mesh.faces, rig)
        _data[name] = (mesh, rig, builder,
                       animation_data(mesh.vertices, mesh.faces, rig, builder=builder))
    return _data[name]


def _moved(data: dict, fap: int, n: int, along: np.ndarray | None = None) -> np.ndarray:
    """Boolean (n,): the vertices FAP ``fap``'s table moves at all (``along``: in that
    direction; the table is stored to 1e-6), or its rotation turns."""
    moved = np.zeros(n, bool)
    table = data["facedeftables"].get(str(fap))
    if table is not None:
        motion = np.asarray(table["motion"], float)
        size = np.abs(motion).max(axis=1) if along is None else np.abs(motion @ along) > 1e-5
        moved[np.asarray(table["vertices"], np.int64)[size > 0]] = True
    turn = data.get("rotations", {}).get(str(fap))  # the lids and the jaw turn
    if turn is not None:
        weights = np.asarray(turn["weights"], float)
        moved[np.asarray(turn["vertices"], np.int64)[weights > 0]] = True
    return moved


@pytest.mark.parametrize("name", MESHES)
def test_every_barrier_is_made(name):
    _, _, builder, data = rig_data(name)
    assert sorted(b.name for b in builder.barriers) == ["left eyelids", "lips", "right eyelids"]
    assert not [k for k in data["animation_notes"] if k.startswith("barrier")]


@pytest.mark.parametrize("name", MESHES)
def test_upper_lip_faps_never_move_the_lower_lip_and_the_reverse(name):
    mesh, rig, _, data = rig_data(name)
    n = len(mesh.vertices)
    upper, lower, how = feature_sets(mesh, rig, "lips")
    # Not vacuous: both lips have vertices, and FAP 4 (lower_t_midlip, 2.2) drags most of the
    # upper lip around 2.2.
    # MediaPipe's face has 468 vertices. On the others a lip set has 27-70 vertices, depending
    # on where the (not bit-exact) renders put the lip points; 20 still means a whole lip.
    least = 6 if len(mesh.vertices) < 1000 else 20  # measured 9/17 on MediaPipe's face
    assert len(upper) >= least and len(lower) >= least, (how, len(upper), len(lower))
    tables = [f for f in UPPER_LIP_FAPS + LOWER_LIP_FAPS if str(f) in data["facedeftables"]]
    assert len(tables) >= 10
    for fap in UPPER_LIP_FAPS:
        hit = np.flatnonzero(_moved(data, fap, n)[lower])
        assert len(hit) == 0, f"FAP {fap} moves lower-lip vertices {lower[hit][:10]} ({how})"
    for fap in LOWER_LIP_FAPS:
        hit = np.flatnonzero(_moved(data, fap, n)[upper])
        assert len(hit) == 0, f"FAP {fap} moves upper-lip vertices {upper[hit][:10]} ({how})"
    # Other FAP-driven points (8.1 beside 2.2) move by their own FAPs only: not counted.
    owned = np.array([int(e["vertex"]) for k, e in rig["fdp"].items() if k not in ("2.2", "2.3")])
    centre = mesh.vertices[rig["fdp"]["2.2"]["vertex"]]
    near = upper[np.linalg.norm(mesh.vertices[upper] - centre, axis=1)
                 < 0.2 * rig["fapu"]["MW0"]]
    near = near[~np.isin(near, owned)]
    assert len(near) >= 3
    assert _moved(data, 4, n)[near].mean() >= 0.9
    centre = mesh.vertices[rig["fdp"]["2.3"]["vertex"]]
    near = lower[np.linalg.norm(mesh.vertices[lower] - centre, axis=1)
                 < 0.2 * rig["fapu"]["MW0"]]
    near = near[~np.isin(near, owned)]
    assert len(near) >= 3
    assert _moved(data, 5, n)[near].mean() >= 0.9


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("name", MESHES)
def test_upper_lid_faps_never_move_the_lower_lid_and_the_reverse(name, side):
    mesh, rig, _, data = rig_data(name)
    n = len(mesh.vertices)
    upper, lower, how = feature_sets(mesh, rig, f"{side} lids")
    # Measured 3-8 per lid on MediaPipe's 468-vertex face, 16-133 on the others.
    least = 2 if len(mesh.vertices) < 1000 else 10
    assert len(upper) >= least and len(lower) >= least, (how, len(upper), len(lower))
    up_fap, low_fap = UPPER_LID_FAPS[side], LOWER_LID_FAPS[side]
    assert {str(up_fap), str(low_fap)} <= set(data["facedeftables"]) | set(data["rotations"])
    # The top lid's FAP turns its own lid only; its table draws the bottom lid toward the nose
    # as the eye shuts (rig.assemble.blink_draws_lower_lid), never up or down.
    vertical = np.asarray(rig["frame"]["y"], float)
    hit = np.flatnonzero(_moved(data, up_fap, n, along=vertical)[lower])
    assert len(hit) == 0, f"FAP {up_fap} moves {side} lower-lid vertices {lower[hit][:10]} ({how})"
    hit = np.flatnonzero(_moved(data, low_fap, n)[upper])
    assert len(hit) == 0, f"FAP {low_fap} moves {side} upper-lid vertices {upper[hit][:10]} ({how})"
    # Each lid FAP moves its own lid's skin (not only an eyelash strip the labeller chose).
    assert _moved(data, up_fap, n)[upper].mean() >= 0.5
    assert _moved(data, low_fap, n)[lower].mean() >= 0.5


def test_a_barrier_that_cannot_be_made_is_noted_in_the_rig(caplog):
    # Without the right upper-lid point the right eyelid cut has only its two corners: the rig
    # must say so (and the log warn), not skip it silently.
    mesh, rig = labelled("fixture")
    rig = dict(rig, fdp={k: v for k, v in rig["fdp"].items() if k != "3.2"})
    with caplog.at_level("WARNING", logger="autofdp.rig.regions"):
        data = animation_data(mesh.vertices, mesh.faces, rig)
    assert "right eyelids" in data["animation_notes"]["barrier right eyelids"]
    assert any("no right eyelids barrier" in r.getMessage() for r in caplog.records)
    assert "barrier left eyelids" not in data["animation_notes"]
