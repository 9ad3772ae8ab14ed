"""Benchmark of the animation path: deformation frames/s against the memory bound, and rendering.

Synthetic head of the ICT head's size (26,626 vertices, a sphere of radius 10) with a realistic
FaceDefTable: 30 translational FAPs on the front of the face, each moving the 300-3,000 vertices
nearest its feature point with a cosine fall-off (165k non-zeros), plus a rigid left eye
(FAPs 23/25) and the head (48-50, every vertex). ``benchmarks/run.py`` passes the real ICT
mesh and rig to ``run``. Values: Xface's anger.fap (jaw, eyes and head turn in nearly every
frame) tiled to 1,024 frames, with the rotational FAPs zeroed for "translations only"; random
values when the corpus is absent.

Memory bound (issue 4): a numpy copy of as many bytes as one frame's product must read and
write -- the CSR table's values and indices plus the output positions -- timed in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh

from autofdp.animate.deform import Deformer

FRAMES = 1024
RENDER_FRAMES = 60
XFACE_ANGER = Path(__file__).resolve().parents[2] / "shared/corpus/fap/xface/anger.fap"


def synthetic_head() -> np.ndarray:
    """``(26626, 3)`` vertices of a sphere of radius 10 (the ICT head's vertex count)."""
    return np.asarray(trimesh.creation.uv_sphere(radius=10.0, count=[106, 128]).vertices)


def synthetic_rig(vertices: np.ndarray, n_faps: int = 30, seed: int = 0) -> dict:
    """A FaceDefTable of ``n_faps`` regions of 300-3000 vertices, eyes and head rotations."""
    rng = np.random.default_rng(seed)
    front = np.flatnonzero(vertices[:, 2] > 3.0)
    tables = {}
    for fap in rng.choice(np.r_[3:23, 31:43, 51:69], n_faps, replace=False):
        centre = vertices[rng.choice(front)]
        dist = np.linalg.norm(vertices - centre, axis=1)
        ids = np.sort(np.argsort(dist)[: int(rng.integers(300, 3000))])
        weight = 0.5 * (1.0 + np.cos(np.pi * dist[ids] / dist[ids].max()))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        tables[str(int(fap))] = {"unit": "MNS", "vertices": ids.tolist(),
                                 "motion": (weight[:, None] * direction).tolist()}
    eye = np.flatnonzero(np.linalg.norm(vertices - [3.0, 3.0, 9.0], axis=1) < 2.0).tolist()
    every = list(range(len(vertices)))
    rotations = {}
    for fap, axis, ids, centre in (
        (23, [0, 1, 0], eye, [3.0, 3.0, 8.0]), (25, [1, 0, 0], eye, [3.0, 3.0, 8.0]),
        (48, [1, 0, 0], every, [0, -5, 0]), (49, [0, 1, 0], every, [0, -5, 0]),
        (50, [0, 0, 1], every, [0, -5, 0]),
    ):
        rotations[str(fap)] = {"center": centre, "axis": axis, "radians_per_unit": 1e-5,
                               "vertices": ids, "weights": [1.0] * len(ids)}
    return {"fapu": {"ES0": 6.4, "IRISD0": 1.1, "ENS0": 3.9, "MNS0": 1.6, "MW0": 5.0,
                     "AU": 1e-5},
            "frame": {"origin": [0, 0, 0], "x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]},
            "facedeftables": tables, "rotations": rotations}


def best_time(fn: Callable[[], object], repeats: int = 5) -> float:
    """Minimum wall time of ``repeats`` calls, seconds (the least disturbed by other load)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def stream_values(frames: int, rotations: bool, seed: int = 1) -> np.ndarray:
    """Random FAP values (sd 150 units), and head and left-eye turns of up to ~0.5 rad."""
    rng = np.random.default_rng(seed)
    values = rng.normal(0.0, 150.0, (frames, 69))
    values[:, [23, 24, 25, 26, 48, 49, 50]] = 0.0
    if rotations:
        values[:, [23, 25, 48, 49, 50]] = rng.normal(0.0, 15000.0, (frames, 5))
    return values


def file_values(frames: int = FRAMES, path: Path = XFACE_ANGER) -> np.ndarray | None:
    """A real FAP file's values tiled to ``frames`` (None when the corpus is absent).

    Xface's anger drives the jaw (3), the eyeballs (23-26) and the head (48-50) in nearly every
    frame, as real files do.
    """
    if not path.is_file():
        return None
    from autofdp.animate.fapfile import read_fap

    values = read_fap(path).values
    return np.tile(values, (-(-frames // len(values)), 1))[:frames]


def bench_deform(deformer: Deformer, repeats: int = 7) -> dict[str, float]:
    """Frames/s of streaming deformation, translations only and with rotations, against the
    memory bound.

    The memory bound (issue 4) is a numpy copy of as many bytes as one frame's product must
    read and write: the CSR table's values and indices plus the output positions. It is timed
    interleaved with the deformation (copy, deform, copy, deform...) so that both see the same
    load from other processes; each figure is the median over ``repeats`` rounds of the best
    of a few calls, and the ratio is the median of the per-round ratios.
    """
    n = deformer.n
    nbytes = deformer.matrix.data.nbytes + deformer.matrix.indices.nbytes + n * 3 * 4
    src = np.ones(nbytes // 4, np.float32)
    dst = np.empty_like(src)
    real = file_values()
    rotating = real if real is not None else stream_values(FRAMES, True)
    still = rotating.copy()
    still[:, deformer.rotational] = 0.0
    runs: dict[str, list[float]] = {"copy": [], "translations": [], "with_rotations": []}
    for _ in range(repeats):
        runs["copy"].append(best_time(lambda: np.copyto(dst, src), 50))
        for label, values in (("translations", still), ("with_rotations", rotating)):
            t = best_time(lambda v=values: [None for _ in deformer.blocks(v)], 2)
            runs[label].append(t / len(values))
    out: dict[str, float] = {}
    for label in ("translations", "with_rotations"):
        t = float(np.median(runs[label]))
        out[f"deform_{label}_fps"] = 1.0 / t
        out[f"deform_{label}_us_per_frame"] = 1e6 * t
    out["deform_values"] = 1.0 if real is not None else 0.0  # 1: Xface anger.fap, 0: random
    out["memory_bound_us_per_frame"] = 1e6 * float(np.median(runs["copy"]))
    out["memory_bound_bytes"] = float(nbytes)
    ratios = np.divide(runs["translations"], runs["copy"])
    out["deform_vs_memory_bound"] = float(np.median(ratios))
    out["deform_with_rotations_vs_memory_bound"] = float(
        np.median(np.divide(runs["with_rotations"], runs["copy"]))
    )
    whole = np.empty((FRAMES, n, 3), np.float32)
    t = best_time(lambda: deformer.deform(rotating, whole), 3) / FRAMES
    out["deform_whole_array_fps"] = 1.0 / t
    out["table_nonzeros"] = float(deformer.matrix.nnz)
    out["vertices"] = float(n)
    return out


def bench_render(mesh, rig: dict, deformer: Deformer, size=(640, 480)) -> dict[str, float]:
    """Frames/s of deform + upload + draw at ``size`` with the per-frame split, ms.

    Uses the video settings :func:`autofdp.animate.animation.animate` uses (one sample + FXAA).
    """
    from autofdp.animate.video import face_camera
    from autofdp.render.renderer import VIDEO_SETTINGS, Renderer

    values = stream_values(RENDER_FRAMES, True)
    timing = {"deform": 0.0, "upload": 0.0, "draw": 0.0}
    with Renderer(mesh, *size, **VIDEO_SETTINGS) as renderer:
        camera = face_camera(deformer.neutral, rig, *size)
        renderer.draw(deformer.neutral, camera)  # first draw uploads everything: not timed
        t0 = time.perf_counter()
        for k in range(RENDER_FRAMES):
            t1 = time.perf_counter()
            positions = deformer.deform_frame(values[k])
            timing["deform"] += time.perf_counter() - t1
            renderer.draw(positions, camera)
            timing["upload"] += renderer.timing["upload"]
            timing["draw"] += renderer.timing["draw"]
        total = time.perf_counter() - t0
    out = {f"render_{k}_ms": 1e3 * v / RENDER_FRAMES for k, v in timing.items()}
    out["render_fps"] = RENDER_FRAMES / total
    return out


def synthetic_mesh(vertices: np.ndarray):
    """A FaceMesh of the synthetic head (no file behind it)."""
    from pathlib import Path

    from autofdp.io.mesh import FaceMesh

    shape = trimesh.creation.uv_sphere(radius=10.0, count=[106, 128])
    return FaceMesh(path=Path("synthetic_head"), sha256="", vertices=vertices,
                    faces=np.asarray(shape.faces, np.int64), render_mesh=shape,
                    render_to_file=np.arange(len(vertices)), texture=None)


def run(mesh=None, rig: dict | None = None) -> dict[str, float]:
    """All figures; a synthetic ICT-sized head and table unless ``mesh`` and ``rig`` are given."""
    if mesh is None:
        vertices = synthetic_head()
        mesh, rig = synthetic_mesh(vertices), synthetic_rig(vertices)
    t0 = time.perf_counter()
    deformer = Deformer(mesh.vertices, rig)
    results = {"deformer_build_s": time.perf_counter() - t0}
    results.update(bench_deform(deformer))
    results.update(bench_render(mesh, rig, deformer))
    return results


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:36s} {value:14.2f}")
