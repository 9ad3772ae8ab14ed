"""Tests for autofdp.geometry.geodesic and autofdp.rig.regions: distances, the paper's weights,
barriers.

The corpus helpers at the top (mesh loading in file order, ground-truth rigs) are shared with
tests/test_facedeftable.py and benchmarks/bench_regions.py.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import closed_boundary_loops

from autofdp.fapu import face_frame, measure_fapu
from autofdp.geometry.geodesic import GeodesicSolver
from autofdp.resources import fdp_points, read_table
from autofdp.rig.assemble import animation_data, rebuild_fdp
from autofdp.rig.falloff import falloff_weights
from autofdp.rig.regions import BARRIERS, RegionBuilder, default_radius, reach_factors

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus" / "meshes"
needs_corpus = pytest.mark.skipif(not CORPUS.is_dir(), reason="../shared mesh corpus not present")

# ----------------------------------------------------------------------------------------------
# corpus helpers


def read_obj(path: Path, groups: tuple[str, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """File-order ``v`` lines and fan-triangulated ``f`` lines of an OBJ (optionally some groups).

    Returns
    -------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    """
    vertices, faces = [], []
    group = None
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("g "):
            group = line[2:].strip()
        elif line.startswith("f ") and (groups is None or group in groups):
            ids = [int(t.split("/")[0]) for t in line.split()[1:]]
            ids = [i - 1 if i > 0 else len(vertices) + i for i in ids]
            faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
    return np.array(vertices, float), np.array(faces, np.int64)


def rig_from_vertices(vertices: np.ndarray, fdp_vertices: dict[str, int]) -> dict:
    """A rig dict (fdp, frame, fapu) from ground-truth FDP vertex ids."""
    fdp = {k: {"vertex": int(v), "position": vertices[v].tolist(), "source": "manual"}
           for k, v in fdp_vertices.items()}
    positions = {k: vertices[v] for k, v in fdp_vertices.items()}
    frame = face_frame(positions)
    fapu, _ = measure_fapu(positions, frame)
    return {"fdp": fdp, "frame": frame.as_dict(), "fapu": fapu}


#: MediaPipe's published lip contours (face_mesh_connections.py, FACEMESH_LIPS), upper and lower,
#: outer and inner, without the four corners (61, 291 outer; 78, 308 inner), which are on both.
MP_UPPER_LIP = (185, 40, 39, 37, 0, 267, 269, 270, 409, 191, 80, 81, 82, 13, 312, 311, 310, 415)
MP_LOWER_LIP = (146, 91, 181, 84, 17, 314, 405, 321, 375, 95, 88, 178, 87, 14, 317, 402, 318, 324)
#: MediaPipe's eyelid contours (FACEMESH_RIGHT_EYE / LEFT_EYE) without the corners (33, 133;
#: 263, 362): upper lid, lower lid.
MP_RIGHT_UPPER_LID = (246, 161, 160, 159, 158, 157, 173)
MP_RIGHT_LOWER_LID = (7, 163, 144, 145, 153, 154, 155)
MP_LEFT_UPPER_LID = (466, 388, 387, 386, 385, 384, 398)
MP_LEFT_LOWER_LID = (249, 390, 373, 374, 380, 381, 382)


@cache
def mediapipe_mesh() -> tuple[np.ndarray, np.ndarray, dict]:
    """MediaPipe canonical face with iris: vertices, faces, ground-truth rig, lip/lid sets.

    Vertex i is landmark i, so autofdp/data/fdp_landmarks.csv gives the exact FDPs.
    """
    vertices, faces = read_obj(CORPUS / "mediapipe_canonical" / "face_model_with_iris.obj")
    fdps = {}
    for row in read_table("fdp_landmarks.csv"):
        ids = [int(i) for i in row["landmarks"].split()]
        if max(ids) < len(vertices):
            centre = vertices[ids].mean(axis=0)
            fdps[row["fdp"]] = int(np.argmin(np.linalg.norm(vertices - centre, axis=1)))
    sets = {"upper lip": MP_UPPER_LIP, "lower lip": MP_LOWER_LIP,
            "right upper lid": MP_RIGHT_UPPER_LID, "right lower lid": MP_RIGHT_LOWER_LID,
            "left upper lid": MP_LEFT_UPPER_LID, "left lower lid": MP_LEFT_LOWER_LID}
    return vertices, faces, {"rig": rig_from_vertices(vertices, fdps),
                             "sets": {k: np.array(v) for k, v in sets.items()}}


#: iBUG-68 landmark (0-based) -> FDP, for ICT's vertex_indices.json.
ICT_IBUG_FDP = {8: "2.1", 36: "3.12", 39: "3.8", 42: "3.11", 45: "3.7", 48: "8.4", 54: "8.3",
                51: "8.1", 57: "8.2", 50: "8.6", 52: "8.5", 58: "8.8", 56: "8.7",
                62: "2.2", 66: "2.3", 60: "2.5", 64: "2.4", 61: "2.7", 63: "2.6", 67: "2.9",
                65: "2.8", 30: "9.3", 33: "9.15", 31: "9.2", 35: "9.1", 13: "2.13", 3: "2.14",
                10: "2.11", 6: "2.12", 17: "4.6", 19: "4.4", 21: "4.2", 22: "4.1", 24: "4.3",
                26: "4.5"}
ICT_FACE = slice(0, 9409)
ICT_EYEBALLS = slice(21451, 24591)


def _nearest(vertices: np.ndarray, candidates: np.ndarray, point: np.ndarray) -> int:
    return int(candidates[np.argmin(np.linalg.norm(vertices[candidates] - point, axis=1))])


@cache
def ict_mesh() -> tuple[np.ndarray, np.ndarray, dict]:
    """ICT FaceKit head: vertices, faces, ground-truth rig, lip/lid vertex sets.

    FDPs from the makers' 68 iBUG landmark vertices; lid midpoints 3.1-3.4 from the mean of the
    two iBUG lid points; pupils from the eyeball range (the most forward vertex of each eyeball).
    Lip and lid sets come from the boundary loops of the face sub-mesh, see ``ict_sets``.
    """
    vertices, faces = read_obj(CORPUS / "ict_facekit" / "generic_neutral_mesh.obj")
    assert len(vertices) == 26719  # file-order ids (trimesh splits seams: 28,911)
    lm = json.loads((CORPUS / "ict_facekit" / "vertex_indices.json").read_text())
    lm = lm["idx_to_landmark_verts"]
    fdps = {fdp: int(lm[i]) for i, fdp in ICT_IBUG_FDP.items()}
    face_ids = np.arange(ICT_FACE.start, ICT_FACE.stop)
    for fdp, (a, b) in {"3.2": (37, 38), "3.4": (40, 41), "3.1": (43, 44), "3.3": (46, 47)}.items():
        fdps[fdp] = _nearest(vertices, face_ids, 0.5 * (vertices[lm[a]] + vertices[lm[b]]))
    fdps["2.10"] = _nearest(vertices, face_ids, 0.5 * (vertices[lm[8]] + vertices[lm[57]]))
    eye = np.arange(ICT_EYEBALLS.start, ICT_EYEBALLS.stop)
    for fdp, side in (("3.5", 1.0), ("3.6", -1.0)):
        ids = eye[side * vertices[eye, 0] > 0]
        fdps[fdp] = int(ids[np.argmax(vertices[ids, 2])])
    rig = rig_from_vertices(vertices, fdps)
    return vertices, faces, {"rig": rig, "sets": ict_sets(vertices, faces, rig)}


def ict_sets(vertices: np.ndarray, faces: np.ndarray, rig: dict) -> dict[str, np.ndarray]:
    """Upper/lower lip and lid vertex sets of ICT, independent of the region code.

    The face sub-mesh (ICT's vertex range 0-9408) has real openings: the mouth slit (its edge is
    inside the mouth, where the lips roll in) and the two eye openings are boundary loops. The
    loop nearest the inner lip corner 2.4 is the mouth; its two x-extremes are the corners and
    split it into the upper and the lower chain. Candidates are the face vertices within
    0.25 MW0 (straight line) of the loop and between the corners (|x - centre| < 0.85 of the half
    width, so the corners, which belong to both lips, are left out). Without the corners the
    candidates fall into separate pieces of the mesh's own connectivity: the pieces touching the
    upper chain are the upper lip, those touching the lower chain the lower lip (a piece touching
    both fails the helper). Eyelids the same with each eye opening and 0.12 ES0.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    face_faces = faces[(faces < ICT_FACE.stop).all(axis=1)]
    loops = closed_boundary_loops(face_faces)
    frame_axes = np.array([rig["frame"]["x"], rig["frame"]["y"], rig["frame"]["z"]])
    local = (vertices - np.array(rig["frame"]["origin"])) @ frame_axes.T
    face_ids = np.unique(face_faces)
    edges = np.concatenate([face_faces[:, [0, 1]], face_faces[:, [1, 2]], face_faces[:, [2, 0]]])
    out = {}
    specs = (("lip", "2.4", rig["fapu"]["MW0"], 0.25), ("right lid", "3.8", rig["fapu"]["ES0"],
             0.12), ("left lid", "3.11", rig["fapu"]["ES0"], 0.12))
    for name, through, unit, reach in specs:
        target = rig["fdp"][through]["vertex"]
        loop = min(loops, key=lambda lp: np.min(np.linalg.norm(
            vertices[lp] - vertices[target], axis=1)))
        x = local[loop, 0]
        i, j = int(np.argmin(x)), int(np.argmax(x))
        a, b = sorted((i, j))
        chain1, chain2 = loop[a:b + 1], np.r_[loop[b:], loop[:a + 1]]
        upper, lower = (chain1, chain2) if local[chain1, 1].mean() > local[chain2, 1].mean() \
            else (chain2, chain1)
        centre_x = 0.5 * (x.min() + x.max())
        half = 0.5 * (x.max() - x.min())
        band = face_ids[np.abs(local[face_ids, 0] - centre_x) < 0.85 * half]
        d_loop = np.min(np.linalg.norm(vertices[band][:, None] - vertices[loop][None], axis=2), 1)
        cand = np.zeros(len(vertices), bool)
        cand[band[d_loop < reach * unit]] = True
        keep = cand[edges[:, 0]] & cand[edges[:, 1]]
        graph = sp.coo_matrix((np.ones(keep.sum()), (edges[keep, 0], edges[keep, 1])),
                              shape=(len(vertices),) * 2)
        _, labels = connected_components(graph, directed=False)
        up_labels = set(labels[upper[cand[upper]]].tolist())
        low_labels = set(labels[lower[cand[lower]]].tolist())
        assert not up_labels & low_labels, f"ICT {name}: upper and lower pieces are connected"
        ids = np.flatnonzero(cand)
        prefix = "" if name == "lip" else name.split()[0] + " "
        noun = "lip" if name == "lip" else "lid"
        out[f"{prefix}upper {noun}"] = ids[np.isin(labels[ids], list(up_labels))]
        out[f"{prefix}lower {noun}"] = ids[np.isin(labels[ids], list(low_labels))]
    return out


