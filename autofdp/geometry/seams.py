"""UV seams: a surface cut into islands for its texture, sewn back for distances and motion.

A textured scan (glTF, OBJ with UVs) is often stored as separate islands whose borders coincide
vertex for vertex: each border vertex is written once per island because its texture
coordinates differ. For the geodesic regions the skin is one surface, so the copies are
welded. Parts that only touch another part (eyelash strips lying on each other, an eye film
along a lid) are left apart: an island is sewn along nearly all of its border, a part lying on
another shares a fraction of it (ICT FaceKit's lashes and films 0.41-0.56 of their border
vertices; Lee Perry-Smith's islands 0.76-1.0).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from autofdp.geometry.components import connected_parts
from autofdp.geometry.geodesic import mesh_edges

#: A part whose border vertices coincide with another part's for at least this fraction is an
#: island of one surface (see the module docstring).
SEWN_FRACTION = 0.75
#: Vertices closer than this fraction of the bounding box's largest side are at one position.
SEAM_TOLERANCE = 1e-6


def sewn_seams(vertices: np.ndarray, faces: np.ndarray, rep: np.ndarray | None = None
               ) -> np.ndarray:
    """Weld the copies of border vertices that sew islands of one surface together.

    Parameters
    ----------
    vertices : (n, 3) float
        File-order positions, mesh units.
    faces : (m, 3) int
        Triangles (file ids, or ids of ``rep``'s representatives).
    rep : (n,) int, optional
        An earlier weld (each vertex's representative); composed with this one.

    Returns
    -------
    (n,) int64
        ``rep`` with the sewn copies pointing at one representative (the smallest id).
    """
    vertices = np.asarray(vertices, float)
    n = len(vertices)
    rep = np.arange(n, dtype=np.int64) if rep is None else np.asarray(rep, np.int64).copy()
    faces = np.asarray(faces, np.int64)
    if n == 0 or len(faces) == 0:
        return rep
    part = connected_parts(faces, n)
    edges, count = mesh_edges(faces, n)
    border = np.zeros(n, bool)
    border[edges[count == 1].ravel()] = True
    ids = np.flatnonzero(border)
    if len(ids) < 2:
        return rep
    tolerance = SEAM_TOLERANCE * float(np.ptp(vertices[ids], axis=0).max())
    pairs = ids[cKDTree(vertices[ids]).query_pairs(max(tolerance, 1e-300), output_type="ndarray")]
    pairs = pairs[part[pairs[:, 0]] != part[pairs[:, 1]]]
    if len(pairs) == 0:
        return rep
    zipped = np.zeros(n, bool)
    zipped[pairs.ravel()] = True
    parts = part.max() + 1
    border_count = np.bincount(part[border], minlength=parts)
    zipped_count = np.bincount(part[zipped], minlength=parts)
    sewn = zipped_count >= SEWN_FRACTION * np.maximum(border_count, 1)
    keep = sewn[part[pairs[:, 0]]] | sewn[part[pairs[:, 1]]]
    pairs = pairs[keep]
    if len(pairs) == 0:
        return rep
    # One weld of both: the earlier one's pairs (i, rep[i]) and the seams'.
    rows = np.concatenate([pairs[:, 0], np.arange(n)])
    cols = np.concatenate([pairs[:, 1], rep])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    smallest = np.full(group.max() + 1, n, dtype=np.int64)
    np.minimum.at(smallest, group, np.arange(n))
    return smallest[group]
