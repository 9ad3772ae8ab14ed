"""One texture from several: a mesh whose materials each have their own image.

Game and avatar characters often keep the head, the body and the eyes in separate images (an OBJ
with several ``map_Kd``). The renderer draws one texture, so the images are set side by side in
one atlas, each scaled to the tallest one's height, and every face corner's UV is moved into its
material's tile: ``u' = (x0 + u w) / W``, ``v' = v`` (OBJ's v, up from the image's bottom, is the
same in every tile of equal height).
"""

from __future__ import annotations

import numpy as np
from PIL import Image


def texture_atlas(images: list[Image.Image]) -> tuple[Image.Image, np.ndarray]:
    """The images side by side, at the tallest one's height, and each one's horizontal span.

    Parameters
    ----------
    images : list of PIL.Image
        One per textured material, any sizes and modes.

    Returns
    -------
    atlas : PIL.Image, RGB
    spans : (k, 2) float64
        Each image's ``(start, width)`` as fractions of the atlas' width.
    """
    height = max(image.height for image in images)
    tiles = [image.convert("RGB").resize(
        (max(1, round(image.width * height / image.height)), height), Image.BILINEAR)
        for image in images]
    widths = np.array([tile.width for tile in tiles], float)
    atlas = Image.new("RGB", (int(widths.sum()), height))
    starts = np.concatenate([[0.0], np.cumsum(widths)[:-1]])
    for tile, x0 in zip(tiles, starts, strict=True):
        atlas.paste(tile, (int(x0), 0))
    return atlas, np.stack([starts, widths], axis=1) / widths.sum()


def atlas_uv(uv_table: np.ndarray, corner_uv: np.ndarray, face_tile: np.ndarray,
             spans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """UVs moved into each face's tile: a new UV table and corner indices into it.

    A UV that faces of two tiles share becomes two rows. UVs are clamped to [0, 1] first (a tile
    cannot repeat inside an atlas).

    Parameters
    ----------
    uv_table : (t, 2) float
        The file's UVs.
    corner_uv : (m, 3) int
        Per face corner, a row of ``uv_table`` (-1: none).
    face_tile : (m,) int
        Each face's tile (-1: an untextured material; its corners keep no UV).
    spans : (k, 2) float
        :func:`texture_atlas`'s spans.

    Returns
    -------
    uv_table : (t', 2) float64
    corner_uv : (m, 3) int64
    """
    corner_uv = np.asarray(corner_uv, np.int64)
    tile = np.broadcast_to(np.asarray(face_tile, np.int64)[:, None], corner_uv.shape)
    valid = (corner_uv >= 0) & (tile >= 0)
    pairs = np.stack([corner_uv[valid], tile[valid]], axis=1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    uv = np.clip(np.asarray(uv_table, float)[unique[:, 0]], 0.0, 1.0)
    start, width = spans[unique[:, 1], 0], spans[unique[:, 1], 1]
    table = np.stack([start + uv[:, 0] * width, uv[:, 1]], axis=1)
    out = np.full(corner_uv.shape, -1, np.int64)
    out[valid] = inverse.ravel()
    return table, out
