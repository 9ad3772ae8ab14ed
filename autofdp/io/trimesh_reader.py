"""PLY, STL, OFF, GLB and glTF, read by trimesh with ``process=False`` (no merging, no reordering).

glTF primitives are concatenated in scene order; STL corners are welded in order of first
appearance (it has no shared vertices).
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from autofdp.errors import MeshError
from autofdp.io.atlas import atlas_uv, texture_atlas
from autofdp.io.formats import RawGeometry, first_line, group_filter


def read_with_trimesh(
    data: bytes, path: Path, kind: str, groups: Sequence[str] | None
) -> RawGeometry:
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
            f"{path}: cannot be read as {kind.upper()} ({first_line(exc)}); the file is corrupt "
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
) -> RawGeometry:
    """Concatenate scene meshes (transforms applied) keeping each one's vertex order."""
    keep_name = group_filter(groups) if groups is not None else (lambda name: True)
    vertices, faces, uvs, colors, face_group, names = [], [], [], [], [], []
    images: list[Image.Image] = []  # the distinct base-colour images, in scene order
    face_image = []  # per part's faces: its image's index, -1 for none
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
        own = _mesh_image(mesh)
        if own is not None and all(own is not seen for seen in images):
            images.append(own)
        at = next((k for k, seen in enumerate(images) if seen is own), -1)
        face_image.append(np.full(len(tri), at, dtype=np.int64))
        offset += len(points)
    faces_all = np.concatenate(faces)
    if len(faces_all) == 0 and groups is not None:
        raise MeshError(
            f"{path}: no face is left after selecting nodes {list(groups or [])}; "
            f"the file's nodes are: {', '.join(names)}"
        )
    uv_table = np.concatenate(uvs) if any_uv else None
    corner_uv = faces_all.copy() if any_uv else None  # one UV per vertex in these formats
    image = images[0] if images else None
    if len(images) > 1 and uv_table is not None:
        # Primitives with images of their own (a head, a body, the eyes): one atlas.
        image, spans = texture_atlas(images)
        uv_table, corner_uv = atlas_uv(uv_table, corner_uv, np.concatenate(face_image), spans)
    return RawGeometry(
        vertices=np.concatenate(vertices),
        faces=faces_all,
        corner_uv=corner_uv,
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


def _weld_stl(geom: RawGeometry) -> RawGeometry:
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
