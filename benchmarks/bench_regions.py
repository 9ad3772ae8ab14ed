"""Benchmark of the regions stage: geodesic accuracy and speed, the seam of each falloff, the time
of regions + tables + rotations on the ICT head and on a ~420k-vertex subdivided copy.

``run() -> dict[str, float]`` returns the measured figures; ``python benchmarks/bench_regions.py
[--pictures DIR]`` prints them (and writes the region and jaw pictures). Needs ../shared.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from test_regions import CORPUS, ict_mesh, mediapipe_mesh  # noqa: E402

from autofdp.geometry.geodesic import GeodesicSolver  # noqa: E402
from autofdp.rig import facedeftable, rotations  # noqa: E402
from autofdp.rig.assemble import animation_data  # noqa: E402
from autofdp.rig.regions import RegionBuilder  # noqa: E402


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


def speed(repeats: int = 3) -> dict[str, float]:
    """Seconds for regions + tables + rotations (``animation_data``) on ICT and on ICT
    subdivided twice (vertex ids of the original kept, so the same rig applies)."""
    import trimesh

    vertices, faces, info = ict_mesh()
    rig = info["rig"]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        animation_data(vertices, faces, rig)
        best = min(best, time.perf_counter() - t0)
    out = {"ict_vertices": float(len(vertices)), "ict_animation_data_s": best}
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
            out[table["vertices"]] += value * rig["fapu"][table["unit"]] / 1024 * \
                np.asarray(table["motion"])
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
    from autofdp.render.region_picture import render_regions

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, loader in (("mediapipe", mediapipe_mesh), ("ict", ict_mesh)):
        vertices, faces, info = loader()
        rig = info["rig"]
        regions = RegionBuilder(vertices, faces, rig).build_all()
        focus = np.mean([vertices[rig["fdp"][k]["vertex"]] for k in ("3.5", "3.6", "2.1")], 0)
        es0 = rig["fapu"]["ES0"]
        written.append(render_regions(vertices, faces, regions, folder / f"regions_{name}.png",
                                      frame=rig["frame"], focus=focus, extent=1.3 * es0))
        for jaw in ("rotation", "translation"):
            data = animation_data(vertices, faces, rig, jaw=jaw)
            opened = deform(vertices, data, rig, {3: 700})
            written.append(render_regions(opened, faces, {}, folder / f"jaw_{jaw}_{name}.png",
                                          frame=rig["frame"], focus=focus, extent=1.3 * es0))
    return written


def run() -> dict[str, float]:
    """All measured figures (seconds, relative errors, jump ratios)."""
    if not CORPUS.is_dir():
        return {}
    out = {}
    out.update(geodesic_comparison())
    out.update(seam_comparison())
    out.update(speed())
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pictures", type=Path, help="write region and jaw pictures here")
    args = parser.parse_args()
    for key, value in run().items():
        print(f"{key:45s} {value:10.4g}")
    if args.pictures:
        for path in pictures(args.pictures):
            print("wrote", path)
