"""Benchmark of the regions stage: geodesic accuracy and speed, the seam of each falloff, the time
of regions + tables + rotations on the ICT head and on a ~420k-vertex subdivided copy.

``run() -> dict[str, float]`` returns the measured figures; ``python benchmarks/bench_regions.py
[--pictures DIR]`` prints them (and writes the region and jaw pictures). Needs ../shared.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from functools import cache
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autofdp.fapu import face_frame, measure_fapu  # noqa: E402
from autofdp.geometry.geodesic import GeodesicSolver  # noqa: E402
from autofdp.io.mesh import load_mesh  # noqa: E402
from autofdp.resources import read_table  # noqa: E402
from autofdp.rig import facedeftable, rotations  # noqa: E402
from autofdp.rig.assemble import animation_data  # noqa: E402
from autofdp.rig.regions import RegionBuilder  # noqa: E402

CORPUS = ROOT.parent / "shared" / "corpus" / "meshes"

# ----------------------------------------------------------------------------------------------
# The two corpus meshes with ground-truth FDPs (the makers' own landmark vertices), so that the
# figures measure the regions stage and not the labelling.

#: iBUG-68 landmark (0-based) -> FDP, for ICT's vertex_indices.json.
ICT_IBUG_FDP = {8: "2.1", 36: "3.12", 39: "3.8", 42: "3.11", 45: "3.7", 48: "8.4", 54: "8.3",
                51: "8.1", 57: "8.2", 50: "8.6", 52: "8.5", 58: "8.8", 56: "8.7",
                62: "2.2", 66: "2.3", 60: "2.5", 64: "2.4", 61: "2.7", 63: "2.6", 67: "2.9",
                65: "2.8", 30: "9.3", 33: "9.15", 31: "9.2", 35: "9.1", 13: "2.13", 3: "2.14",
                10: "2.11", 6: "2.12", 17: "4.6", 19: "4.4", 21: "4.2", 22: "4.1", 24: "4.3",
                26: "4.5"}
#: ICT's face sub-mesh and its eyeballs (vertex id ranges, file order).
ICT_FACE = slice(0, 9409)
ICT_EYEBALLS = slice(21451, 24591)


def _rig(vertices: np.ndarray, fdp_vertices: dict[str, int]) -> dict:
    """A rig dict (fdp, frame, fapu) from FDP vertex ids."""
    fdp = {k: {"vertex": int(v), "position": vertices[v].tolist(), "source": "manual"}
           for k, v in fdp_vertices.items()}
    positions = {k: vertices[v] for k, v in fdp_vertices.items()}
    frame = face_frame(positions)
    fapu, _ = measure_fapu(positions, frame)
    return {"fdp": fdp, "frame": frame.as_dict(), "fapu": fapu}


def _nearest(vertices: np.ndarray, candidates: np.ndarray, point: np.ndarray) -> int:
    return int(candidates[np.argmin(np.linalg.norm(vertices[candidates] - point, axis=1))])


@cache
def mediapipe_mesh() -> tuple[np.ndarray, np.ndarray, dict]:
    """MediaPipe's canonical face with iris: vertices, faces, ``{"rig": ..., "mesh": FaceMesh}``.

    Vertex i is landmark i, so autofdp/data/fdp_landmarks.csv gives the FDPs (the vertex
    nearest the mean of each FDP's landmarks).
    """
    mesh = load_mesh(CORPUS / "mediapipe_canonical" / "face_model_with_iris.obj", groups=["*"])
    vertices, faces = mesh.vertices, mesh.faces
    fdps = {}
    for row in read_table("fdp_landmarks.csv"):
        ids = [int(i) for i in row["landmarks"].split()]
        if max(ids) < len(vertices):
            centre = vertices[ids].mean(axis=0)
            fdps[row["fdp"]] = int(np.argmin(np.linalg.norm(vertices - centre, axis=1)))
    return vertices, faces, {"rig": _rig(vertices, fdps), "mesh": mesh}


@cache
def ict_mesh() -> tuple[np.ndarray, np.ndarray, dict]:
    """ICT FaceKit head: vertices, faces, ``{"rig": ..., "mesh": FaceMesh}``.

    FDPs from the makers' 68 iBUG landmark vertices; lid midpoints 3.1-3.4 from the mean of the
    two iBUG lid points; pupils the most forward vertex of each eyeball.
    """
    mesh = load_mesh(CORPUS / "ict_facekit" / "generic_neutral_mesh.obj", groups=["*"])
    vertices, faces = mesh.vertices, mesh.faces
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
    return vertices, faces, {"rig": _rig(vertices, fdps), "mesh": mesh}


# ----------------------------------------------------------------------------------------------
# Figures


def _fmm_from_vertex(solver, faces: np.ndarray, vertex_face: np.ndarray, vid: int) -> np.ndarray:
    f = int(vertex_face[vid])
    bary = [0.0, 0.0, 0.0]
    bary[int(np.flatnonzero(faces[f] == vid)[0])] = 1.0
    return solver.compute_distance([[(f, bary)]])


def geodesic_comparison(sources: int = 20) -> dict[str, float]:
    """Median / 95th-percentile relative error and time per source of four methods on ICT's face.

    Reference: fast marching on the face sub-mesh subdivided twice (16x the triangles), whose
    first vertices are the original ones; pairs 0.1-1.2 ES0 apart.
    """
    import potpourri3d as pp3d
    import trimesh

    vertices, faces, info = ict_mesh()
    es0 = info["rig"]["fapu"]["ES0"]
    face_tris = faces[(faces < 9409).all(axis=1)]
    face_v = vertices[:9409]
    fine_v, fine_f = trimesh.remesh.subdivide(face_v, face_tris)
    fine_v, fine_f = trimesh.remesh.subdivide(fine_v, fine_f)

    def vertex_face(f: np.ndarray, n: int) -> np.ndarray:
        out = np.zeros(n, np.int64)
        out[f.ravel()] = np.repeat(np.arange(len(f)), 3)
        return out

    reference = pp3d.MeshFastMarchingDistanceSolver(fine_v, fine_f)
    vf_fine = vertex_face(fine_f, len(fine_v))
    t0 = time.perf_counter()
    aug = GeodesicSolver(vertices, faces)
    t_aug = time.perf_counter() - t0
    plain = GeodesicSolver(vertices, faces, unfold=False)
    t0 = time.perf_counter()
    heat = pp3d.MeshHeatMethodDistanceSolver(face_v, face_tris)
    t_heat = time.perf_counter() - t0
    fmm = pp3d.MeshFastMarchingDistanceSolver(face_v, face_tris)
    vf = vertex_face(face_tris, len(face_v))
    rng = np.random.default_rng(0)
    src = rng.choice(np.unique(face_tris), sources, replace=False)
    methods = {
        "dijkstra_edges": lambda s: plain.distance([s], max_distance=1.3 * es0)[:9409],
        "dijkstra_unfolded": lambda s: aug.distance([s], max_distance=1.3 * es0)[:9409],
        "heat": lambda s: heat.compute_distance(int(s)),
        "fast_marching": lambda s: _fmm_from_vertex(fmm, face_tris, vf, int(s)),
    }
    errors: dict[str, list] = {k: [] for k in methods}
    times = dict.fromkeys(methods, 0.0)
    for s in src:
        truth = _fmm_from_vertex(reference, fine_f, vf_fine, int(s))[:9409]
        sel = (truth > 0.1 * es0) & (truth < 1.2 * es0)
        for name, fn in methods.items():
            t0 = time.perf_counter()
            d = fn(s)
            times[name] += time.perf_counter() - t0
            errors[name].append(d[sel] / truth[sel] - 1)
    out = {"geodesic_setup_unfolded_s": t_aug, "geodesic_setup_heat_face_only_s": t_heat}
    for name, errs in errors.items():
        e = np.abs(np.concatenate(errs))
        out[f"geodesic_{name}_median_err"] = float(np.median(e))
        out[f"geodesic_{name}_p95_err"] = float(np.percentile(e, 95))
        out[f"geodesic_{name}_ms_per_source"] = 1000 * times[name] / len(src)
    return out


def face_gradients(vertices: np.ndarray, faces: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Gradient ``(m, 3)`` of the piecewise-linear field ``w (n,)`` on each triangle."""
    p0, p1, p2 = (vertices[faces[:, k]] for k in range(3))
    n = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(n, axis=1)
    nu = n / np.where(area2 > 0, area2, 1)[:, None]
    g = (np.cross(nu, p2 - p1) * w[faces[:, 0], None] + np.cross(nu, p0 - p2) * w[faces[:, 1], None]
         + np.cross(nu, p1 - p0) * w[faces[:, 2], None])
    return g / np.where(area2 > 0, area2, 1)[:, None]


def seam_comparison() -> dict[str, float]:
    """Jump of the displacement gradient at the region border, linear vs cosine, on ICT.

    For each region (barriers off: the border is the geodesic circle), the weight field is
    extended by 0 outside; the jump across an edge is |grad w| difference of its two triangles.
    Border edges: both ends outside the region, one triangle touching it. Reported as the mean
    border jump over the mean |grad w| inside the region (1 = the full slope stops dead).
    """
    vertices, faces, info = ict_mesh()
    rig = info["rig"]
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    ks = key[order]
    same = np.flatnonzero((ks[1:] == ks[:-1]).all(axis=1))
    fa, fb = order[same] % len(faces), order[same + 1] % len(faces)
    ea, eb = ks[same, 0], ks[same, 1]
    out = {}
    for falloff in ("linear", "cosine"):
        builder = RegionBuilder(vertices, faces, rig, falloff=falloff, barriers=False)
        ratios, apex = [], []
        for fdp in ("2.2", "2.3", "4.1", "4.4", "9.3", "2.4", "3.1"):
            region = builder.build(fdp)
            w = np.zeros(len(vertices))
            w[region.vertices] = region.weights
            g = face_gradients(vertices, faces, w)
            inside = (w[faces] > 0).all(axis=1)
            mean_inside = np.linalg.norm(g[inside], axis=1).mean()
            jump = np.linalg.norm(g[fa] - g[fb], axis=1)
            touch = (w[faces] > 0).any(axis=1)
            border = (w[ea] == 0) & (w[eb] == 0) & (touch[fa] != touch[fb])
            ratios.append(jump[border].mean() / mean_inside)
            # The kink at the FDP itself: the mean jump over the edges of its one-ring.
            at = (ea == region.vertex) | (eb == region.vertex)
            apex.append(jump[at].mean() / mean_inside)
        out[f"seam_{falloff}_border_jump"] = float(np.mean(ratios))
        out[f"seam_{falloff}_apex_jump"] = float(np.mean(apex))
    return out


def speed(repeats: int = 3, *, fine: bool = True) -> dict[str, float]:
    """Seconds for regions + tables + rotations (``animation_data``) on ICT and (``fine``) on ICT
    subdivided twice (vertex ids of the original kept, so the same rig applies; ~20 s)."""
    import trimesh

    vertices, faces, info = ict_mesh()
    rig = info["rig"]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        animation_data(vertices, faces, rig)
        best = min(best, time.perf_counter() - t0)
    out = {"ict_vertices": float(len(vertices)), "ict_animation_data_s": best}
    if not fine:
        return out
    fine_v, fine_f = trimesh.remesh.subdivide(vertices, faces)
    fine_v, fine_f = trimesh.remesh.subdivide(fine_v, fine_f)
    t0 = time.perf_counter()
    builder = RegionBuilder(fine_v, fine_f, rig)
    t_setup = time.perf_counter() - t0
    regions = builder.build_all()
    t_regions = time.perf_counter() - t0 - t_setup
    facedeftable.build_tables(regions, rig, exclude={3})
    rotations.build_rotations(fine_v, fine_f, rig, regions, builder=builder)
    t_all = time.perf_counter() - t0
    t0 = time.perf_counter()
    animation_data(fine_v, fine_f, rig, builder=builder)
    t_json = time.perf_counter() - t0
    out.update({"fine_vertices": float(len(fine_v)), "fine_setup_s": t_setup,
                "fine_regions_s": t_regions, "fine_regions_tables_rotations_s": t_all,
                "fine_animation_data_reusing_builder_s": t_json})
    return out


def deform(vertices: np.ndarray, data: dict, rig: dict, faps: dict[int, float]) -> np.ndarray:
    """Apply FAP values the documented way (tables, then jaw, eyeballs, head); for pictures."""
    out = np.array(vertices, float)
    for fap, value in faps.items():
        table = data["facedeftables"].get(str(fap))
        if table:
            unit = table["unit"]  # Table C-1's name ("MNS"); the rig's FAPU is "MNS0"
            fapu = rig["fapu"]["AU" if unit == "AU" else unit + "0"]
            out[table["vertices"]] += value * fapu / 1024 * np.asarray(table["motion"])
    for fap, value in faps.items():
        rot = data["rotations"].get(str(fap))
        if rot:
            axis = np.asarray(rot["axis"])
            centre = np.asarray(rot["center"])
            ids = np.asarray(rot["vertices"])
            angle = value * rot["radians_per_unit"] * np.asarray(rot["weights"])
            p = out[ids] - centre
            c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
            out[ids] = centre + p * c + np.cross(axis, p) * s + axis * (p @ axis)[:, None] * (1 - c)
    return out


def pictures(folder: Path) -> list[Path]:
    """Region colour maps of the corpus meshes and the jaw opened both ways."""
    import dataclasses

    from autofdp.render.region_picture import render_regions

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, loader in (("mediapipe", mediapipe_mesh), ("ict", ict_mesh)):
        vertices, faces, info = loader()
        rig, mesh = info["rig"], info["mesh"]
        regions = RegionBuilder(vertices, faces, rig).build_all()
        es0 = rig["fapu"]["ES0"]
        written.append(render_regions(mesh, regions, rig["frame"], es0,
                                      folder / f"regions_{name}.png"))
        for jaw in ("rotation", "translation"):
            data = animation_data(vertices, faces, rig, jaw=jaw)
            opened = dataclasses.replace(mesh, vertices=deform(vertices, data, rig, {3: 700}))
            written.append(render_regions(opened, {}, rig["frame"], es0,
                                          folder / f"jaw_{jaw}_{name}.png"))
    return written


def run(*, fine: bool = True) -> dict[str, float]:
    """All measured figures (seconds, relative errors, jump ratios); ``fine=False`` skips the
    subdivided copy of ICT (see :func:`speed`)."""
    if not CORPUS.is_dir():
        return {}
    out = {}
    out.update(geodesic_comparison())
    out.update(seam_comparison())
    out.update(speed(fine=fine))
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pictures", type=Path, help="write region and jaw pictures here")
    parser.add_argument("--quick", action="store_true", help="skip the subdivided ICT run")
    args = parser.parse_args()
    for key, value in run(fine=not args.quick).items():
        print(f"{key:45s} {value:10.4g}")
    if args.pictures:
        for path in pictures(args.pictures):
            print("wrote", path)
