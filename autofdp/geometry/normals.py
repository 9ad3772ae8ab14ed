"""Vertex normals: the area-weighted sum of the faces around each vertex, one implementation.

Normals are computed on the file's own topology (``FaceMesh.faces``), never on the seam-split
render mesh: a UV seam is not an edge of the surface, and normals summed on each side of it
separately would crease the shading there.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse


class NormalOperator:
    """Vertex normals of a fixed triangle list, for any positions (one sparse product per call).

    Parameters
    ----------
    faces : (m, 3) int
        Triangles, indices into the ``n`` vertices.
    n : int
        Number of vertices.

    Notes
    -----
    Works on coordinate columns (``x[f0]``, ...) rather than ``vertices[faces]`` and
    ``np.cross``: 1-D gathers and elementwise products are faster on large meshes. The result
    has the dtype of the positions (float32 positions give float32 normals, for the GPU).
    """

    def __init__(self, faces: np.ndarray, n: int) -> None:
        faces = np.asarray(faces, np.int64).reshape(-1, 3)
        m = len(faces)
        rows = faces.reshape(-1)
        cols = np.repeat(np.arange(m), 3)
        self.faces = faces
        self._corners = [np.ascontiguousarray(faces[:, k]) for k in range(3)]
        self.matrix = scipy.sparse.csr_matrix(
            (np.ones(len(rows), np.float32), (rows, cols)), shape=(int(n), m)
        )

    def __call__(self, vertices: np.ndarray) -> np.ndarray:
        """Unit normals ``(n, 3)`` of ``vertices (n, 3)``; zero for a vertex no face uses."""
        f0, f1, f2 = self._corners
        x, y, z = np.ascontiguousarray(np.asarray(vertices).T)
        x0, y0, z0 = x[f0], y[f0], z[f0]
        ax, ay, az = x[f1] - x0, y[f1] - y0, z[f1] - z0
        bx, by, bz = x[f2] - x0, y[f2] - y0, z[f2] - z0
        face_n = np.empty((len(f0), 3), x.dtype)
        face_n[:, 0] = ay * bz - az * by
        face_n[:, 1] = az * bx - ax * bz
        face_n[:, 2] = ax * by - ay * bx
        normals = np.asarray(self.matrix @ face_n)
        length = np.sqrt(np.add.reduce(normals * normals, axis=1))
        length[length == 0] = 1.0
        return (normals / length[:, None]).astype(x.dtype, copy=False)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (n, 3) float
        Positions, any units.
    faces : (m, 3) int
        Triangles; their winding sets the normals' side.

    Returns
    -------
    (n, 3) float, the dtype of ``vertices``
        Unit length; zero for a vertex no face uses.
    """
    vertices = np.asarray(vertices)
    return NormalOperator(faces, len(vertices))(vertices)
