"""The mesh as labelling sees it: oriented, with one renderer and one ray caster for all views."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from autofdp.mesh_io import FaceMesh
from autofdp.raycast import SurfaceCaster
from autofdp.render import Camera, Renderer, framing_camera


class LabelScene:
    """The oriented mesh with its renderer and ray caster, shared by every view.

    Attributes
    ----------
    vertices : (n, 3) float
        ``rotation @ mesh.vertices``: +Y up, the face toward +Z; file order.
    used : (u,) int
        Vertices that faces reference.
    """

    def __init__(self, mesh: FaceMesh, rotation: np.ndarray, size: int) -> None:
        self.mesh = mesh
        self.rotation = rotation
        self.vertices = mesh.vertices @ rotation.T
        self.used = np.unique(mesh.faces)
        self.size = size
        self.renderer = Renderer(mesh, size, size)
        self.caster = SurfaceCaster(self.vertices, mesh.faces)

    @cached_property
    def components(self) -> np.ndarray:
        """Connected part of each vertex, ``(n,) int`` (eyeballs, teeth... are separate)."""
        import scipy.sparse
        from scipy.sparse.csgraph import connected_components

        f = self.mesh.faces
        n = len(self.vertices)
        edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
        graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                                        shape=(n, n))
        return connected_components(graph, directed=False)[1]

    @cached_property
    def _used_tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.vertices[self.used])

    def skin_part(self, points: np.ndarray) -> int:
        """The connected part (:attr:`components`) nearest most of ``points (k, 3)``: the skin.

        Eyeballs, teeth, eyelash strips and eye-occlusion films are parts of their own.
        """
        _, nearest = self._used_tree.query(np.asarray(points, float).reshape(-1, 3))
        return int(np.bincount(self.components[self.used[nearest]]).argmax())

    def render(self, camera: Camera) -> np.ndarray:
        """The oriented mesh seen by ``camera``: ``(h, w, 3) uint8``."""
        return self.renderer.draw(self.vertices, camera)

    def whole_view(self) -> Camera:
        """A camera on the +Z side looking at the whole mesh, +Y up."""
        return framing_camera(
            self.vertices[self.used], np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]),
            self.size, self.size, margin=1.05,
        )

    def close(self) -> None:
        self.renderer.close()
