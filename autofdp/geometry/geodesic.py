"""Geodesic distance over a triangle mesh, for growing influence regions.

Method: Dijkstra on the edge graph augmented with *unfolded two-triangle edges*. Each interior
edge (u, v) with opposite vertices a and b gets an extra graph edge a-b whose length is the
straight line across the two triangles laid flat about (u, v) -- the exact surface distance when
that line crosses (u, v) (otherwise the path through u or v is already in the graph and no edge is
added). This removes most of the metrication error of a plain edge-graph Dijkstra (which can only
zig-zag along edges) while keeping what the region builder needs: ``limit=`` (only the region's
neighbourhood is visited), several components, boundaries, non-manifold edges and bad triangles
handled for free, and barrier cuts by deleting graph edges.

Measured on the ICT FaceKit head (``benchmarks/bench_regions.py``; 26,719 vertices, 2 shared
cores). Reference: fast marching on the face sub-mesh subdivided twice (16x the triangles);
20 sources, every face vertex 0.1-1.2 ES0 away; relative error of the distance::

    method                            median   95th pct   ms per source
    edge-graph Dijkstra (limit=)      4.1 %    9.1 %      2.3   (whole head, 26.7k vertices)
    Dijkstra + unfolded edges         1.1 %    5.7 %      3.4   (whole head, 26.7k vertices)
    heat method (potpourri3d)         2.4 %    9.4 %      4.0   (face component only, 9.4k)
    fast marching (potpourri3d)       0.8 %    1.9 %     10.6   (face component only, 9.4k)

On a unit icosphere (great-circle truth) the median errors are 10 % (edges), 2.1 % (unfolded),
1.5 % (heat), 2.2 % (fast marching). Chosen: Dijkstra + unfolded edges. It is within a point of
the best median error, its time per region grows with the region (``limit=``) rather than with
the mesh (the potpourri3d solvers solve over the whole component every time, and above ran on
the 9.4k-vertex face alone, not the 26.7k head), and it needs none of their
preconditions (one manifold component without unreferenced vertices or degenerate triangles:
the ICT head has 56 components). Barrier cuts are simply removed edges.

Coincident vertices are welded only on request (``weld=True``, for meshes split at UV seams): in
the corpus they are separate parts touching the face (ICT's eyelashes and eye overlays), which a
region must not spread onto.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from autofdp.errors import MeshError

logger = logging.getLogger(__name__)

#: Relative size (of the bounding-box diagonal) below which two vertices count as one point.
WELD_TOLERANCE = 1e-9


def _validate(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"vertices must be (n, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise MeshError(f"faces must be (m, 3) triangles, got {faces.shape}")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(
            f"faces index vertices outside [0, {len(vertices)}): range {faces.min()}..{faces.max()}"
        )
    if not np.isfinite(vertices).all():
        raise MeshError("vertices contain NaN or infinite coordinates")
    return vertices, faces.astype(np.int64)


def weld_map(vertices: np.ndarray) -> np.ndarray:
    """Map each vertex to a representative of the vertices at the same position.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.

    Returns
    -------
    (n,) int64
        ``rep[i]`` is the smallest index of a vertex within ``WELD_TOLERANCE`` x bounding-box
        diagonal of vertex i (``rep[i] == i`` for most vertices).
    """
    if len(vertices) == 0:
        return np.zeros(0, np.int64)
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    keys = np.round(vertices / (diag * WELD_TOLERANCE)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    # np.unique's first index is the first occurrence in sorted order of rows, which is the
    # smallest original index among equal rows.
    return first[inverse.ravel()].astype(np.int64)


def edge_key(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Order-independent int64 key of the edges ``(a[i], b[i])`` on ``n`` vertices."""
    a = np.asarray(a, np.int64)
    b = np.asarray(b, np.int64)
    return np.minimum(a, b) * n + np.maximum(a, b)


