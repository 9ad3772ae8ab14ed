"""A live player: an open3d window showing the face driven by the FAP stream at its frame rate.

open3d's legacy :class:`open3d.visualization.Visualizer` is enough: one triangle mesh whose
vertices are replaced every frame. It needs a display (X11/Wayland, or Xvfb); without one the
player raises :class:`PlayerError` before opening anything.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable

import numpy as np

from autofdp.animate.deform import Deformer
from autofdp.errors import AutofdpError

logger = logging.getLogger(__name__)


class PlayerError(AutofdpError):
    """No display to play on, or the window could not be opened."""


def has_display() -> bool:
    """True when an X11 or Wayland display is configured (``DISPLAY`` / ``WAYLAND_DISPLAY``)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def play(
    mesh,
    deformer: Deformer,
    values: np.ndarray,
    fps: float,
    *,
    loop: bool = False,
    title: str = "autofdp",
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Play the frames in a window until the end (or until it is closed when ``loop``).

    Parameters
    ----------
    mesh : FaceMesh
        Faces (file order) for the window's mesh.
    deformer : Deformer
    values : (f, 69) float
        FAP values per frame.
    fps : float
        Playback rate; frames are dropped when drawing is slower than real time.
    loop : bool
        Start again at the end.
    title : str
        Window title.
    progress : callable, optional
        ``progress(done, total)`` per frame shown.

    Returns
    -------
    int
        Frames shown.

    Raises
    ------
    PlayerError
        No display, or open3d cannot create a window.
    """
    if not has_display():
        raise PlayerError(
            "no display for the live player (DISPLAY is not set); run it on a desktop, under "
            "xvfb-run, or write a video with -o instead"
        )
    import open3d as o3d

    vis = o3d.visualization.Visualizer()
    if not vis.create_window(window_name=title, width=800, height=800):
        raise PlayerError(f"open3d could not open a window on display {os.environ.get('DISPLAY')}")
    try:
        shape = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(deformer.neutral.astype(np.float64)),
            o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)),
        )
        shape.compute_vertex_normals()
        shape.paint_uniform_color([0.86, 0.70, 0.60])
        vis.add_geometry(shape)
        return _run(vis, shape, deformer, values, fps, loop, progress)
    finally:
        vis.destroy_window()


def _run(vis, shape, deformer, values, fps, loop, progress) -> int:
    import open3d as o3d

    total, shown = len(values), 0
    start = time.perf_counter()
    while True:
        # The frame due now (drop frames rather than drift when drawing is slow).
        k = int((time.perf_counter() - start) * fps)
        if k >= total:
            if not loop:
                return shown
            start, k = time.perf_counter(), 0
        shape.vertices = o3d.utility.Vector3dVector(
            deformer.deform_frame(values[k]).astype(np.float64)
        )
        shape.compute_vertex_normals()
        vis.update_geometry(shape)
        if not vis.poll_events():
            return shown  # window closed
        vis.update_renderer()
        shown += 1
        if progress is not None:
            progress(k + 1, total)
        delay = start + (k + 1) / fps - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