CORPUS_MESHES = {"mediapipe": mediapipe_mesh, "ict": ict_mesh}

# ----------------------------------------------------------------------------------------------
# analytic meshes


def grid_mesh(n: int = 21, spacing: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """A flat square grid in the z = 0 plane, each cell split into 4 triangles by its centre.

    Returns ``(vertices (n^2 + (n-1)^2, 3), faces (4 (n-1)^2, 3))``; the first n^2 vertices are
    the grid points, row-major (x fastest).
    """
    xs = np.arange(n) * spacing
    gx, gy = np.meshgrid(xs, xs)
    corners = np.c_[gx.ravel(), gy.ravel(), np.zeros(n * n)]
    cx, cy = np.meshgrid(xs[:-1] + spacing / 2, xs[:-1] + spacing / 2)
    centres = np.c_[cx.ravel(), cy.ravel(), np.zeros((n - 1) ** 2)]
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    b, c, d = a + 1, a + n + 1, a + n
    m = n * n + np.arange((n - 1) ** 2)
    faces = np.concatenate([np.c_[a, b, m], np.c_[b, c, m], np.c_[c, d, m], np.c_[d, a, m]])
    return np.vstack([corners, centres]), faces


def flat_rig(vertices: np.ndarray, centre: int) -> dict:
    """A rig on a flat mesh: the face frame = the mesh axes, ES0 = 1, every FDP at ``centre``."""
    fapu = {"ES0": 1.0, "IRISD0": 0.2, "ENS0": 0.6, "MNS0": 0.4, "MW0": 0.8, "AU": 1e-5}
    fdp = {k: {"vertex": int(centre), "position": vertices[centre].tolist()}
           for k in ("2.1", "2.2", "2.3", "3.1", "4.1", "9.3")}
    return {"fdp": fdp, "fapu": fapu,
            "frame": {"origin": [0.0, 0.0, 0.0], "x": [1.0, 0, 0], "y": [0, 1.0, 0],
                      "z": [0, 0, 1.0]}}


# ----------------------------------------------------------------------------------------------
# geodesic distance


def test_geodesic_on_sphere_matches_great_circle():
    # Unit icosphere (subdivision 4, 2,562 vertices): the surface distance is the great-circle
    # angle. The unfolded-edge Dijkstra is measured at a 2 % median error here; allow 4 % median
    # and 8 % worst over 0.1-1.5 rad (a plain edge Dijkstra has ~10 % median and fails).
    sphere = trimesh.creation.icosphere(subdivisions=4)
    solver = GeodesicSolver(sphere.vertices, sphere.faces)
    unit = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1)[:, None]
    for source in (0, 500, 2000):
        truth = np.arccos(np.clip(unit @ unit[source], -1, 1))
        dist = solver.distance([source])
        sel = (truth > 0.1) & (truth < 1.5)
        rel = np.abs(dist[sel] / truth[sel] - 1)
        assert np.median(rel) < 0.04
        assert rel.max() < 0.08
    plain = GeodesicSolver(sphere.vertices, sphere.faces, unfold=False).distance([0])
    truth = np.arccos(np.clip(unit @ unit[0], -1, 1))
    sel = (truth > 0.1) & (truth < 1.5)
    assert np.median(plain[sel] / truth[sel] - 1) > 0.05


