"""Mesh loading: any OBJ/PLY/STL/OFF/GLB/GLTF file -> a :class:`FaceMesh` with file-order ids.

Vertex ids are the file's own (see ``docs/design.md``): vertex ``i`` is the i-th ``v`` line of
an OBJ, the i-th vertex of a PLY/OFF, the i-th vertex of the glTF primitives concatenated in
scene order, and for STL (which has no shared vertices) the i-th distinct position in order of
first appearance. Rigs store these ids, so they must not depend on how a library splits or
reorders vertices.

OBJ files are parsed here rather than by trimesh: trimesh 5.2 either splits an OBJ into one
geometry per material whose vertex arrays are truncated copies of the file's
(``maintain_order=True``), or renumbers vertices at UV seams, or silently drops the UVs of a
grouped file (MakeHuman). Parsing ``v``/``vt``/``f`` ourselves makes the seam-split render mesh
and its ``render_to_file`` map exact by construction, also when distinct ``v`` lines share a
position. All other formats are read by trimesh with ``process=False`` (no merging, no
reordering).

OBJ groups: by default faces of groups/objects named ``joint-*`` are dropped (MakeHuman's 125
skeleton marker cubes are not surface). Their vertices keep their ids; they are simply not
referenced by any face (``FaceMesh.used`` is False for them).

UV convention: ``FaceMesh.uv`` and the render mesh's UVs follow the OBJ convention, image row =
``(1 - v) * H``. trimesh converts glTF UVs to that convention; a glTF whose texture is not
embedded but found beside the file (or given explicitly) is assumed to have been authored for an
OBJ-style sampler (three.js ``TextureLoader`` default ``flipY=true``, as for the three.js Lee
Perry-Smith head), so its v is flipped back; ``flip_v`` overrides.
"""

from __future__ import annotations

import hashlib
import json
import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import trimesh
from PIL import Image

from autofdp.errors import MeshError
from autofdp.io.formats import (
    DEFAULT_EXCLUDED_GROUPS,
    MAKEHUMAN_FACE_GROUPS,
    SUPPORTED_EXTENSIONS,
    RawGeometry,
    find_beside,
    first_line,
)
from autofdp.io.obj import mtl_diffuse_maps, read_obj
from autofdp.io.orientation import axis_orientations, orientation_matrix
from autofdp.io.surface import (
    MAX_COLLAPSED_FRACTION,
    SOUP_CORNER_FRACTION,
    SOUP_WELD_TOLERANCE,
    SurfaceCheck,
    bounding_diagonal,
    check_surface,
)
from autofdp.io.texture import oriented_uv, resolve_texture, texture_beside
from autofdp.io.trimesh_reader import read_with_trimesh

logger = logging.getLogger(__name__)

#: Re-exported: the names other modules import from here.
__all__ = [
    "DEFAULT_EXCLUDED_GROUPS",
    "MAKEHUMAN_FACE_GROUPS",
    "MAX_COLLAPSED_FRACTION",
    "SOUP_CORNER_FRACTION",
    "SOUP_WELD_TOLERANCE",
    "SUPPORTED_EXTENSIONS",
    "FaceMesh",
    "SurfaceCheck",
    "axis_orientations",
    "bounding_diagonal",
    "check_surface",
    "input_files",
    "load_mesh",
    "orientation_matrix",
    "sha256_file",
]


