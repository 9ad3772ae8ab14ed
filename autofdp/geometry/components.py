"""Connected parts of a triangle mesh: which part each vertex is on.

A part is a set of vertices joined by triangle edges (eyeballs, teeth, eyelash strips and the
skin are parts of their own on most heads). Parts are numbered in order of their smallest
vertex id, so the labels depend only on which vertices are joined, not on the order of the
faces; a vertex no triangle uses is a part of its own.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
from scipy.sparse.csgraph import connected_components


def connected_parts(faces: np.ndarray, n: int, within: np.ndarray | None = None) -> np.ndarray:
    """The connected part of each vertex.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles into ``n`` vertices.
    n : int
        Vertex count.
    within : (n,) bool, optional
        Only edges between two of these vertices join (the parts of a subset of the mesh);
        every other vertex is then a part of its own.

    Returns
    -------
    labels : (n,) int32
        Part of each vertex, ``0 .. parts - 1``, numbered by smallest vertex id.
    """
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if within is not None:
        edges = edges[within[edges[:, 0]] & within[edges[:, 1]]]
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                                    shape=(n, n))
    return connected_components(graph, directed=False)[1]


def neighbour_mean(faces: np.ndarray, vertices: np.ndarray, n: int) -> scipy.sparse.csr_matrix:
    """The mean over each of ``vertices`` and its neighbours among them, as a matrix.

    Row ``i`` averages vertex ``vertices[i]`` and those of ``vertices`` it shares a triangle
    edge with (equal shares, itself included): applied ``k`` times it smooths a field along a
    part's own surface over about ``k`` edges, without reaching across to other parts.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles into ``n`` vertices.
    vertices : (a,) int
        The vertices to average over (one part, or several).
    n : int
        Vertex count.

    Returns
    -------
    csr_matrix, (a, a) float64
        Rows sum to 1; local indices (the order of ``vertices``).
    """
    vertices = np.asarray(vertices, np.int64)
    a = len(vertices)
    local = np.full(n, -1, np.int64)
    local[vertices] = np.arange(a)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    edges = local[np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])]
    edges = edges[(edges >= 0).all(axis=1)]
    joined = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                                     shape=(a, a))
    joined = ((joined + joined.T + scipy.sparse.identity(a)) > 0).astype(np.float64).tocsr()
    return (scipy.sparse.diags(1.0 / np.asarray(joined.sum(axis=1)).ravel()) @ joined).tocsr()