def test_geodesic_max_distance_components_and_unreferenced():
    # Two separate unit squares and one vertex no triangle uses.
    v, f = grid_mesh(5, 0.25)
    v2 = v + [5.0, 0, 0]
    vertices = np.vstack([v, v2, [[9.0, 9.0, 9.0]]])
    faces = np.vstack([f, f + len(v)])
    solver = GeodesicSolver(vertices, faces)
    d = solver.distance([0], max_distance=0.6)
    assert d[0] == 0
    assert np.isinf(d[len(v):]).all()  # other component and the lone vertex
    finite = d[np.isfinite(d)]
    assert finite.max() <= 0.6
    # On a flat grid with the unfolded edges, distances along the axis are exact.
    assert d[2] == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(ValueError, match="sources"):
        solver.distance([len(vertices)])


def test_geodesic_validates_input():
    with pytest.raises(Exception, match=r"\(n, 3\)"):
        GeodesicSolver(np.zeros((4, 2)), np.array([[0, 1, 2]]))
    with pytest.raises(Exception, match="outside"):
        GeodesicSolver(np.zeros((3, 3)), np.array([[0, 1, 3]]))


def test_geodesic_handles_degenerate_triangles_and_duplicates():
    # A grid with a zero-area triangle and a duplicated vertex at a seam: distances stay finite
    # and the welded duplicate is at distance 0 from its twin.
    v, f = grid_mesh(5, 0.25)
    dup = len(v)
    vertices = np.vstack([v, v[[6]]])
    faces = np.vstack([f, [[0, 1, 1]], [[dup, 7, 12]]])
    d = GeodesicSolver(vertices, faces, weld=True).distance([6])
    assert d[dup] == 0.0
    # Unwelded, the duplicate is reached only through its own triangle (via vertex 7 or 12).
    assert GeodesicSolver(vertices, faces).distance([6])[dup] == pytest.approx(0.25 * 2)
    assert np.isfinite(d[: len(v)]).all()


