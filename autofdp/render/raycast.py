"""Exact surface hits for image pixels: triangle id, barycentrics and depth, with no GL.

pyrender's EGL framebuffer is always 4x multisampled, so a flat-colour id pass decodes a third
of the pixels to the wrong face (measured 29-39% on an 82k-triangle mesh). Open3D's
``RaycastingScene`` (Embree) casts the camera's rays instead and returns exact ids and
barycentrics (24 ms for 512x512 rays on that mesh).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.render.camera import Camera


@dataclass(frozen=True)
class SurfaceHits:
    """Where rays meet the surface.

    Attributes
    ----------
    face : (n,) int64
        Triangle index into the caster's faces; -1 where the ray missed.
    barycentric : (n, 3) float
        Weights of the triangle's three corners (sum 1); 0 where missed.
    distance : (n,) float
        Distance along the ray, world units; inf where missed.
    point : (n, 3) float
        The surface points, world coordinates; nan where missed.
    cos_incidence : (n,) float
        |cos| of the angle between the ray and the triangle's normal (1 = head-on, 0 = grazing).
    """

    face: np.ndarray
    barycentric: np.ndarray
    distance: np.ndarray
    point: np.ndarray
    cos_incidence: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """``(n,) bool``: the ray met the surface."""
        return self.face >= 0


class SurfaceCaster:
    """Casts rays against a triangle mesh (built once, cast many times).

    Parameters
    ----------
    vertices : (n, 3) float
        World coordinates (already oriented as rendered).
    faces : (m, 3) int
        Triangles into ``vertices``.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import open3d as o3d

        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        # Open3D works in float32: the triangles go in about the mesh's own centre, so a mesh
        # far from the origin is cast against as precisely as one at it.
        used = self.vertices[np.unique(self.faces)] if len(self.faces) else self.vertices
        self._offset = 0.5 * (used.min(axis=0) + used.max(axis=0)) if len(used) else np.zeros(3)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor((self.vertices - self._offset).astype(np.float32)),
            o3d.core.Tensor(self.faces.astype(np.uint32)),
        )
        tri = self.vertices[self.faces]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        self.face_normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> SurfaceHits:
        """Cast rays ``origins (n, 3)``, unit ``directions (n, 3)`` and return the first hits."""
        import open3d as o3d

        rays = np.hstack([np.asarray(origins, float) - self._offset, directions]).astype(np.float32)
        result = self._scene.cast_rays(o3d.core.Tensor(rays))
        face = result["primitive_ids"].numpy().astype(np.int64)
        missed = face == np.iinfo(np.uint32).max
        face[missed] = -1
        uv = result["primitive_uvs"].numpy().astype(np.float64)
        # Open3D's (u, v) weight corners 1 and 2; corner 0 gets 1 - u - v.
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        bary[missed] = 0.0
        distance = result["t_hit"].numpy().astype(np.float64)
        distance[missed] = np.inf
        safe = np.where(missed, 0, face)
        corners = self.vertices[self.faces[safe]]
        point = np.einsum("nk,nkd->nd", bary, corners)
        point[missed] = np.nan
        cos = np.abs(np.einsum("nd,nd->n", self.face_normals[safe], directions))
        cos[missed] = 0.0
        return SurfaceHits(face, bary, distance, point, cos)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points to ``points (k, 3)``.

        Returns
        -------
        surface : (k, 3) float
            Closest points on the triangles, world coordinates.
        face : (k,) int64
            Their triangles.
        barycentric : (k, 3) float
            Weights of each triangle's corners.
        """
        import open3d as o3d

        query = o3d.core.Tensor(
            (np.asarray(points, float).reshape(-1, 3) - self._offset).astype(np.float32))
        result = self._scene.compute_closest_points(query)
        face = result["primitive_ids"].numpy().astype(np.int64)
        uv = result["primitive_uvs"].numpy().astype(np.float64)
        bary = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
        surface = np.einsum("kc,kcd->kd", bary, self.vertices[self.faces[face]])
        return surface, face, bary

    def cast_pixels(self, camera: Camera, xy: np.ndarray) -> SurfaceHits:
        """Hits for image points ``xy (n, 2)`` (pixels, origin top-left) seen by ``camera``."""
        origins, directions = camera.rays(xy)
        return self.cast(origins, directions)

    def visible(self, camera: Camera, points: np.ndarray, tolerance: float) -> np.ndarray:
        """``(n,) bool``: each world point is the first surface its camera ray meets.

        ``tolerance`` is in world units (a small fraction of a FAPU).
        """
        points = np.asarray(points, float)
        directions = points - camera.eye
        distance = np.linalg.norm(directions, axis=1)
        directions /= distance[:, None]
        hits = self.cast(np.broadcast_to(camera.eye, points.shape), directions)
        return hits.hit & (hits.distance > distance - tolerance)
