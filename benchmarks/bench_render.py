"""Benchmark of the video renderer: the ICT FaceKit head at 640x480, vertices changing every frame.

``Renderer.draw`` with a new ``(n, 3)`` array per frame, through the camera the animation video
uses (``autofdp.animate.video.face_camera``). The frames are deformed before the clock starts, so
the
figures are upload (vertex normals + ``glBufferSubData``) and draw (render + colour readback)
only. On Mesa llvmpipe the machine's other load moves these numbers by tens of percent: each
figure is the median over ``repeats`` runs of ``frames`` frames, each run's own median.

Run ``python benchmarks/bench_render.py`` for the video settings (``render.VIDEO_SETTINGS``)
and the defaults (the labelling views), ``--table`` for every ``samples``/``lighting``/``fxaa``
option. All renderers of one call draw in turn, frame by frame, so that a change in the
machine's load hits every option alike.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
from pathlib import Path
from typing import Any

import numpy as np

ICT = Path("/work/shared/corpus/meshes/ict_facekit/generic_neutral_mesh.obj")
SIZE = (640, 480)
FRAMES = 40
REPEATS = 3


def animated_frames(vertices: np.ndarray, count: int = 16) -> list[np.ndarray]:
    """``count`` file-order frames: a jaw-like vertical sway of the lower half of the head.

    Amplitude 2 % of the head's height, so every vertex of the lower half moves every frame
    (normals change, the silhouette changes) without changing the covered area much.
    """
    vertices = np.asarray(vertices, float)
    low, high = vertices[:, 1].min(), vertices[:, 1].max()
    weight = np.clip((0.5 * (low + high) - vertices[:, 1]) / (0.5 * (high - low)), 0.0, 1.0)
    frames = []
    for k in range(count):
        moved = vertices.copy()
        moved[:, 1] -= 0.02 * (high - low) * np.sin(2 * np.pi * k / count) * weight
        frames.append(moved.astype(np.float32))
    return frames


def measure(
    options: dict[str, dict[str, Any]],
    mesh_path: Path = ICT,
    *,
    frames: int = FRAMES,
    repeats: int = REPEATS,
) -> dict[str, dict[str, float]]:
    """Milliseconds per frame (upload, draw, both) and frames/s of ``Renderer.draw``.

    Parameters
    ----------
    options : dict
        Name -> keyword arguments of :class:`autofdp.render.renderer.Renderer`. The renderers draw
        in turn, one frame each, so that they share the machine's load.
    mesh_path : path
        Mesh to draw; the ICT FaceKit head by default. An empty dict if it is missing.
    frames, repeats
        Frames per run and runs; each figure is the median of the runs' medians.

    Returns
    -------
    dict
        Per name: ``upload_ms``, ``draw_ms``, ``frame_ms`` (their sum), ``fps``
        (``1000 / frame_ms``).
    """
    from autofdp.animate.video import face_camera
    from autofdp.io.mesh import load_mesh
    from autofdp.render.renderer import Renderer

    if not Path(mesh_path).is_file():
        return {}
    mesh = load_mesh(mesh_path)
    poses = animated_frames(mesh.vertices)
    camera = face_camera(mesh.vertices, {}, *SIZE)
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in options}
    with contextlib.ExitStack() as stack:
        renderers = {name: stack.enter_context(Renderer(mesh, *SIZE, **kw))
                     for name, kw in options.items()}
        for renderer in renderers.values():
            renderer.draw(poses[0], camera)  # compiles shaders and uploads: not timed
        for _ in range(repeats):
            times: dict[str, list[tuple[float, float]]] = {name: [] for name in options}
            for pose in itertools.islice(itertools.cycle(poses), frames):
                for name, renderer in renderers.items():
                    renderer.draw(pose, camera)
                    times[name].append((renderer.timing["upload"], renderer.timing["draw"]))
            for name in options:
                runs[name].append(tuple(np.median(np.asarray(times[name]), axis=0)))
    out = {}
    for name, values in runs.items():
        upload_s, draw_s = np.median(np.asarray(values), axis=0)
        frame_ms = 1e3 * float(upload_s + draw_s)
        out[name] = {"upload_ms": 1e3 * float(upload_s), "draw_ms": 1e3 * float(draw_s),
                     "frame_ms": frame_ms, "fps": 1e3 / frame_ms}
    return out


def run(mesh_path: Path = ICT) -> dict[str, float]:
    """Figures of the video settings (``video_*``) and of the defaults (``labelling_*``)."""
    from autofdp.render.renderer import VIDEO_SETTINGS

    results = measure({"video": VIDEO_SETTINGS, "labelling": {}}, mesh_path)
    return {f"{name}_{key}": value for name, figures in results.items()
            for key, value in figures.items()}


def table(mesh_path: Path = ICT) -> dict[str, dict[str, float]]:
    """:func:`measure` for every combination of ``samples``, ``lighting`` and ``fxaa``."""
    from autofdp.render.renderer import LIGHTINGS

    options = {
        f"samples={samples} lighting={lighting} fxaa={fxaa}":
            {"samples": samples, "lighting": lighting, "fxaa": fxaa}
        for samples, lighting, fxaa in itertools.product((4, 1), LIGHTINGS, (False, True))
    }
    return measure(options, mesh_path)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", action="store_true", help="every samples/lighting option")
    parser.add_argument("--mesh", type=Path, default=ICT)
    args = parser.parse_args()
    if args.table:
        print(f"{'option':40s} {'upload ms':>10s} {'draw ms':>10s} {'frame ms':>10s} {'fps':>8s}")
        for name, res in table(args.mesh).items():
            print(f"{name:40s} {res['upload_ms']:10.1f} {res['draw_ms']:10.1f} "
                  f"{res['frame_ms']:10.1f} {res['fps']:8.1f}")
    else:
        for key, value in run(args.mesh).items():
            print(f"{key:20s} {value:10.2f}")
