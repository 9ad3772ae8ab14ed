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

import fnmatch
import hashlib
import io
import itertools
import json
import logging
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import trimesh
from PIL import Image

from autofdp.errors import MeshError

logger = logging.getLogger(__name__)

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

#: Welding a triangle soup: corners closer than this fraction of the bounding-box diagonal are
#: one point. Exporters write one vertex's copies from the same number, so they are usually
#: identical; this allows for float32 rounding of a mesh placed up to ~100 of its sizes from
#: the origin (2**-24 relative to the coordinates) and for 6-decimal printing of a mesh about
#: 0.1 unit across, while staying 100 times below the edges of a 1M-triangle head (about 1/1000
#: of its diagonal). A weld that still collapses triangles is refused (see :func:`check_surface`).
SOUP_WELD_TOLERANCE = 1e-5

#: A mesh is a triangle soup when more than this fraction of its face corners are vertices that
#: no other face uses (1.0 in a soup; a few percent at the open border of a shared mesh).
SOUP_CORNER_FRACTION = 0.5

#: A weld that collapses more than this fraction of the triangles is refused (the tolerance is
#: coarser than the mesh's edges, so the positions are not a soup of one surface).
MAX_COLLAPSED_FRACTION = 0.01

_IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")
_TEXTURE_NAME_PATTERNS = ("color", "*diffuse*", "*albedo*", "*col*")
_AXES = {"x": 0, "y": 1, "z": 2}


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


@dataclass
class SurfaceCheck:
    """What :func:`check_surface` found and repaired; falsy (with ``problem``) when refused.

    Attributes
    ----------
    rep : (n,) int64
        File vertex -> the file vertex standing for its position: the smallest file id among the
        corners welded with it; ``rep[i] == i`` when nothing was welded. Every file vertex with
        one ``rep`` is one point of the surface, and moves as one.
    faces : (m', 3) int64
        The surface's triangles in ``rep`` ids (file ids): the file's triangles welded, without
        duplicates (the same three vertices in any order; the first in the file is kept) and
        without triangles the weld collapsed.
    kept : (m',) int64
        Index of each of ``faces`` in the file's triangles.
    welded : int
        File vertices merged into another one (0: not a soup).
    dropped : int
        Duplicate triangles dropped.
    notes : list of str
        One line per repair, for the rig's ``labelling.notes``.
    problem : str
        Why the mesh cannot be repaired ("" when it can).
    file_faces : int
        The file's triangle count.
    """

    rep: np.ndarray
    faces: np.ndarray
    kept: np.ndarray
    file_faces: int = 0
    welded: int = 0
    dropped: int = 0
    notes: list[str] = field(default_factory=list)
    problem: str = ""

    def __bool__(self) -> bool:
        return not self.problem

    @property
    def changed(self) -> bool:
        """True when the surface differs from the file's triangles."""
        return bool(self.welded or len(self.kept) != self.file_faces)


