"""A picture of the influence regions: the mesh coloured by which FDP drags each vertex.

Each region gets a colour; a vertex shows the colour of the region that weighs it most, blended
with grey by that weight, so the falloff and the borders are visible. The lip and eyelid regions
get contrasting colours (upper warm, lower cool) so a leak across a barrier shows at once. Two
views side by side: the front and a three-quarter view from the face's left.

Rendering goes through :class:`autofdp.render.renderer.Renderer` with per-vertex colours.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from autofdp.fapu import FaceFrame, head_mask
from autofdp.io.mesh import FaceMesh
from autofdp.io.output import write_atomic
from autofdp.render.camera import framing_camera
from autofdp.render.renderer import Renderer

logger = logging.getLogger(__name__)

#: Colours (RGB 0-1) of the barrier groups; other regions cycle through PALETTE.
GROUP_COLOURS = {
    "upper lip": (0.90, 0.15, 0.10), "lower lip": (0.10, 0.35, 0.95),
    "upper lid": (1.00, 0.60, 0.00), "lower lid": (0.00, 0.75, 0.85),
}
GROUPS = {
    "upper lip": ("2.2", "2.6", "2.7", "8.1", "8.5", "8.6"),
    "lower lip": ("2.3", "2.8", "2.9", "8.2", "8.7", "8.8"),
    "upper lid": ("3.1", "3.2"), "lower lid": ("3.3", "3.4"),
}
PALETTE = np.array([
    (0.55, 0.80, 0.20), (0.60, 0.30, 0.80), (0.95, 0.85, 0.20), (0.20, 0.60, 0.35),
    (0.85, 0.40, 0.60), (0.45, 0.55, 0.95), (0.75, 0.55, 0.25), (0.30, 0.85, 0.65),
])
BASE = np.array([0.78, 0.78, 0.76])


def _ids_weights(region: object) -> tuple[np.ndarray, np.ndarray]:
    """Vertex ids and weights of a Region or of a rig's region entry (a dict)."""
    if isinstance(region, Mapping):
        return np.asarray(region["vertices"], np.int64), np.asarray(region["weights"], float)
    return np.asarray(region.vertices, np.int64), np.asarray(region.weights, float)


def region_colours(n: int, regions: Mapping) -> np.ndarray:
    """Per-vertex RGB colours ``(n, 3)`` float in [0, 1] from regions (see the module docstring).

    Parameters
    ----------
    n : int
        Number of mesh vertices.
    regions : mapping of str to Region
        Regions by FDP id.
    """
    best_w = np.zeros(n)
    colour = np.tile(BASE, (n, 1))
    group_of = {fdp: g for g, ids in GROUPS.items() for fdp in ids}
    # Barrier groups last, so they are drawn over the big regions (chin, cheeks) they overlap.
    order = sorted(regions, key=lambda k: (k in group_of, k))
    for k, fdp in enumerate(order):
        region = regions[fdp]
        rgb = np.array(GROUP_COLOURS[group_of[fdp]] if fdp in group_of else
                       PALETTE[k % len(PALETTE)])
        ids, w = _ids_weights(region)
        win = w >= best_w[ids] if fdp in group_of else w > best_w[ids]
        ids, w = ids[win], w[win]
        best_w[ids] = w
        shade = np.sqrt(w)[:, None]  # sqrt so the faint border still shows
        colour[ids] = (1 - shade) * BASE + shade * rgb
    return colour


def render_regions(
    mesh: FaceMesh, regions: Mapping, frame: Mapping, es0: float, path: str | Path,
    *, size: int = 640,
) -> Path:
    """Render the regions as a colour map (front and three-quarter views) and write a PNG.

    Parameters
    ----------
    mesh : FaceMesh
    regions : mapping of str to Region or to the rig's region entries
        Regions by FDP id.
    frame : dict
        The rig's face frame (``"origin"``, ``"x"``, ``"y"``, ``"z"``).
    es0 : float
        Eye separation, mesh units (frames the face).
    path : path
        PNG to write (atomically).
    size : int
        Height of the picture, pixels (the width is twice that: two views).
    """
    face = FaceFrame.from_dict(frame)
    colours = region_colours(len(mesh.vertices), regions)
    x, y, z = face.axes
    used = mesh.vertices[mesh.used]
    points = used[head_mask(used, face, es0)]
    images = []
    with Renderer(mesh, size, size, vertex_colors=colours) as renderer:
        for direction in (-z, -(np.cos(0.7) * z + np.sin(0.7) * x)):
            camera = framing_camera(points, direction, y, size, size, margin=1.1)
            images.append(renderer.draw(None, camera))
    ok, png = cv2.imencode(".png", cv2.cvtColor(np.concatenate(images, axis=1), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    written = write_atomic(path, png.tobytes())
    logger.info("region picture written to %s", written)
    return written
