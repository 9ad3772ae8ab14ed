"""Frame sequences on disk: one OBJ per frame (for other tools), and the frame file names.

A sequence goes to a staging folder beside the destination and is moved in only when every file
is complete, so an error leaves the destination as it was (see :func:`staged_dir`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from autofdp.io.output import staged_dir

logger = logging.getLogger(__name__)

#: Significant digits of OBJ coordinates: float32 positions carry about 7.
DIGITS = 7


def frame_name(stem: str, index: int, count: int, suffix: str) -> str:
    """``stem_00042.suffix``, zero-padded to at least 5 digits so names sort in frame order."""
    width = max(5, len(str(max(count - 1, 0))))
    return f"{stem}_{index:0{width}d}{suffix}"


def obj_topology(mesh) -> tuple[str, str]:
    """The constant part of every frame's OBJ: ``vt`` lines and ``f`` lines.

    UVs are written when the mesh has them and its render faces are the file faces split at
    seams (render face i = file face i); faces then read ``f v/vt``. Otherwise ``f v``.

    Parameters
    ----------
    mesh : FaceMesh

    Returns
    -------
    uv_text, face_text : str
    """
    faces = np.asarray(mesh.faces, np.int64) + 1
    uv = getattr(mesh, "uv", None)
    render_faces = np.asarray(mesh.render_mesh.faces, np.int64)
    to_file = np.asarray(mesh.render_to_file, np.int64)
    if (
        uv is not None
        and render_faces.shape == faces.shape
        and np.array_equal(to_file[render_faces] + 1, faces)
    ):
        uv_text = ("vt %.7g %.7g\n" * len(uv)) % tuple(np.asarray(uv, float).ravel())
        corners = np.stack([faces, render_faces + 1], axis=2).reshape(len(faces), 6)
        face_text = ("f %d/%d %d/%d %d/%d\n" * len(faces)) % tuple(corners.ravel())
        return uv_text, face_text
    return "", ("f %d %d %d\n" * len(faces)) % tuple(faces.ravel())


def format_obj(positions: np.ndarray, uv_text: str, face_text: str, comment: str = "") -> str:
    """One frame as OBJ text.

    Parameters
    ----------
    positions : (n, 3) float
        File-order positions, mesh units (vertex i is the i-th ``v`` line, as in the input).
    uv_text, face_text : str
        From :func:`obj_topology`.
    comment : str
        A header comment line.
    """
    head = f"# {comment}\n" if comment else ""
    pattern = f"v %.{DIGITS}g %.{DIGITS}g %.{DIGITS}g\n"
    coords = tuple(np.asarray(positions, np.float64).ravel().tolist())
    return head + (pattern * len(positions)) % coords + uv_text + face_text


def write_obj_sequence(
    folder: str | os.PathLike[str],
    mesh,
    frames: Iterable[np.ndarray],
    count: int,
    *,
    stem: str = "frame",
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Write one OBJ per frame: file-order positions with the file's faces (and UVs).

    Parameters
    ----------
    folder : path
        Destination folder (created if missing).
    mesh : FaceMesh
        Supplies faces and UVs.
    frames : iterable of (n, 3) float32
        Positions per frame.
    count : int
        Number of frames (for zero padding).
    stem : str
        File name prefix.
    progress : callable, optional
        Called with the number of files written.

    Returns
    -------
    list of Path
        Final paths, in frame order.
    """
    uv_text, face_text = obj_topology(mesh)
    names = []
    with staged_dir(folder) as stage:
        for k, positions in enumerate(frames):
            name = frame_name(stem, k, count, ".obj")
            text = format_obj(positions, uv_text, face_text, f"autofdp frame {k}")
            (stage / name).write_text(text, encoding="utf-8")
            names.append(name)
            if progress is not None:
                progress(k + 1)
    logger.info("wrote %d OBJ frames to %s", len(names), folder)
    return [Path(folder) / name for name in names]