def check_surface(vertices: np.ndarray, faces: np.ndarray, *, name: str = "mesh") -> SurfaceCheck:
    """Weld a triangle soup and drop duplicate triangles, keeping file vertex ids.

    A triangle soup (every triangle its own three vertices, as STL exports and some OBJ
    exporters write) has no connected surface: regions would stop at each triangle's edges
    and an animation would tear it apart. When more than :data:`SOUP_CORNER_FRACTION` of the
    corners belong to one triangle only, corners within :data:`SOUP_WELD_TOLERANCE` of the
    bounding-box diagonal are welded (pairs from a k-d tree, joined by connected components, so
    no grid cell splits a pair). Duplicate triangles (same three vertices, any order) are dropped
    from every mesh. The file's vertices are not renumbered: ``rep`` names, for each file
    vertex, the file vertex standing for its position.

    Parameters
    ----------
    vertices : (n, 3) float
        File-order vertices, mesh units.
    faces : (m, 3) int
        File triangles.
    name : str
        The mesh's name for messages.

    Returns
    -------
    SurfaceCheck
        Falsy, with ``problem``, when the mesh is a soup that no weld joins into a surface
        (its corners do not meet) or that the weld would collapse.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n = len(vertices)
    rep = np.arange(n, dtype=np.int64)
    if (vertices.ndim != 2 or faces.ndim != 2 or faces.shape[1] != 3
            or (faces.size and (faces.min() < 0 or faces.max() >= n))
            or not np.isfinite(vertices).all()):
        # not a triangle mesh: left to the caller's validator, which says what it got
        return SurfaceCheck(rep, faces, np.arange(len(faces)), len(faces))
    notes: list[str] = []
    uses = np.bincount(faces.ravel(), minlength=n)
    single = float(np.mean(uses[faces.ravel()] == 1)) if faces.size else 0.0
    welded = 0
    collapsed = np.zeros(len(faces), bool)
    if single > SOUP_CORNER_FRACTION:
        import scipy.sparse
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        used = np.unique(faces)
        tolerance = SOUP_WELD_TOLERANCE * bounding_diagonal(vertices[used])
        pairs = cKDTree(vertices[used]).query_pairs(tolerance, output_type="ndarray")
        graph = scipy.sparse.coo_matrix(
            (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(used), len(used))
        )
        _, group = connected_components(graph, directed=False)
        smallest = np.full(group.max() + 1, n, dtype=np.int64)
        np.minimum.at(smallest, group, used)
        rep[used] = smallest[group]
        welded = int(len(used) - len(smallest))
        wf = rep[faces]
        before = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (
            faces[:, 2] != faces[:, 0])
        after = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 2] != wf[:, 0])
        collapsed = before & ~after
        still = np.bincount(wf.ravel(), minlength=n)
        single_after = float(np.mean(still[wf.ravel()] == 1))
        if single_after > SOUP_CORNER_FRACTION:
            return SurfaceCheck(rep, faces, np.arange(len(faces)), len(faces), problem=(
                f"{name}: is a triangle soup ({single:.0%} of its corners belong to one "
                f"triangle only) whose corners do not meet within {SOUP_WELD_TOLERANCE:g} of "
                "its size, so it has no connected surface; join the triangles in the exporter "
                "(e.g. Blender's Merge by Distance)"))
        if collapsed.mean() > MAX_COLLAPSED_FRACTION:
            return SurfaceCheck(rep, faces, np.arange(len(faces)), len(faces), problem=(
                f"{name}: welding its triangle soup within {SOUP_WELD_TOLERANCE:g} of its size "
                f"would collapse {int(collapsed.sum())} of {len(faces)} triangles (edges that "
                "short are not a soup of one surface); join the triangles in the exporter"))
        notes.append(
            f"triangle soup: {welded} of {len(used)} vertices welded to others at the same "
            f"position (within {SOUP_WELD_TOLERANCE:g} of the mesh size); each welded vertex's "
            "copies move together")
        if collapsed.any():
            notes.append(f"{int(collapsed.sum())} triangles collapsed by the weld were dropped")
    wf = rep[faces]
    keep = np.flatnonzero(~collapsed)
    _, first = np.unique(np.sort(wf[keep], axis=1), axis=0, return_index=True)
    kept = keep[np.sort(first)]
    dropped = int(len(keep) - len(kept))
    if dropped:
        notes.append(f"{dropped} duplicate triangles (the same three vertices as an earlier "
                     "one) dropped")
    for note in notes:
        logger.debug("%s: %s", name, note)
    return SurfaceCheck(rep, wf[kept], kept, len(faces), welded=welded, dropped=dropped,
                        notes=notes)


@dataclass
class _Geometry:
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


# ----------------------------------------------------------------------------------------------
# public API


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
            f"{path}: cannot be read ({type(exc).__name__}: {_first_line(exc)}); the file is "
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
        geom = _read_obj(data, path, groups)
    else:
        geom = _read_with_trimesh(data, path, kind, groups)
    _validate(geom.vertices, geom.faces, path)
    image, source = _resolve_texture(path, texture, geom)
    uv_table = _oriented_uv(geom, source, flip_v, path)
    return _assemble(path, data, geom, image, source, uv_table)


def _first_line(exc: BaseException) -> str:
    """First line of an exception's message, at most 120 characters."""
    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    return _printable(text.splitlines()[0], limit=100)[1:-1]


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


def bounding_diagonal(vertices: np.ndarray) -> float:
    """Length of the axis-aligned bounding-box diagonal, ignoring non-finite rows.

    Parameters
    ----------
    vertices : np.ndarray
        ``(n, 3)`` float, mesh units.

    Returns
    -------
    float
        Mesh units; 0.0 for no (finite) vertices.
    """
    points = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) == 0:
        return 0.0
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def orientation_matrix(up: str, front: str) -> np.ndarray:
    """Rotation taking a mesh's own up/front axes to the canonical +Y up, +Z front.

    Parameters
    ----------
    up, front : str
        Axis names ``+x -x +y -y +z -z`` (``x``, ``y``, ``z`` mean ``+``), case-insensitive.

    Returns
    -------
    np.ndarray
        ``(3, 3) float64`` proper rotation ``R`` with ``canonical = R @ mesh_point``:
        ``R @ up = +Y``, ``R @ front = +Z``.

    Raises
    ------
    ValueError
        For an unknown axis name or parallel ``up`` and ``front``.
    """
    u = _axis_vector(up)
    f = _axis_vector(front)
    if abs(float(u @ f)) > 0.5:
        raise ValueError(
            f"up {up!r} and front {front!r} are parallel; front must be perpendicular to up "
            "(e.g. --up +y --front +z)"
        )
    # rows of R are the mesh-space directions of canonical x, y, z; x = y cross z keeps det +1
    return np.vstack([np.cross(u, f), u, f])


