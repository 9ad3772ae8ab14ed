"""Other looks of an untextured mesh, for a landmark detector that is unsure of the plain one.

A stylized head's features are its shape: deep eye sockets, a mouth slit, the creases around
a snout. The plain labelling look (a lit skin tone, :mod:`autofdp.render.renderer`) shows
them only where the light rakes across them. The looks here colour each vertex by what the
shape says: how open its surroundings are (an ambient-occlusion term: sockets, nostrils and
the mouth go dark) and which way the surface bends (creases dark, ridges light). They are
per-vertex colours (:class:`~autofdp.render.renderer.Renderer`'s ``vertex_colors``), lit as
usual, so the relief stays.

:data:`STYLES` names them; :func:`style_colors` makes one.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from autofdp.geometry.normals import vertex_normals
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import SKIN_RGBA

#: The looks :func:`style_colors` makes, tried in this order by the labeller when the detector
#: is unsure of the plain look: ``"occlusion"`` (skin darkened where the surroundings are
#: closed), ``"occlusion_curvature"`` (and darkened in creases), ``"grey_occlusion"`` (grey,
#: the occlusion to the power 1.5: the strongest contrast).
STYLES = ("occlusion", "occlusion_curvature", "grey_occlusion")

#: Rays per vertex of the occlusion term: 48 gives it steps of 2 % (the look needs no more).
OCCLUSION_RAYS = 48

#: Only surroundings within this fraction of the bounding-box diagonal occlude (the eye
#: socket, not the far side of the head).
OCCLUSION_REACH = 0.25


def ambient_occlusion(vertices: np.ndarray, faces: np.ndarray, rays: int = OCCLUSION_RAYS,
                      seed: int = 0) -> np.ndarray:
    """How open each vertex's surroundings are: ``(n,)`` in [0, 1] (1 = nothing near).

    The share of ``rays`` directions over the vertex's outer hemisphere (a fixed set, the same
    for every vertex, flipped to the normal's side) that leave the surface without meeting it
    within :data:`OCCLUSION_REACH` of the bounding-box diagonal.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    """
    vertices = np.asarray(vertices, float)
    normals = vertex_normals(vertices, faces)
    directions = np.random.default_rng(seed).normal(size=(rays, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    caster = SurfaceCaster(vertices, faces)
    origins = vertices + normals * (1e-4 * diagonal)
    open_share = np.zeros(len(vertices))
    for d in directions:  # one cast of all vertices per direction
        side = np.where((normals @ d)[:, None] < 0, -d, d)
        hits = caster.cast(origins, np.ascontiguousarray(side))
        open_share += ~(hits.hit & (hits.distance < OCCLUSION_REACH * diagonal))
    return open_share / rays


def bending(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Which way the surface bends at each vertex, ``(n,)`` in [-1, 1] (negative = a crease).

    The umbrella Laplacian (neighbours' mean minus the vertex) along the outward normal, in
    mean edge lengths, scaled by two of its standard deviations and clipped: a mean-curvature
    sign with a magnitude that does not depend on the mesh's units.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    n = len(vertices)
    rows = faces[:, [0, 1, 2, 1, 2, 0]].ravel()
    cols = faces[:, [1, 2, 0, 0, 1, 2]].ravel()
    adjacency = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    adjacency.data[:] = 1.0
    degree = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1.0)
    laplacian = (adjacency @ vertices) / degree[:, None] - vertices
    edge = float(np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]], axis=1).mean())
    # The Laplacian points to the surface's concave side: along the outward normal on a crease.
    concave = (laplacian * vertex_normals(vertices, faces)).sum(axis=1) / max(edge, 1e-300)
    scale = 2.0 * max(float(np.std(concave)), 1e-300)
    return np.clip(-concave / scale, -1.0, 1.0)


def style_colors(style: str, vertices: np.ndarray, faces: np.ndarray,
                 occlusion: np.ndarray | None = None) -> np.ndarray:
    """Per-vertex colours ``(n, 3)`` in [0, 1] of one of :data:`STYLES` (file order).

    ``occlusion (n,)``: :func:`ambient_occlusion` of the mesh when already computed (the
    labeller tries every style and the shape's hints on one mesh).

    Raises
    ------
    ValueError
        For a style not in :data:`STYLES`.
    """
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, not {style!r}")
    skin = np.asarray(SKIN_RGBA[:3])
    if occlusion is None:
        occlusion = ambient_occlusion(vertices, faces)
    occlusion = np.asarray(occlusion, float)[:, None]
    if style == "occlusion":
        return skin * (0.25 + 0.75 * occlusion)
    if style == "occlusion_curvature":
        return skin * occlusion * (0.7 + 0.3 * bending(vertices, faces)[:, None])
    return np.repeat(0.15 + 0.85 * occlusion**1.5, 3, axis=1)