# ----------------------------------------------------------------------------------------------
# the paper's weights


def polar_disc(rings: int = 10, spokes: int = 24, step: float = 0.1
               ) -> tuple[np.ndarray, np.ndarray]:
    """A flat disc: a centre vertex (id 0) and ``rings`` circles of ``spokes`` vertices, ring k
    at radius ``k * step``, triangulated between neighbouring rings.

    Every vertex is reached from the centre along a straight spoke, so its geodesic distance is
    exactly its ring's radius.
    """
    angles = np.arange(spokes) * 2 * np.pi / spokes
    pts = [np.zeros(3)]
    for k in range(1, rings + 1):
        pts.extend(np.c_[k * step * np.cos(angles), k * step * np.sin(angles), np.zeros(spokes)])
    ring = lambda k, j: 1 + (k - 1) * spokes + (j % spokes)  # noqa: E731
    faces = [[0, ring(1, j), ring(1, j + 1)] for j in range(spokes)]
    for k in range(1, rings):
        for j in range(spokes):
            faces.append([ring(k, j), ring(k + 1, j), ring(k + 1, j + 1)])
            faces.append([ring(k, j), ring(k + 1, j + 1), ring(k, j + 1)])
    return np.array(pts), np.array(faces)


@pytest.mark.parametrize("falloff", ["linear", "cosine"])
def test_region_weights_follow_the_paper_on_a_disc(falloff):
    # Polar disc, FDP at the centre: D_i is exactly the ring radius (straight spokes), the region
    # of radius 0.55 is rings 0-5 and D_max = 0.5 (the largest distance in the set), so
    # W = 1 - D/Dmax (or the raised cosine) is known exactly; ring 5 has W = 0 and is dropped.
    v, f = polar_disc()
    rig = flat_rig(v, 0)
    builder = RegionBuilder(v, f, rig, falloff=falloff, barriers=False)
    region = builder.build("9.3", radius=0.55)
    assert region.vertices[0] == 0 and region.weights[0] == 1.0
    ring_radius = np.linalg.norm(v[region.vertices], axis=1)
    np.testing.assert_allclose(region.distances, ring_radius, atol=1e-12)
    assert set(region.vertices.tolist()) == set(range(1 + 4 * 24))  # rings 0-4
    t = ring_radius / 0.5
    expected = 1 - t if falloff == "linear" else 0.5 * (1 + np.cos(np.pi * t))
    np.testing.assert_allclose(region.weights, expected, atol=1e-12)
    assert (region.weights > 0).all() and (region.weights <= 1).all()
    # Non-increasing with distance (no barrier here).
    order = np.argsort(region.distances, kind="stable")
    assert (np.diff(region.weights[order]) <= 1e-15).all()


