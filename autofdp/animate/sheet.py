"""A contact sheet: a grid of rendered frames, each labelled with its frame number and time."""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from autofdp.io.output import write_atomic

logger = logging.getLogger(__name__)

#: Height of the label strip under each tile, pixels.
LABEL_HEIGHT = 18


def choose_frames(count: int, n: int) -> np.ndarray:
    """``n`` frame indices spread evenly over ``count`` frames, first and last included.

    Returns
    -------
    (k,) int64
        Sorted, unique; ``k = min(n, count)``.
    """
    if count <= 0 or n <= 0:
        return np.zeros(0, np.int64)
    return np.unique(np.round(np.linspace(0, count - 1, min(n, count))).astype(np.int64))


def frame_label(frame_number: int, fps: float) -> str:
    """``"#42  1.68 s"``: the file's frame number and its time ``frame_number / fps``."""
    return f"#{frame_number}  {frame_number / fps:.2f} s"


def compose_sheet(
    images: Sequence[np.ndarray], labels: Sequence[str], *, columns: int | None = None,
    scale: float = 0.5,
) -> np.ndarray:
    """Tile images in a grid with a label strip under each.

    Parameters
    ----------
    images : sequence of (h, w, 3) uint8
        Same size.
    labels : sequence of str
        One per image.
    columns : int, optional
        Grid width; default ``ceil(sqrt(k))``.
    scale : float
        Tile size relative to the images.

    Returns
    -------
    (H, W, 3) uint8
        White background, tiles in reading order.
    """
    if not images:
        raise ValueError("compose_sheet needs at least one image")
    if len(labels) != len(images):
        raise ValueError(f"{len(images)} images but {len(labels)} labels")
    columns = columns or int(np.ceil(np.sqrt(len(images))))
    rows = int(np.ceil(len(images) / columns))
    h, w = images[0].shape[:2]
    tw, th = max(1, int(w * scale)), max(1, int(h * scale))
    sheet = Image.new("RGB", (columns * tw, rows * (th + LABEL_HEIGHT)), "white")
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    for k, (image, label) in enumerate(zip(images, labels, strict=True)):
        x, y = (k % columns) * tw, (k // columns) * (th + LABEL_HEIGHT)
        tile = Image.fromarray(np.asarray(image, np.uint8)).resize((tw, th), Image.BILINEAR)
        sheet.paste(tile, (x, y))
        draw.text((x + 4, y + th + 3), label, fill=(0, 0, 0), font=font)
    return np.asarray(sheet)


def write_sheet(path: str | os.PathLike[str], sheet: np.ndarray) -> Path:
    """Write the sheet ``(H, W, 3) uint8`` as PNG, atomically (OutputError if unwritable)."""
    buffer = io.BytesIO()
    Image.fromarray(sheet).save(buffer, format="PNG")
    written = write_atomic(path, buffer.getvalue())
    logger.info("wrote contact sheet %s (%dx%d)", path, sheet.shape[1], sheet.shape[0])
    return written