@dataclass
class FaceMesh:
    """A loaded mesh: file-order geometry plus a seam-split mesh for rendering.

    Attributes
    ----------
    path : Path
        The user's file (never modified).
    sha256 : str
        Hex digest of the file's bytes.
    vertices : np.ndarray
        ``(n, 3) float64``, mesh units, FILE ORDER (all n file vertices, used or not).
    faces : np.ndarray
        ``(m, 3) int64`` into ``vertices``; polygons triangulated (quad ``abcd`` -> ``abc``,
        ``cda``; n-gons as fans), the triangles of one polygon consecutive, in file order.
    render_mesh : trimesh.Trimesh
        The faces split at UV seams, with ``TextureVisuals`` (uv + image) when a texture was
        found, vertex normals taken from the unsplit file mesh (no shading crease at seams).
    render_to_file : np.ndarray
        ``(k,) int64``: render vertex ``j`` is file vertex ``render_to_file[j]``.
    texture : np.ndarray or None
        ``(h, w, 3) uint8`` RGB.
    uv : np.ndarray or None
        ``(k, 2) float64`` per render vertex, OBJ convention (image row = ``(1 - v) * h``).
    name : str
        File name without directory.
    group_names : tuple of str
        OBJ group/object names (glTF node names) indexed by ``face_group``.
    face_group : np.ndarray or None
        ``(m,) int64`` group of each face, or None.
    texture_source : str
        Where the texture came from: ``"explicit"``, ``"material"``, ``"beside"`` or ``""``.
    """

    path: Path
    sha256: str
    vertices: np.ndarray
    faces: np.ndarray
    render_mesh: trimesh.Trimesh
    render_to_file: np.ndarray
    texture: np.ndarray | None
    uv: np.ndarray | None = None
    name: str = ""
    group_names: tuple[str, ...] = ()
    face_group: np.ndarray | None = None
    texture_source: str = ""

    @property
    def used(self) -> np.ndarray:
        """``(n,) bool``: vertices referenced by at least one face."""
        mask = np.zeros(len(self.vertices), dtype=bool)
        mask[self.faces.ravel()] = True
        return mask

    @property
    def surface(self) -> SurfaceCheck:
        """The connected surface labelling works on (:func:`check_surface`), computed once."""
        # kept with the arrays it was made from: a copy given new vertices or faces (as the
        # tests' subdivided and decimated copies are) checks its own
        vertices, faces, cached = self.__dict__.get("_surface", (None, None, None))
        if vertices is not self.vertices or faces is not self.faces:
            cached = check_surface(self.vertices, self.faces, name=str(self.path))
            self.__dict__["_surface"] = (self.vertices, self.faces, cached)
        return cached


def load_mesh(
    path: str | Path,
    *,
    texture: str | Path | None = None,
    groups: Sequence[str] | None = None,
    flip_v: bool | None = None,
) -> FaceMesh:
    """Load a mesh file with file-order vertex ids, its UVs and texture.

    Parameters
    ----------
    path : str or Path
        An ``.obj`` (with its MTL), ``.ply``, ``.stl``, ``.off``, ``.glb`` or ``.gltf`` file.
    texture : str or Path, optional
        Texture image to use instead of the material's or one found beside the file.
    groups : sequence of str, optional
        OBJ group/object (glTF node) names whose faces are kept, as ``fnmatch`` patterns
        (``["*"]`` keeps everything). None keeps all but OBJ groups named ``joint-*``.
        Vertex ids are file order whatever is dropped.
    flip_v : bool, optional
        Flip the texture v coordinate (``v -> 1 - v``). None decides per format: only a glTF
        whose texture is not embedded is flipped (see the module notes).

    Returns
    -------
    FaceMesh

    Raises
    ------
    MeshError
        Missing, empty, unsupported, corrupt, face-less, non-finite or degenerate input.
    """
    path = _check_path(path)
    data = _read_bytes(path)
    try:
        mesh = _load_bytes(path, data, texture, groups, flip_v)
    except MeshError:
        raise
    except Exception as exc:
        # safety net: whatever a corrupt file makes numpy/trimesh/PIL raise is a MeshError
        logger.debug("unexpected error reading %s", path, exc_info=True)
        raise MeshError(
            f"{path}: cannot be read ({type(exc).__name__}: {first_line(exc)}); the file is "
            "corrupt or uses an unsupported variant of the format"
        ) from exc
    logger.info(
        "loaded %s: %d vertices (%d used), %d triangles, %d render vertices, texture %s",
        path,
        len(mesh.vertices),
        int(mesh.used.sum()),
        len(mesh.faces),
        len(mesh.render_to_file),
        "none"
        if mesh.texture is None
        else f"{mesh.texture.shape[1]}x{mesh.texture.shape[0]} ({mesh.texture_source})",
    )
    return mesh