def test_falloff_validates():
    with pytest.raises(ValueError, match="falloff"):
        falloff_weights(np.zeros(3), 1.0, "gaussian")
    v, f = grid_mesh(5)
    with pytest.raises(ValueError, match="radius"):
        RegionBuilder(v, f, flat_rig(v, 12), barriers=False).build("2.1", radius=-1.0)
    with pytest.raises(Exception, match="not labelled"):
        RegionBuilder(v, f, flat_rig(v, 12), barriers=False).build("5.1")


def test_default_radius_scales_with_fapu():
    fapu = {"ES0": 2.0, "MW0": 3.0, "IRISD0": 1.0, "ENS0": 1.0, "MNS0": 1.0}
    assert default_radius("2.2", fapu) == pytest.approx(0.6 * 3.0)  # lips in MW0
    assert default_radius("4.1", fapu) == pytest.approx(0.45 * 2.0)  # brows in ES0
    doubled = {k: 2 * v for k, v in fapu.items()}
    for fdp in ("2.1", "3.1", "5.3", "8.4", "9.3"):
        assert default_radius(fdp, doubled) == pytest.approx(2 * default_radius(fdp, fapu))
    with pytest.raises(KeyError):
        default_radius("11.1", fapu)


# ----------------------------------------------------------------------------------------------
# barriers and sides on the corpus

