"""The OBJ reader (``v``/``vt``/``vc``/``f``, groups, MTL diffuse maps), parsed here.

trimesh renumbers or truncates an OBJ's vertices (see :mod:`autofdp.io.mesh`); parsing the
file ourselves keeps vertex ``i`` the i-th ``v`` line and makes the seam-split render mesh exact.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from autofdp.errors import MeshError
from autofdp.io.atlas import atlas_uv, texture_atlas
from autofdp.io.formats import RawGeometry, find_beside, group_filter, printable
from autofdp.io.texture import open_image

logger = logging.getLogger(__name__)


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


def read_obj(data: bytes, path: Path, groups: Sequence[str] | None) -> RawGeometry:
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
    named = mtl_diffuse_maps(path, scan.mtllibs) if scan.mtllibs else {}
    maps = _used_maps(scan, face_material, named)
    files = sorted(set(maps.values()))
    if len(files) > 1 and uv_table is not None and corner_uv is not None:
        # Several textured materials (a head, a body, the eyes in their own images): one atlas.
        images = [open_image(file, path, explicit=False) for file in files]
        if all(im is not None for im in images):
            atlas, spans = texture_atlas(images)
            tile_of = np.full(len(scan.materials), -1, np.int64)
            for material, file in maps.items():
                tile_of[material] = files.index(file)
            uv_table, corner_uv = atlas_uv(uv_table, corner_uv, tile_of[face_material], spans)
            image = atlas
            logger.info("%s: %d texture images drawn from one atlas", path, len(files))
        else:
            image = _obj_material_image(path, scan, face_material, named)
    else:
        image = _obj_material_image(path, scan, face_material, named)
    colors = None
    if scan.v_color_lines == len(vertices):
        colors = _obj_vertex_colors(scan.v_colors)
    return RawGeometry(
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
            f"{path}:{lines[bad // width]}: non-numeric coordinate {printable(tokens[bad])}; "
            "the file is corrupt"
        ) from None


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
    keep_group = np.array([group_filter(groups)(name) for name in scan.groups], dtype=bool)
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


def _used_maps(scan: _ObjText, face_material: np.ndarray, maps: dict[str, Path]
               ) -> dict[int, Path]:
    """Material index -> its diffuse map (``maps``: :func:`mtl_diffuse_maps`), for the
    materials some kept face uses."""
    used = np.bincount(face_material, minlength=len(scan.materials))
    return {i: maps[name] for i, name in enumerate(scan.materials) if name in maps and used[i]}


def _obj_material_image(
    path: Path, scan: _ObjText, face_material: np.ndarray, maps: dict[str, Path]
) -> Image.Image | None:
    """Diffuse map (``map_Kd``) of the material used by most faces that has one (``maps``:
    :func:`mtl_diffuse_maps`)."""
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
    return open_image(maps[textured[0][1]], path, explicit=False)


def mtl_diffuse_maps(path: Path, mtllibs: list[str], *, warn: bool = True) -> dict[str, Path]:
    """Material name -> existing ``map_Kd`` image file, from the OBJ's MTL libraries.

    ``warn``: log a library or a texture that is not there (the list of a load's input files,
    which an output may not overwrite, looks them up quietly).
    """
    maps: dict[str, Path] = {}
    for lib in mtllibs:
        mtl = find_beside(path.parent, lib)
        if mtl is None:
            if warn:
                logger.warning("%s: material library %r not found beside the file", path, lib)
            continue
        material = ""
        for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[0] == "newmtl":
                material = " ".join(parts[1:])
            elif len(parts) >= 2 and parts[0].lower() == "map_kd":
                image = find_beside(mtl.parent, _strip_map_options(parts[1:]))
                if image is None:
                    if warn:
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