def mesh_edges(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges of triangles, without self-loops.

    Parameters
    ----------
    faces : (m, 3) int
        Triangles (welded ids).
    n : int
        Number of vertices.

    Returns
    -------
    edges : (e, 2) int64
        ``edges[:, 0] < edges[:, 1]``.
    count : (e,) int64
        Number of triangles using each edge (1 on a boundary, 2 inside, more if non-manifold).
    """
    pairs = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    keys, count = np.unique(edge_key(pairs[:, 0], pairs[:, 1], n), return_counts=True)
    return np.stack([keys // n, keys % n], axis=1), count


def unfolded_edges(vertices: np.ndarray, faces: np.ndarray, n: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges across pairs of triangles, with their length in the unfolded pair.

    For each manifold interior edge (u, v) with opposite vertices a (in one triangle) and b (in
    the other), the two triangles are laid flat about (u, v); when the straight segment a-b crosses
    (u, v) it is a surface path and a graph edge a-b of that length is returned.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.
    faces : (m, 3) int64
        Triangles (welded ids, no repeated vertex within a triangle).
    n : int
        Number of vertices.

    Returns
    -------
    diagonals : (d, 2) int64
        The new edges (a, b).
    hinges : (d, 2) int64
        The shared edge (u, v) each diagonal crosses.
    length : (d,) float64
        Unfolded length, mesh units.
    """
    # Half-edges: the edge (faces[:, k], faces[:, k+1]) with the opposite vertex faces[:, k+2].
    u = faces.ravel()
    v = faces[:, [1, 2, 0]].ravel()
    opp = faces[:, [2, 0, 1]].ravel()
    key = edge_key(u, v, n)
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    # Manifold interior edges: a key that occurs exactly twice.
    starts = np.flatnonzero(np.r_[True, key_sorted[1:] != key_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(key_sorted)])
    pair_starts = starts[counts == 2]
    first, second = order[pair_starts], order[pair_starts + 1]
    eu, ev = u[first], v[first]
    a, b = opp[first], opp[second]
    keep = a != b
    eu, ev, a, b = eu[keep], ev[keep], a[keep], b[keep]
    pu = vertices[eu]
    axis = vertices[ev] - pu
    length_uv = np.linalg.norm(axis, axis=1)
    ok = length_uv > 0
    axis = axis / np.where(ok, length_uv, 1.0)[:, None]
    ra = vertices[a] - pu
    rb = vertices[b] - pu
    xa = np.einsum("ij,ij->i", ra, axis)
    xb = np.einsum("ij,ij->i", rb, axis)
    ha = np.linalg.norm(ra - xa[:, None] * axis, axis=1)
    hb = np.linalg.norm(rb - xb[:, None] * axis, axis=1)
    # Degenerate (flat) triangles have no unfolding; skip them.
    tiny = 1e-12 * np.maximum(length_uv, 1e-300)
    ok &= (ha > tiny) & (hb > tiny)
    crossing = xa + (xb - xa) * ha / np.where(ok, ha + hb, 1.0)
    ok &= (crossing >= 0) & (crossing <= length_uv)
    dist = np.hypot(xa - xb, ha + hb)
    sel = np.flatnonzero(ok)
    # A diagonal that is also a mesh edge, or found over two hinges, would be summed by the sparse
    # matrix: keep only new pairs, each once, with its shortest unfolding.
    dkey = edge_key(a[sel], b[sel], n)
    edges, _ = mesh_edges(faces, n)
    sel = sel[~np.isin(dkey, edge_key(edges[:, 0], edges[:, 1], n))]
    sel = sel[np.argsort(dist[sel], kind="stable")]
    _, first_of = np.unique(edge_key(a[sel], b[sel], n), return_index=True)
    sel = sel[first_of]
    return (np.stack([a[sel], b[sel]], axis=1), np.stack([eu[sel], ev[sel]], axis=1), dist[sel])


class GeodesicSolver:
    """Approximate geodesic distances from sets of vertices, restricted to a neighbourhood.

    Precomputes the welded, augmented edge graph once; each query is one
    ``scipy.sparse.csgraph.dijkstra`` with ``limit=max_distance``.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates, file order.
    faces : (m, 3) int
        Triangles indexing ``vertices``.
    unfold : bool
        Add the unfolded two-triangle edges (see the module docstring); False gives the plain
        edge-graph Dijkstra (for measurements).
    cut_edges : (c, 2) int, optional
        Vertex pairs (file ids) whose graph edges are removed: distances never cross them. Unfolded
        edges that would jump over a removed edge are removed too.
    weld : bool or (n,) int array
        Treat vertices at the same position as one (a mesh split at UV seams). Off by default: a
        region stays on its own connected component, and separate parts that touch the face
        (ICT's eyelashes and eye overlays share positions with the lid rims) must not join it.
        An array is the weld itself: ``weld[i]`` is the vertex standing for vertex i (a
        triangle soup welded by :func:`autofdp.io.mesh.check_surface`); every vertex of one
        representative gets the same distance.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, unfold: bool = True,
                 cut_edges: np.ndarray | None = None, weld: bool = False) -> None:
        vertices, faces = _validate(vertices, faces)
        self.vertices = vertices
        self.faces = faces
        self.n = len(vertices)
        if isinstance(weld, np.ndarray):
            if weld.shape != (self.n,) or (self.n and (weld.min() < 0 or weld.max() >= self.n)):
                raise MeshError(f"weld must be ({self.n},) vertex ids, got shape {weld.shape}")
            self.rep = weld.astype(np.int64)
        else:
            self.rep = weld_map(vertices) if weld else np.arange(self.n, dtype=np.int64)
        wfaces = self.rep[faces]
        wfaces = wfaces[(wfaces[:, 0] != wfaces[:, 1]) & (wfaces[:, 1] != wfaces[:, 2])
                        & (wfaces[:, 2] != wfaces[:, 0])]
        self.welded_faces = wfaces
        self.edges, self.edge_count = mesh_edges(wfaces, self.n)
        self.unfold = unfold
        if unfold:
            self.diagonals, self.hinges, self.diagonal_length = unfolded_edges(
                vertices, wfaces, self.n)
        else:
            self.diagonals = np.zeros((0, 2), np.int64)
            self.hinges = np.zeros((0, 2), np.int64)
            self.diagonal_length = np.zeros(0)
        self.referenced = np.zeros(self.n, bool)
        self.referenced[faces.ravel()] = True
        # a welded vertex is referenced when any of its copies is
        grouped = np.zeros(self.n, bool)
        np.logical_or.at(grouped, self.rep, self.referenced)
        self.referenced = grouped[self.rep]
        self.graph = self._graph(cut_edges)
        logger.debug("geodesic graph: %d vertices, %d edges, %d unfolded edges",
                     self.n, len(self.edges), len(self.diagonals))

    def _graph(self, cut_edges: np.ndarray | None) -> sp.csr_matrix:
        n = self.n
        edges, diagonals, dlen = self.edges, self.diagonals, self.diagonal_length
        if cut_edges is not None and len(cut_edges):
            cut = np.asarray(cut_edges, np.int64)
            cut_keys = np.unique(edge_key(self.rep[cut[:, 0]], self.rep[cut[:, 1]], n))
            keep = ~np.isin(edge_key(edges[:, 0], edges[:, 1], n), cut_keys)
            edges = edges[keep]
            if len(diagonals):
                # A diagonal a-b over the hinge (u, v) is a shortcut of a-u-b or a-v-b; keep it
                # only if one of those two-edge paths survives the cut.
                a, b = diagonals[:, 0], diagonals[:, 1]
                hu, hv = self.hinges[:, 0], self.hinges[:, 1]

                def alive(p: np.ndarray, q: np.ndarray) -> np.ndarray:
                    return ~np.isin(edge_key(p, q, n), cut_keys)

                keep_d = (alive(a, hu) & alive(hu, b)) | (alive(a, hv) & alive(hv, b))
                diagonals, dlen = diagonals[keep_d], dlen[keep_d]
        length = np.linalg.norm(self.vertices[edges[:, 0]] - self.vertices[edges[:, 1]], axis=1)
        rows = np.concatenate([edges[:, 0], diagonals[:, 0]])
        cols = np.concatenate([edges[:, 1], diagonals[:, 1]])
        # csgraph treats an explicit 0 as "no edge"; a zero-length edge (two distinct vertices at
        # one point that the weld missed) must still join them.
        data = np.maximum(np.concatenate([length, dlen]), 1e-300)
        graph = sp.coo_matrix((data, (rows, cols)), shape=(n, n)).tocsr()
        return graph.maximum(graph.T).tocsr()

    def with_cuts(self, cut_edges: np.ndarray) -> GeodesicSolver:
        """A solver sharing this one's precomputation whose distances do not cross ``cut_edges``.

        Parameters
        ----------
        cut_edges : (c, 2) int
            Vertex pairs (file ids) whose edges are removed.
        """
        other = object.__new__(GeodesicSolver)
        other.__dict__.update(self.__dict__)
        other.graph = self._graph(cut_edges)
        return other

    def distance(self, sources: np.ndarray, *, max_distance: float | None = None) -> np.ndarray:
        """Distance from the nearest of ``sources`` to every vertex.

        Parameters
        ----------
        sources : (k,) int
            File-order vertex ids (distance 0).
        max_distance : float, optional
            Stop at this distance (mesh units); vertices beyond it get ``inf``.

        Returns
        -------
        (n,) float64
            Mesh units; ``inf`` where unreachable: another connected component, a vertex used by
            no triangle, beyond ``max_distance``, or behind a cut.
        """
        sources = np.atleast_1d(np.asarray(sources, dtype=np.int64))
        if sources.size == 0:
            raise ValueError("sources must hold at least one vertex id, got none")
        if sources.min() < 0 or sources.max() >= self.n:
            raise ValueError(f"sources must be vertex ids in [0, {self.n}), got {sources}")
        limit = np.inf if max_distance is None else float(max_distance)
        welded = np.unique(self.rep[sources])
        dist = csgraph.dijkstra(self.graph, directed=False, indices=welded, min_only=True,
                                limit=limit)
        out = dist[self.rep]
        out[~self.referenced] = np.inf
        out[sources[~self.referenced[sources]]] = 0.0
        return out

    def edge_graph(self, weight: np.ndarray | None = None) -> sp.csr_matrix:
        """The plain edge graph (no unfolded edges, no cuts), lengths times ``weight``.

        Parameters
        ----------
        weight : (e,) float, optional
            Multiplier of each edge's length (``self.edges`` order), e.g. < 1 on boundary edges.
        """
        edges = self.edges
        length = np.linalg.norm(self.vertices[edges[:, 0]] - self.vertices[edges[:, 1]], axis=1)
        if weight is not None:
            length = length * weight
        graph = sp.coo_matrix((np.maximum(length, 1e-300), (edges[:, 0], edges[:, 1])),
                              shape=(self.n, self.n)).tocsr()
        return graph.maximum(graph.T).tocsr()

    def shortest_path(self, start: int, end: int, *, graph: sp.csr_matrix | None = None,
                      max_distance: float | None = None) -> np.ndarray:
        """Vertex ids of a shortest path along mesh edges from start to end.

        Parameters
        ----------
        start, end : int
            File-order vertex ids.
        graph : sparse matrix, optional
            From :meth:`edge_graph` (reuse it over many calls); default the plain edge graph.
        max_distance : float, optional
            Search radius (mesh units); a generous bound speeds the search up.

        Returns
        -------
        (p,) int64
            Welded ids from ``rep[start]`` to ``rep[end]``; empty if unreachable.
        """
        if graph is None:
            graph = self.edge_graph()
        s, e = int(self.rep[start]), int(self.rep[end])
        limit = np.inf if max_distance is None else float(max_distance)
        dist, pred = csgraph.dijkstra(graph, directed=True, indices=s, limit=limit,
                                      return_predecessors=True)
        if not np.isfinite(dist[e]):
            return np.zeros(0, np.int64)
        path = [e]
        while path[-1] != s:
            path.append(int(pred[path[-1]]))
        return np.array(path[::-1], dtype=np.int64)