UPPER_LIP_FDPS = ("2.2", "2.6", "2.7", "8.1", "8.5", "8.6")
LOWER_LIP_FDPS = ("2.3", "2.8", "2.9", "8.2", "8.7", "8.8")


@cache
def corpus_regions(name: str):
    vertices, faces, info = CORPUS_MESHES[name]()
    builder = RegionBuilder(vertices, faces, info["rig"])
    return builder, builder.build_all()


@needs_corpus
@pytest.mark.parametrize("name", list(CORPUS_MESHES))
def test_lips_never_move_the_other_lip(name):
    _, _, info = CORPUS_MESHES[name]()
    _, regions = corpus_regions(name)
    upper, lower = set(info["sets"]["upper lip"]), set(info["sets"]["lower lip"])
    assert len(upper) >= 10 and len(lower) >= 10
    moved_any_lip = 0
    for fdp in UPPER_LIP_FDPS:
        if fdp in regions:
            members = set(regions[fdp].vertices.tolist())
            assert not members & lower, f"{fdp} moves lower-lip vertices {sorted(members & lower)}"
            moved_any_lip += bool(members & upper)
    for fdp in LOWER_LIP_FDPS:
        if fdp in regions:
            members = set(regions[fdp].vertices.tolist())
            assert not members & upper, f"{fdp} moves upper-lip vertices {sorted(members & upper)}"
            moved_any_lip += bool(members & lower)
    # The regions are not trivially empty: each lip FDP drags vertices of its own lip.
    assert moved_any_lip >= 10


@needs_corpus
@pytest.mark.parametrize("name", list(CORPUS_MESHES))
def test_eyelids_never_move_the_other_lid(name):
    _, _, info = CORPUS_MESHES[name]()
    _, regions = corpus_regions(name)
    for side, upper_fdp, lower_fdp in (("right", "3.2", "3.4"), ("left", "3.1", "3.3")):
        upper = set(info["sets"][f"{side} upper lid"])
        lower = set(info["sets"][f"{side} lower lid"])
        up_members = set(regions[upper_fdp].vertices.tolist())
        low_members = set(regions[lower_fdp].vertices.tolist())
        assert not up_members & lower, f"{upper_fdp} moves {side} lower-lid vertices"
        assert not low_members & upper, f"{lower_fdp} moves {side} upper-lid vertices"
        assert up_members & upper and low_members & lower


@needs_corpus
@pytest.mark.parametrize("name", list(CORPUS_MESHES))
def test_left_right_separation(name):
    # A left-side FDP (fdp_points.csv side L) moves nothing beyond the midline band (0.1 ES0) on
    # the right (face-frame x < -0.1 ES0), and the reverse.
    vertices, _, info = CORPUS_MESHES[name]()
    builder, regions = corpus_regions(name)
    x = builder.face_coords[:, 0]
    band = 0.1 * info["rig"]["fapu"]["ES0"]
    checked = 0
    for fdp, region in regions.items():
        side = fdp_points()[fdp]["side"]
        if side == "L":
            assert x[region.vertices].min() >= -band - 1e-9, fdp
            checked += 1
        elif side == "R":
            assert x[region.vertices].max() <= band + 1e-9, fdp
            checked += 1
    assert checked >= 10


@needs_corpus
@pytest.mark.parametrize("name", list(CORPUS_MESHES))
def test_regions_stay_on_their_component_and_weights_are_valid(name):
    builder, regions = corpus_regions(name)
    from autofdp.rig.rotations import components

    labels = components(builder)
    for fdp, region in regions.items():
        assert region.vertices[0] == region.vertex and region.weights[0] == 1.0
        assert (region.weights > 0).all() and (region.weights <= 1).all(), fdp
        assert (np.unique(labels[region.vertices]) == labels[region.vertex]).all(), fdp
        # A region reaches its radius, farther straight up or down by its reach factors.
        reach = region.radius * max(1.0, *reach_factors(fdp))
        assert region.distances.max() <= reach
        # Barriers only ever lower a weight below the falloff of the distance (D_max <= reach,
        # so the falloff with the reach is an upper bound).
        bound = falloff_weights(region.distances, reach, region.falloff)
        assert (region.weights[1:] <= bound[1:] + 1e-12).all(), fdp


