"""The formats :func:`autofdp.io.mesh.load_mesh` reads, and what every reader hands it.

A reader (:mod:`autofdp.io.obj`, :mod:`autofdp.io.trimesh_reader`) returns a
:class:`RawGeometry`: file-order vertices, kept faces, per-corner UV ids, the material's image;
OBJ group (glTF node) selection is shared (:func:`group_filter`).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

#: Extensions :func:`load_mesh` reads, mapped to trimesh file types.
SUPPORTED_EXTENSIONS: dict[str, str] = {
    ".obj": "obj",
    ".ply": "ply",
    ".stl": "stl",
    ".off": "off",
    ".glb": "glb",
    ".gltf": "gltf",
}


#: OBJ groups dropped when ``groups=None``: MakeHuman's skeleton marker cubes, and its
#: fitting proxies for hair and clothes, which enclose the head and body like a shell (its
#: "helper-hair" hides the ears and forehead). The body's own eyes, teeth and tongue stay.
DEFAULT_EXCLUDED_GROUPS: tuple[str, ...] = (
    "joint-*",
    "helper-hair",
    "helper-skirt",
    "helper-tights",
    "helper-genital",
)


#: Group selection for a MakeHuman face: the body with eyes, teeth and tongue, no hair/clothes.
MAKEHUMAN_FACE_GROUPS: tuple[str, ...] = (
    "body",
    "helper-l-eye",
    "helper-r-eye",
    "helper-upper-teeth",
    "helper-lower-teeth",
    "helper-tongue",
)


@dataclass
class RawGeometry:
    """What a format reader hands to the common part of :func:`load_mesh`.

    ``corner_uv`` indexes ``uv_table`` per face corner (``-1``: no UV); it is what splits the
    render mesh at seams.
    """

    vertices: np.ndarray  # (n, 3) float64, file order
    faces: np.ndarray  # (m, 3) int64, kept faces only
    corner_uv: np.ndarray | None = None  # (m, 3) int64 into uv_table
    uv_table: np.ndarray | None = None  # (t, 2) float64, as the format defines v
    material_image: Image.Image | None = None
    vertex_colors: np.ndarray | None = None  # (n, 4) uint8
    group_names: tuple[str, ...] = ()
    face_group: np.ndarray | None = None  # (m,) int64
    gltf: bool = False
    notes: list[str] = field(default_factory=list)


def first_line(exc: BaseException) -> str:
    """First line of an exception's message, at most 120 characters."""
    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    return printable(text.splitlines()[0], limit=100)[1:-1]


def group_filter(groups: Sequence[str] | None):
    """Predicate on a group name: kept by the patterns, or not excluded by default."""
    if groups is None:
        return lambda name: (
            not any(fnmatch.fnmatchcase(name, pattern) for pattern in DEFAULT_EXCLUDED_GROUPS)
        )
    patterns = [groups] if isinstance(groups, str) else list(groups)
    return lambda name: any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns)


def printable(text: str, limit: int = 20) -> str:
    """``text`` quoted for a one-line message: shortened, non-printable characters as ``?``."""
    short = text if len(text) <= limit else text[:limit] + "..."
    return repr("".join(c if c.isprintable() else "?" for c in short))


def find_beside(folder: Path, reference: str) -> Path | None:
    """A file named in a material, relative to ``folder``; falls back to its base name."""
    reference = reference.strip().strip('"').replace("\\", "/")
    for candidate in (folder / reference, folder / Path(reference).name):
        if candidate.is_file():
            return candidate
    return None