def axis_orientations() -> np.ndarray:
    """All 24 proper axis-aligned rotations (signed permutations with det +1).

    Returns
    -------
    np.ndarray
        ``(24, 3, 3) float64``, the identity first, then a fixed order.
    """
    rotations = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            matrix = np.zeros((3, 3))
            matrix[[0, 1, 2], perm] = signs
            if np.linalg.det(matrix) > 0:
                rotations.append(matrix)
    # permutations() starts with (0, 1, 2) and product() with (+, +, +): identity comes first
    return np.stack(rotations)


# ----------------------------------------------------------------------------------------------
# path and axis helpers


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


def _axis_vector(name: str) -> np.ndarray:
    """Unit vector ``(3,) float64`` for ``+x``...``-z`` (bare ``x`` means ``+x``)."""
    text = str(name).strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    letter = text.lstrip("+-")
    if letter not in _AXES or len(text) - len(letter) > 1:
        raise ValueError(f"unknown axis {name!r}; use one of +x -x +y -y +z -z")
    vector = np.zeros(3)
    vector[_AXES[letter]] = sign
    return vector


def _group_filter(groups: Sequence[str] | None):
    """Predicate on a group name: kept by the patterns, or not excluded by default."""
    if groups is None:
        return lambda name: (
            not any(fnmatch.fnmatchcase(name, pattern) for pattern in DEFAULT_EXCLUDED_GROUPS)
        )
    patterns = [groups] if isinstance(groups, str) else list(groups)
    return lambda name: any(fnmatch.fnmatchcase(name, pattern) for pattern in patterns)


# ----------------------------------------------------------------------------------------------
# OBJ


@dataclass
class _ObjText:
    """Raw statements of an OBJ, still as strings; see :func:`_scan_obj`."""

    v_tokens: list[str] = field(default_factory=list)  # 3 per v line
    v_lines: list[int] = field(default_factory=list)  # 1-based line number of each v line
    v_colors: list[str] = field(default_factory=list)  # 3 per v line when all have colours
    v_color_lines: int = 0
    vt_tokens: list[str] = field(default_factory=list)  # 2 per vt line
    vt_lines: list[int] = field(default_factory=list)
    f_tokens: list[str] = field(default_factory=list)  # "v/vt/vn" per corner
    f_counts: list[int] = field(default_factory=list)
    f_lines: list[int] = field(default_factory=list)  # 1-based line number of each face
    f_nv: list[int] = field(default_factory=list)  # v lines before the face (negative ids)
    f_nt: list[int] = field(default_factory=list)
    f_group: list[int] = field(default_factory=list)
    f_material: list[int] = field(default_factory=list)
    groups: list[str] = field(default_factory=lambda: [""])
    materials: list[str] = field(default_factory=lambda: [""])
    mtllibs: list[str] = field(default_factory=list)


def _read_obj(data: bytes, path: Path, groups: Sequence[str] | None) -> _Geometry:
    """Parse an OBJ's bytes into file-order geometry with per-corner UV ids."""
    if b"\x00" in data[:4096]:
        raise MeshError(f"{path}: is binary data, not a text OBJ file; the file is corrupt")
    scan = _scan_obj(data.decode("utf-8", errors="replace"), path)
    vertices = _obj_floats(scan.v_tokens, scan.v_lines, 3, path)
    if len(vertices) == 0:
        raise MeshError(f"{path}: has no 'v' vertex lines; the file is not an OBJ or is corrupt")
    uv_table = _obj_floats(scan.vt_tokens, scan.vt_lines, 2, path) if scan.vt_tokens else None
    vi, ti = _obj_corner_indices(
        scan, len(vertices), 0 if uv_table is None else len(uv_table), path
    )
    if uv_table is not None and not (ti >= 0).any():
        uv_table = None  # vt lines that no face uses: no UVs to render with
    keep = _obj_keep_polygons(scan, groups, path)
    corners, polygon = _fan_corners(np.asarray(scan.f_counts, dtype=np.int64))
    corners, polygon = corners[keep[polygon]], polygon[keep[polygon]]
    faces = vi[corners]
    corner_uv = ti[corners] if uv_table is not None else None
    face_group = np.asarray(scan.f_group, dtype=np.int64)[polygon]
    face_material = np.asarray(scan.f_material, dtype=np.int64)[polygon]
    image = _obj_material_image(path, scan, face_material)
    colors = None
    if scan.v_color_lines == len(vertices):
        colors = _obj_vertex_colors(scan.v_colors)
    return _Geometry(
        vertices=vertices,
        faces=faces,
        corner_uv=corner_uv,
        uv_table=uv_table,
        material_image=image,
        vertex_colors=colors,
        group_names=tuple(scan.groups),
        face_group=face_group,
    )