def _read_bytes(path: Path) -> bytes:
    """The file's bytes (read once: parsed and hashed from the same bytes); never empty."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MeshError(f"{path}: cannot be read ({exc.strerror}); check its permissions") from exc
    if not data.strip():
        raise MeshError(f"{path}: the file is empty ({len(data)} bytes); export the mesh again")
    return data


def _load_bytes(
    path: Path,
    data: bytes,
    texture: str | Path | None,
    groups: Sequence[str] | None,
    flip_v: bool | None,
) -> FaceMesh:
    """Parse, validate, find the texture and assemble."""
    kind = SUPPORTED_EXTENSIONS[path.suffix.lower()]
    if kind == "obj":
        geom = read_obj(data, path, groups)
    else:
        geom = read_with_trimesh(data, path, kind, groups)
    _validate(geom.vertices, geom.faces, path)
    image, source = resolve_texture(path, texture, geom)
    uv_table = oriented_uv(geom, source, flip_v, path)
    return _assemble(path, data, geom, image, source, uv_table)


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB chunks.

    Parameters
    ----------
    path : str or Path
        Any readable file.

    Returns
    -------
    str
        64 lowercase hex digits.
    """
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _check_path(path: str | Path) -> Path:
    """Resolve ``path`` and reject what cannot be a mesh file, before reading anything."""
    path = Path(path).expanduser()
    if not path.exists():
        raise MeshError(f"{path}: mesh file not found; check the path")
    if path.is_dir():
        raise MeshError(f"{path}: is a directory; give the mesh file inside it")
    if path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        supported = ", ".join(SUPPORTED_EXTENSIONS)
        raise MeshError(
            f"{path}: unsupported mesh format {path.suffix or '(no extension)'!r}; "
            f"supported: {supported} (convert the file, e.g. with Blender)"
        )
    return path