@needs_corpus
def test_barrier_cut_is_found_on_joined_lips():
    # MediaPipe joins the lips with triangles: the lip cut must remove edges (on ICT's slit the
    # path follows the boundary and removes few or none).
    builder, _ = corpus_regions("mediapipe")
    lips = next(b for b in builder.barriers if b.name == "lips")
    assert len(lips.cut_edges) >= 10
    # The cut runs through the inner upper contour: 13 (2.2), 311, 81, and the corners.
    assert {13, 311, 81, 78, 308} <= set(lips.path.tolist())
    assert [b.name for b in builder.barriers] == [b[0] for b in BARRIERS]


# ----------------------------------------------------------------------------------------------
# rig entries


@needs_corpus
def test_animation_data_is_json_ready_and_rebuild_changes_one_fdp():
    vertices, faces, info = mediapipe_mesh()
    rig = dict(info["rig"])
    builder = RegionBuilder(vertices, faces, rig)
    data = animation_data(vertices, faces, rig, builder=builder)
    text = json.dumps(data)
    assert json.loads(text) == data
    rig.update(json.loads(text))
    before = {k: {kk: json.dumps(vv) for kk, vv in rig[k].items()}
              for k in ("regions", "facedeftables", "rotations")}
    # Move the left upper-lid point 3.1 to its neighbour on the lid, with a bigger radius.
    rig["fdp"] = dict(rig["fdp"])
    rig["fdp"]["3.1"] = dict(rig["fdp"]["3.1"], vertex=385)
    new_radius = 1.2 * rig["regions"]["3.1"]["radius"]
    new = rebuild_fdp(builder, rig, "3.1", radius=new_radius)
    changed = {k: {kk for kk, vv in new[k].items() if json.dumps(vv) != before[k].get(kk)}
               for k in new}
    # FAP 19 turns the lid (a rotation entry); its table is the lid's fold lifted when the eye
    # opens wider (assemble.lids_open_wider), which the lid's region bounds.
    assert changed == {"regions": {"3.1"}, "facedeftables": {"19"}, "rotations": {"19"}}
    assert new["regions"]["3.1"]["vertices"][0] == 385
    assert new["regions"]["3.1"]["radius"] == pytest.approx(new_radius, rel=1e-5)
    assert 385 in new["rotations"]["19"]["vertices"]
    # Entry order is kept, so the rest of the file is byte-identical too.
    for key in new:
        assert list(new[key]) == list(rig[key])


def test_the_lips_guard_gives_way_behind_the_lips_where_the_race_is_clear():
    # MakeHuman's identities (benchmarks/identities.py): a lower lip pressed to the upper one
    # curls up behind it, past the upper lip's line. The guard (no lower-lip weight above the
    # upper line) held those lower-lip vertices still beside moving ones, though the race gave
    # them to the lower lip five times over: push_b_lip (16) alone held 23 vertices still on 8 of
    # the 18 identities (4 on 3 with this).
    from autofdp.rig.regions import GUARD_CLEAR_RACE, clear_race, guard_factors

    ratio = GUARD_CLEAR_RACE["MW0"]
    # three vertices 0.05 above the upper line (margin 0.01): behind the lips with a clear race
    # to the lower lip; behind with a close race; in front with a clear race.
    d_up, d_low = np.array([0.30, 0.25, 0.30]), np.array([0.06, 0.20, 0.06])
    behind_lips = np.array([True, True, False])
    clear_up, clear_low = clear_race(d_up, d_low, ratio)
    up, low = guard_factors(np.full(3, -0.05), np.full(3, 0.05), 0.01, 1.0,
                            clear_up & behind_lips, clear_low & behind_lips)
    assert low.tolist() == [1.0, 0.0, 0.0]
    assert up.tolist() == [1.0, 1.0, 1.0]  # nothing below the lower line
    assert not clear_race(np.array([np.inf]), np.array([np.inf]), ratio)[0].any()