def _scan_obj(text: str, path: Path) -> _ObjText:
    """Collect the tokens of the statements we use, one pass over the lines."""
    # a trailing backslash continues a statement on the next line
    text = text.replace("\\\r\n", " ").replace("\\\n", " ")
    scan = _ObjText()
    group_ids = {"": 0}
    material_ids = {"": 0}
    group = material = 0
    for number, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                raise MeshError(
                    f"{path}:{number}: 'v' line has {len(parts) - 1} coordinates, needs 3; "
                    "the file is truncated or corrupt"
                )
            scan.v_tokens.extend(parts[1:4])
            scan.v_lines.append(number)
            if len(parts) >= 7:  # "v x y z r g b": per-vertex colour extension
                scan.v_colors.extend(parts[4:7])
                scan.v_color_lines += 1
        elif key == "vt":
            # "vt u" (1D) is legal; pad with v = 0 so the table stays (t, 2)
            scan.vt_tokens.extend((parts[1:3] + ["0"])[:2] if len(parts) > 1 else ["0", "0"])
            scan.vt_lines.append(number)
        elif key == "f":
            if len(parts) < 4:
                raise MeshError(
                    f"{path}:{number}: face has {len(parts) - 1} vertices, needs at least 3; "
                    "the file is truncated or corrupt"
                )
            scan.f_tokens.extend(parts[1:])
            scan.f_counts.append(len(parts) - 1)
            scan.f_lines.append(number)
            scan.f_nv.append(len(scan.v_tokens) // 3)
            scan.f_nt.append(len(scan.vt_tokens) // 2)
            scan.f_group.append(group)
            scan.f_material.append(material)
        elif key in ("g", "o"):
            name = " ".join(parts[1:])
            group = group_ids.setdefault(name, len(group_ids))
            if group == len(scan.groups):
                scan.groups.append(name)
        elif key == "usemtl":
            name = " ".join(parts[1:])
            material = material_ids.setdefault(name, len(material_ids))
            if material == len(scan.materials):
                scan.materials.append(name)
        elif key == "mtllib":
            scan.mtllibs.append(line.strip()[len("mtllib") :].strip())
    return scan


def _obj_floats(tokens: list[str], lines: list[int], width: int, path: Path) -> np.ndarray:
    """``(len(lines), width) float64`` from number strings, naming the line of a bad one."""
    try:
        return np.array(tokens, dtype=np.float64).reshape(-1, width)
    except ValueError:
        bad = next(i for i, token in enumerate(tokens) if not _is_float(token))
        raise MeshError(
            f"{path}:{lines[bad // width]}: non-numeric coordinate {_printable(tokens[bad])}; "
            "the file is corrupt"
        ) from None


def _printable(text: str, limit: int = 20) -> str:
    """``text`` quoted for a one-line message: shortened, non-printable characters as ``?``."""
    short = text if len(text) <= limit else text[:limit] + "..."
    return repr("".join(c if c.isprintable() else "?" for c in short))


def _is_float(token: str) -> bool:
    """Whether ``float(token)`` works."""
    try:
        float(token)
    except ValueError:
        return False
    return True


def _obj_corner_indices(
    scan: _ObjText, n_vertices: int, n_uv: int, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """0-based vertex and UV ids ``(corners,) int64`` of every face corner (UV -1 if none)."""
    split = [token.split("/") for token in scan.f_tokens]
    v_text = [parts[0] for parts in split]
    t_text = [parts[1] if len(parts) > 1 and parts[1] else "0" for parts in split]
    counts = np.asarray(scan.f_counts, dtype=np.int64)
    try:
        v_raw = np.array(v_text, dtype=np.int64)
        t_raw = np.array(t_text, dtype=np.int64)
    except ValueError:
        face = _first_bad_face(scan, split)
        raise MeshError(
            f"{path}:{scan.f_lines[face]}: face has a non-integer vertex index; "
            "the file is truncated or corrupt"
        ) from None
    # negative ids count back from the last v/vt line before the face
    vi = _obj_resolve(v_raw, np.repeat(np.asarray(scan.f_nv), counts))
    ti = _obj_resolve(t_raw, np.repeat(np.asarray(scan.f_nt), counts))
    _obj_check_range(vi, v_raw, n_vertices, counts, scan, "vertex", "v", path)
    if n_uv:
        ti[(ti < 0) | (ti >= n_uv)] = -1  # a bad UV id should not cost the geometry
    else:
        ti[:] = -1
    return vi, ti


def _first_bad_face(scan: _ObjText, split: list[list[str]]) -> int:
    """Index of the first face with a corner that is not ``int[/int][/int]``."""
    pattern = re.compile(r"^-?\d+$")
    corner = next(
        i
        for i, parts in enumerate(split)
        if not pattern.match(parts[0])
        or (len(parts) > 1 and parts[1] and not pattern.match(parts[1]))
    )
    return int(np.searchsorted(np.cumsum(scan.f_counts), corner, side="right"))


def _obj_resolve(raw: np.ndarray, defined_before: np.ndarray) -> np.ndarray:
    """OBJ 1-based / negative ids -> 0-based ids; 0 (invalid, or absent UV) -> -1."""
    ids = np.where(raw < 0, defined_before + raw, raw - 1)
    ids[raw == 0] = -1
    return ids


def _obj_check_range(
    ids: np.ndarray,
    raw: np.ndarray,
    count: int,
    counts: np.ndarray,
    scan: _ObjText,
    what: str,
    key: str,
    path: Path,
) -> None:
    """Raise for the first face whose corner refers to a missing ``v`` line."""
    bad = np.flatnonzero((ids < 0) | (ids >= count))
    if len(bad) == 0:
        return
    face = int(np.searchsorted(np.cumsum(counts), bad[0], side="right"))
    raise MeshError(
        f"{path}:{scan.f_lines[face]}: face refers to {what} {int(raw[bad[0]])} but the file has "
        f"{count} '{key}' lines; the file is truncated or corrupt"
    )


def _obj_keep_polygons(scan: _ObjText, groups: Sequence[str] | None, path: Path) -> np.ndarray:
    """``(polygons,) bool``: polygons whose group passes the selection."""
    keep_group = np.array([_group_filter(groups)(name) for name in scan.groups], dtype=bool)
    keep = (
        keep_group[np.asarray(scan.f_group, dtype=np.int64)] if scan.f_group else np.zeros(0, bool)
    )
    if len(keep) and not keep.any():
        names = ", ".join(sorted(set(scan.groups) - {""})[:20])
        raise MeshError(
            f"{path}: no face is left after selecting groups {list(groups or [])}; "
            f"the file's groups are: {names}"
        )
    dropped = sorted({scan.groups[g] for g in np.asarray(scan.f_group)[~keep]})
    if dropped:
        logger.info("%s: dropped the faces of %d groups (%s...)", path, len(dropped), dropped[0])
    return keep


def _fan_corners(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate polygons given their corner counts ``(p,) int64``.

    Triangles come in polygon order, one polygon's consecutively. A quad ``abcd`` gives
    ``abc, cda`` (trimesh's split), a larger polygon the fan ``a, i+1, i+2``.

    Returns
    -------
    corners : np.ndarray
        ``(t, 3) int64`` positions in the flat corner list.
    polygon : np.ndarray
        ``(t,) int64`` polygon of each triangle.
    """
    starts = np.cumsum(counts) - counts
    per_polygon = counts - 2
    polygon = np.repeat(np.arange(len(counts)), per_polygon)
    local = np.arange(len(polygon)) - np.repeat(np.cumsum(per_polygon) - per_polygon, per_polygon)
    base = starts[polygon]
    corners = np.column_stack([base, base + local + 1, base + local + 2])
    second_of_quad = (counts[polygon] == 4) & (local == 1)
    corners[second_of_quad] = corners[second_of_quad][:, [1, 2, 0]]
    return corners, polygon


def _obj_vertex_colors(tokens: list[str]) -> np.ndarray | None:
    """``(n, 4) uint8`` from ``v x y z r g b`` colours (0-1 floats, or 0-255)."""
    try:
        rgb = np.array(tokens, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        return None
    scale = 1.0 if rgb.max(initial=0.0) > 1.0 else 255.0
    rgba = np.full((len(rgb), 4), 255, dtype=np.uint8)
    rgba[:, :3] = np.clip(np.round(rgb * scale), 0, 255).astype(np.uint8)
    return rgba


def _obj_material_image(
    path: Path, scan: _ObjText, face_material: np.ndarray
) -> Image.Image | None:
    """Diffuse map (``map_Kd``) of the material used by most faces that has one."""
    maps = _mtl_diffuse_maps(path, scan.mtllibs)
    if not maps:
        return None
    used = np.bincount(face_material, minlength=len(scan.materials))
    textured = [(used[i], name) for i, name in enumerate(scan.materials) if name in maps]
    if not textured:
        return None
    textured.sort(reverse=True)
    if len({maps[name] for _, name in textured if _ > 0}) > 1:
        logger.warning(
            "%s: several materials have textures; using %s (only one texture is supported)",
            path,
            maps[textured[0][1]].name,
        )
    return _open_image(maps[textured[0][1]], path, explicit=False)


def _mtl_diffuse_maps(path: Path, mtllibs: list[str]) -> dict[str, Path]:
    """Material name -> existing ``map_Kd`` image file, from the OBJ's MTL libraries."""
    maps: dict[str, Path] = {}
    for lib in mtllibs:
        mtl = _find_beside(path.parent, lib)
        if mtl is None:
            logger.warning("%s: material library %r not found beside the file", path, lib)
            continue
        material = ""
        for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[0] == "newmtl":
                material = " ".join(parts[1:])
            elif len(parts) >= 2 and parts[0].lower() == "map_kd":
                image = _find_beside(mtl.parent, _strip_map_options(parts[1:]))
                if image is None:
                    logger.warning(
                        "%s: texture %r named in %s not found", path, parts[-1], mtl.name
                    )
                else:
                    maps.setdefault(material, image)
    return maps


def _strip_map_options(parts: list[str]) -> str:
    """File name of a ``map_Kd [-opt args...] file name`` statement."""
    # options take 1-3 numeric/on-off arguments; the name is what follows the last of them
    index = 0
    while index < len(parts) and parts[index].startswith("-"):
        index += 1
        while index < len(parts) and (_is_float(parts[index]) or parts[index] in ("on", "off")):
            index += 1
    return " ".join(parts[index:]) or parts[-1]


def _find_beside(folder: Path, reference: str) -> Path | None:
    """A file named in a material, relative to ``folder``; falls back to its base name."""
    reference = reference.strip().strip('"').replace("\\", "/")
    for candidate in (folder / reference, folder / Path(reference).name):
        if candidate.is_file():
            return candidate
    return None


# ----------------------------------------------------------------------------------------------
# trimesh formats


def _read_with_trimesh(
    data: bytes, path: Path, kind: str, groups: Sequence[str] | None
) -> _Geometry:
    """Read PLY/STL/OFF/GLB/GLTF through trimesh without reordering, scenes merged."""
    loaded = _trimesh_load(data, path, kind)
    parts = _scene_parts(loaded, path)
    geom = _merge_parts(parts, path, groups)
    if kind == "stl":
        geom = _weld_stl(geom)
    geom.gltf = kind in ("glb", "gltf")
    return geom


def _trimesh_load(data: bytes, path: Path, kind: str):
    """``trimesh.load`` on the bytes already read; any failure becomes a :class:`MeshError`."""
    resolver = trimesh.resolvers.FilePathResolver(str(path))  # .gltf buffers, PLY textures
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy noise from trimesh's texture code
            return trimesh.load(io.BytesIO(data), file_type=kind, resolver=resolver, process=False)
    except Exception as exc:  # trimesh raises anything from ValueError to struct.error
        raise MeshError(
            f"{path}: cannot be read as {kind.upper()} ({_first_line(exc)}); the file is corrupt "
            f"or not a valid {kind.upper()} file"
        ) from exc


def _scene_parts(loaded, path: Path) -> list[tuple[str, trimesh.Trimesh, np.ndarray]]:
    """``(node name, mesh, 4x4 transform)`` of every triangle mesh, in scene order."""
    if isinstance(loaded, trimesh.Trimesh):
        return [("", loaded, np.eye(4))]
    points = 0
    parts = []
    if isinstance(loaded, trimesh.Scene):
        # nodes without geometry (cameras, lights, joints) are not in nodes_geometry
        for node in _nodes_in_file_order(loaded):
            transform, name = loaded.graph[node]
            geometry = loaded.geometry[name]
            if isinstance(geometry, trimesh.Trimesh):
                parts.append((str(node), geometry, np.asarray(transform, dtype=np.float64)))
            elif isinstance(geometry, trimesh.PointCloud):
                points += len(geometry.vertices)
    elif isinstance(loaded, trimesh.PointCloud):
        points = len(loaded.vertices)
    if not parts or all(len(mesh.faces) == 0 for _, mesh, _ in parts):
        if points or any(len(mesh.vertices) for _, mesh, _ in parts):
            count = points + sum(len(mesh.vertices) for _, mesh, _ in parts)
            raise MeshError(
                f"{path}: has {count} points but no faces (a point cloud); autofdp needs a "
                "surface mesh, export it with its faces"
            )
        raise MeshError(f"{path}: contains no mesh geometry; the file is empty or corrupt")
    return parts


def _nodes_in_file_order(scene: trimesh.Scene) -> list[str]:
    """Geometry nodes ordered by their mesh's position in the file, then by node name.

    trimesh's ``graph.nodes_geometry`` order is not the file's (it reverses a two-node GLB),
    but ``scene.geometry`` keeps the glTF ``meshes``/primitives order, which is what vertex ids
    must follow. Instances of one mesh are ordered by name to stay deterministic.
    """
    rank = {name: index for index, name in enumerate(scene.geometry)}
    nodes = list(scene.graph.nodes_geometry)
    return sorted(nodes, key=lambda node: (rank[scene.graph[node][1]], str(node)))


def _merge_parts(
    parts: list[tuple[str, trimesh.Trimesh, np.ndarray]], path: Path, groups: Sequence[str] | None
) -> _Geometry:
    """Concatenate scene meshes (transforms applied) keeping each one's vertex order."""
    keep_name = _group_filter(groups) if groups is not None else (lambda name: True)
    vertices, faces, uvs, colors, face_group, names = [], [], [], [], [], []
    image = None
    offset = 0
    any_uv = any(_mesh_uv(mesh) is not None for _, mesh, _ in parts)
    for index, (name, mesh, transform) in enumerate(parts):
        points = trimesh.transformations.transform_points(
            np.asarray(mesh.vertices, dtype=np.float64), transform
        )
        tri = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
        if np.linalg.det(transform[:3, :3]) < 0:
            tri = tri[:, ::-1]  # a mirroring node flips the winding; keep normals outward
        if not keep_name(name):
            tri = tri[:0]
        vertices.append(points)
        faces.append(tri + offset)
        face_group.append(np.full(len(tri), index, dtype=np.int64))
        names.append(name)
        uv = _mesh_uv(mesh)
        if any_uv:
            uvs.append(uv if uv is not None else np.zeros((len(points), 2)))
        colors.append(_mesh_vertex_colors(mesh, len(points)))
        image = image if image is not None else _mesh_image(mesh)
        offset += len(points)
    faces_all = np.concatenate(faces)
    if len(faces_all) == 0 and groups is not None:
        raise MeshError(
            f"{path}: no face is left after selecting nodes {list(groups or [])}; "
            f"the file's nodes are: {', '.join(names)}"
        )
    uv_table = np.concatenate(uvs) if any_uv else None
    return _Geometry(
        vertices=np.concatenate(vertices),
        faces=faces_all,
        corner_uv=faces_all.copy() if any_uv else None,  # one UV per vertex in these formats
        uv_table=uv_table,
        material_image=image,
        vertex_colors=np.concatenate(colors) if all(c is not None for c in colors) else None,
        group_names=tuple(names),
        face_group=np.concatenate(face_group),
    )


def _mesh_uv(mesh: trimesh.Trimesh) -> np.ndarray | None:
    """``(n, 2) float64`` UVs of a trimesh mesh (trimesh's OBJ-style v), or None."""
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        return None
    return np.asarray(uv, dtype=np.float64)


def _mesh_image(mesh: trimesh.Trimesh) -> Image.Image | None:
    """The embedded base-colour image of a trimesh material, or None."""
    material = getattr(mesh.visual, "material", None)
    for attribute in ("baseColorTexture", "image"):
        image = getattr(material, attribute, None)
        if isinstance(image, Image.Image):
            return image
    return None


def _mesh_vertex_colors(mesh: trimesh.Trimesh, count: int) -> np.ndarray | None:
    """``(n, 4) uint8`` per-vertex colours when the file has them, else None."""
    if getattr(mesh.visual, "kind", None) != "vertex":
        return None
    colors = np.asarray(mesh.visual.vertex_colors, dtype=np.uint8)
    return colors if colors.shape == (count, 4) else None


def _weld_stl(geom: _Geometry) -> _Geometry:
    """Merge identical STL corner positions, numbered in order of first appearance."""
    unique, first, inverse = np.unique(
        geom.vertices, axis=0, return_index=True, return_inverse=True
    )
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    geom.faces = rank[inverse.reshape(-1)][geom.faces]
    geom.vertices = unique[order]
    geom.vertex_colors = None
    geom.corner_uv = geom.uv_table = None  # STL has no UVs
    return geom


# ----------------------------------------------------------------------------------------------
# validation, texture, assembly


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


def _resolve_texture(
    path: Path, explicit: str | Path | None, geom: _Geometry
) -> tuple[np.ndarray | None, str]:
    """Texture ``(h, w, 3) uint8`` and its source: explicit, material, beside the file."""
    if geom.uv_table is None:
        if explicit is not None:
            logger.warning(
                "%s: has no texture coordinates; the texture %s is ignored", path, explicit
            )
        return None, ""
    if explicit is not None:
        return _image_array(
            _open_image(Path(explicit).expanduser(), path, explicit=True)
        ), "explicit"
    if geom.material_image is not None:
        return _image_array(geom.material_image), "material"
    beside = _texture_beside(path)
    if beside is not None:
        image = _open_image(beside, path, explicit=False)
        if image is not None:
            logger.info("%s: using texture %s found beside it", path, beside.name)
            return _image_array(image), "beside"
    return None, ""


def _texture_beside(path: Path) -> Path | None:
    """Same-stem image, else the only image named like a colour map, in the mesh's folder."""
    images = sorted(
        p for p in path.parent.iterdir() if p.is_file() and p.suffix.lower() in _IMAGE_EXTENSIONS
    )
    for image in images:
        if image.stem == path.stem:
            return image
    named = [
        p
        for p in images
        if any(fnmatch.fnmatchcase(p.stem.lower(), pattern) for pattern in _TEXTURE_NAME_PATTERNS)
    ]
    if len(named) == 1:
        return named[0]
    if len(named) > 1:
        logger.warning(
            "%s: several possible textures beside it (%s); pass --texture to choose one",
            path,
            ", ".join(p.name for p in named),
        )
    return None


def _open_image(image_path: Path, mesh_path: Path, *, explicit: bool) -> Image.Image | None:
    """Open an image; a bad explicit texture is an error, a bad discovered one a warning."""
    try:
        image = Image.open(image_path)
        image.load()
        return image
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        if explicit:
            raise MeshError(
                f"{image_path}: texture for {mesh_path.name} cannot be read ({exc}); give a "
                "PNG or JPEG image"
            ) from exc
        logger.warning("%s: texture %s cannot be read (%s); ignored", mesh_path, image_path, exc)
        return None


def _image_array(image: Image.Image) -> np.ndarray:
    """``(h, w, 3) uint8`` RGB of any PIL image (alpha dropped, palette expanded)."""
    return np.array(image.convert("RGB"), dtype=np.uint8)


def _oriented_uv(
    geom: _Geometry, source: str, flip_v: bool | None, path: Path
) -> np.ndarray | None:
    """UV table in the OBJ convention, after the per-format or explicit v flip."""
    if geom.uv_table is None:
        return None
    if flip_v is None:
        # a glTF that embeds its image is self-consistent; one whose image comes from elsewhere
        # was paired with it by an OBJ-style sampler (three.js TextureLoader flipY = true)
        flip_v = geom.gltf and source in ("beside", "explicit")
        if flip_v:
            logger.info(
                "%s: glTF texture is not embedded; reading its UVs in the OBJ convention "
                "(pass flip_v=False if the texture lands upside down)",
                path,
            )
    uv = geom.uv_table.copy()
    if flip_v:
        uv[:, 1] = 1.0 - uv[:, 1]
    return uv


def _assemble(
    path: Path,
    data: bytes,
    geom: _Geometry,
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
            files += [m for lib in libs if (m := _find_beside(path.parent, lib)) is not None]
            files += list(_mtl_diffuse_maps(path, libs).values())
        elif suffix == ".gltf":
            document = json.loads(path.read_text(encoding="utf-8", errors="replace"))
            for entry in document.get("buffers", []) + document.get("images", []):
                uri = entry.get("uri", "") if isinstance(entry, dict) else ""
                if uri and not uri.startswith("data:"):
                    files.append(path.parent / unquote(uri))
    except (OSError, ValueError, AttributeError, TypeError):
        pass  # a file load_mesh will refuse with its own message
    beside = _texture_beside(path)
    if beside is not None:
        files.append(beside)
    return [f for f in files if f.is_file()]