def _validate(vertices: np.ndarray, faces: np.ndarray, path: Path) -> None:
    """Reject geometry the pipeline cannot use, with a one-line reason."""
    if len(vertices) == 0:
        raise MeshError(f"{path}: has no vertices; the file is empty or corrupt")
    if len(faces) == 0:
        raise MeshError(
            f"{path}: has {len(vertices)} vertices but no faces (a point cloud); autofdp needs "
            "a surface mesh, export it with its faces"
        )
    bad_rows = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if len(bad_rows):
        raise MeshError(
            f"{path}: {len(bad_rows)} of {len(vertices)} vertices have NaN or infinite "
            f"coordinates (first: vertex {bad_rows[0]}); repair or re-export the mesh"
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(
            f"{path}: faces refer to vertex {int(faces.max())} but there are {len(vertices)} "
            "vertices; the file is truncated or corrupt"
        )
    used = vertices[np.unique(faces)]
    if bounding_diagonal(used) == 0.0:
        raise MeshError(
            f"{path}: all {len(used)} vertices of its faces are at the same point (zero extent); "
            "the mesh is degenerate"
        )
    corners = vertices[faces]
    area = np.linalg.norm(
        np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
    )
    if not (area > 0).any():
        raise MeshError(
            f"{path}: all {len(faces)} faces have zero area (the vertices lie on a line); the mesh "
            "is degenerate"
        )


def _assemble(
    path: Path,
    data: bytes,
    geom: RawGeometry,
    texture: np.ndarray | None,
    source: str,
    uv_table: np.ndarray | None,
) -> FaceMesh:
    """Build the seam-split render mesh and the :class:`FaceMesh`."""
    render_to_file, render_faces, render_uv = _split_corners(geom.faces, geom.corner_uv, uv_table)
    file_mesh = trimesh.Trimesh(geom.vertices, geom.faces, process=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zero-area faces give 0/0 normals, left as zero
        normals = np.asarray(file_mesh.vertex_normals)[render_to_file]
    visual = None
    if texture is not None and render_uv is not None:
        image = Image.fromarray(texture)
        visual = trimesh.visual.TextureVisuals(
            uv=render_uv, image=image, material=trimesh.visual.material.SimpleMaterial(image=image)
        )
    elif geom.vertex_colors is not None:
        visual = trimesh.visual.ColorVisuals(vertex_colors=geom.vertex_colors[render_to_file])
    render_mesh = trimesh.Trimesh(
        vertices=geom.vertices[render_to_file],
        faces=render_faces,
        vertex_normals=normals,
        visual=visual,
        process=False,
    )
    return FaceMesh(
        path=path,
        sha256=hashlib.sha256(data).hexdigest(),
        vertices=geom.vertices,
        faces=geom.faces,
        render_mesh=render_mesh,
        render_to_file=render_to_file,
        texture=texture,
        uv=render_uv,
        name=path.name,
        group_names=geom.group_names,
        face_group=geom.face_group,
        texture_source=source,
    )


def _split_corners(
    faces: np.ndarray, corner_uv: np.ndarray | None, uv_table: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """One render vertex per distinct (file vertex, UV id) corner pair.

    Returns
    -------
    render_to_file : np.ndarray
        ``(k,) int64``, non-decreasing (render vertices sorted by file id, then UV id).
    render_faces : np.ndarray
        ``(m, 3) int64`` into the render vertices, same order as ``faces``.
    uv : np.ndarray or None
        ``(k, 2) float64``; corners without a UV get ``(0, 0)``.
    """
    if corner_uv is None or uv_table is None:
        used, inverse = np.unique(faces, return_inverse=True)
        return used.astype(np.int64), inverse.reshape(faces.shape).astype(np.int64), None
    stride = len(uv_table) + 1  # +1: UV id -1 (no UV) becomes 0
    keys = faces.astype(np.int64) * stride + (corner_uv + 1)
    unique, inverse = np.unique(keys, return_inverse=True)
    render_to_file = unique // stride
    uv_id = unique % stride - 1
    uv = np.where((uv_id >= 0)[:, None], uv_table[np.maximum(uv_id, 0)], 0.0)
    return render_to_file, inverse.reshape(faces.shape).astype(np.int64), uv


def input_files(path: str | Path, texture: str | Path | None = None) -> list[Path]:
    """Every file :func:`load_mesh` may read for ``path``: outputs must never replace one.

    The mesh file, ``texture``, an OBJ's material libraries and every image they name, a glTF's
    external buffers and images, and the image :func:`load_mesh` would take from beside the
    file. Files that do not exist are left out; nothing is parsed beyond what names files.

    Parameters
    ----------
    path : str or Path
        The mesh file.
    texture : str or Path, optional
        An explicit texture (``--texture``).

    Returns
    -------
    list of Path
    """
    path = Path(path)
    files = [path] + ([Path(texture).expanduser()] if texture is not None else [])
    if not path.is_file():
        return files
    suffix = path.suffix.lower()
    try:
        if suffix == ".obj":
            with open(path, "rb") as handle:
                libs = [line[6:].decode("utf-8", "replace").strip() for line in handle
                        if line.startswith(b"mtllib")]
            files += [m for lib in libs if (m := find_beside(path.parent, lib)) is not None]
            files += list(mtl_diffuse_maps(path, libs, warn=False).values())
        elif suffix == ".gltf":
            document = json.loads(path.read_text(encoding="utf-8", errors="replace"))
            for entry in document.get("buffers", []) + document.get("images", []):
                uri = entry.get("uri", "") if isinstance(entry, dict) else ""
                if uri and not uri.startswith("data:"):
                    files.append(path.parent / unquote(uri))
    except (OSError, ValueError, AttributeError, TypeError):
        pass  # a file load_mesh will refuse with its own message
    beside = texture_beside(path)
    if beside is not None:
        files.append(beside)
    return [f for f in files if f.is_file()]
