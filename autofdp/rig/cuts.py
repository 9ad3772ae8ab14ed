"""Cut lines on the surface: the lip and eyelid paths the barriers cut along, and their sides.

A cut is a shortest edge path through labelled points that prefers boundary edges (so it follows
a lip slit or an eye opening), continued straight past its ends; the edges from the path to its
lower side are what :class:`autofdp.rig.regions.RegionBuilder` removes.
"""

from __future__ import annotations

import numpy as np

from autofdp.geometry.geodesic import GeodesicSolver

#: Boundary edges count this fraction of their length when tracing a cut, so the cut follows a
#: lip slit or an eye opening rather than a chord across the lip.
BOUNDARY_PREFERENCE = 0.5


def trace_path(solver: GeodesicSolver, waypoints: list[int], *,
               max_distance: float | None = None, graph=None) -> np.ndarray:
    """Shortest edge path through ``waypoints`` (welded ids), boundary edges preferred.

    ``graph`` is :meth:`GeodesicSolver.edge_graph` with the boundary preference, to reuse over
    several paths.

    Returns
    -------
    (p,) int64
        Welded vertex ids, consecutive duplicates removed; empty if a leg is unreachable.
    """
    if graph is None:
        graph = solver.edge_graph(np.where(solver.edge_count == 1, BOUNDARY_PREFERENCE, 1.0))
    legs = []
    for start, end in zip(waypoints[:-1], waypoints[1:], strict=True):
        leg = solver.shortest_path(start, end, graph=graph, max_distance=max_distance)
        if len(leg) == 0:
            return np.zeros(0, np.int64)
        legs.append(leg if not legs else leg[1:])
    path = np.concatenate(legs) if legs else np.zeros(0, np.int64)
    return remove_spurs(path)


def extend_path(vertices: np.ndarray, edges: np.ndarray, path: np.ndarray,
                length: float) -> tuple[np.ndarray, int, int]:
    """Continue a path straight on past both ends along mesh edges.

    At each end, step to the neighbour whose direction is closest to the line from the path's
    other end to this one (within 60 degrees) until ``length`` is covered: past a lip corner the
    cut goes on along the mouth, past an eye corner along the eye. Not along the path's last
    edge: a lip's inner contour climbs out of the mouth to the corner point on the skin, and
    continuing that edge cut the upper lip off the cheek above the corner (the MediaPipe face).

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.
    edges : (e, 2) int64
        Undirected mesh edges.
    path : (p,) int64
        Vertex path, p >= 2.
    length : float
        Extension at each end, mesh units.

    Returns
    -------
    path : (q,) int64
        The extended path.
    head, tail : int
        How many vertices were added before and after.
    """
    both = np.concatenate([edges, edges[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    starts = np.searchsorted(both[:, 0], np.arange(len(vertices)))
    ends = np.searchsorted(both[:, 0], np.arange(len(vertices)), side="right")

    def grow(seq: list[int]) -> list[int]:
        added: list[int] = []
        covered = 0.0
        used = set(seq)
        t = vertices[seq[-1]] - vertices[seq[0]]
        while covered < length and len(added) < 64:
            p = added[-1] if added else seq[-1]
            nbrs = both[starts[p]:ends[p], 1]
            nbrs = np.array([q for q in nbrs.tolist() if q not in used], dtype=np.int64)
            if len(nbrs) == 0 or np.linalg.norm(t) == 0:
                break
            d = vertices[nbrs] - vertices[p]
            cos = d @ t / np.maximum(np.linalg.norm(d, axis=1) * np.linalg.norm(t), 1e-300)
            best = int(np.argmax(cos))
            if cos[best] < 0.5:
                break
            q = int(nbrs[best])
            added.append(q)
            used.add(q)
            covered += float(np.linalg.norm(d[best]))
        return added

    seq = path.tolist()
    tail = grow(seq)
    head = grow(seq[::-1])
    return np.array(head[::-1] + seq + tail, dtype=np.int64), len(head), len(tail)


def remove_spurs(path: np.ndarray) -> np.ndarray:
    """Drop out-and-back detours (``a, b, a`` -> ``a``) from a vertex path.

    Two legs of a traced path can overlap where a waypoint sits at the end of a dead end (an
    inner lip corner tucked into the slit); the cut must be a simple line.
    """
    out: list[int] = []
    for v in path.tolist():
        if len(out) >= 2 and out[-2] == v:
            out.pop()
        elif not out or out[-1] != v:
            out.append(v)
    return np.array(out, dtype=np.int64)


def _fan_successors(faces: np.ndarray, incident: np.ndarray, p: int) -> dict[int, int] | None:
    """Around vertex p, map each neighbour a to b where (p, a, b) is a triangle in winding order.

    Returns None where the fan is not manifold (a neighbour with two successors).
    """
    succ: dict[int, int] = {}
    for tri in faces[incident]:
        k = int(np.flatnonzero(tri == p)[0])
        a, b = int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
        if a in succ:
            return None
        succ[a] = b
    return succ


def lower_side_edges(vertices: np.ndarray, faces: np.ndarray, path: np.ndarray, *,
                     flip: bool = False) -> np.ndarray:
    """Edges from the path's vertices to their neighbours on the path's right (lower) side.

    Around a path vertex p (previous u, next w) the triangles are walked in winding order from
    the edge (p, w) to the edge (p, u): the neighbours met are on the left of the path (a
    counter-clockwise triangle lies to the left of its directed edges), all others on the right.
    The path runs from the face's right to its left, so its left is the upper side. The two end
    vertices are split as if the path went on straight, to the neighbour most opposite the path,
    so the cut passes through the lip (eye) corners rather than stopping at them.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.
    faces : (m, 3) int64
        Triangles (welded ids), consistently wound.
    path : (p,) int64
        The cut line (welded ids).
    flip : bool
        The triangles are wound clockwise seen from outside (the file is inside out).

    Returns
    -------
    (c, 2) int64
        ``(p, q)`` pairs to remove from the graph.
    """
    if len(path) < 2:
        return np.zeros((0, 2), np.int64)
    on_path = np.zeros(len(vertices), bool)
    on_path[path] = True
    flat = faces.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], path)
    ends = np.searchsorted(flat[order], path, side="right")
    out = []
    # The loop is over the path (tens of vertices) and their fans, not the mesh.
    for i, p in enumerate(path.tolist()):
        incident = order[starts[i]:ends[i]] // 3
        succ = _fan_successors(faces, incident, p)
        if not succ:
            continue
        if flip:
            succ = {b: a for a, b in succ.items()}
        nbrs = set(succ) | set(succ.values())
        u = int(path[i - 1]) if i > 0 else None
        w = int(path[i + 1]) if i + 1 < len(path) else None
        if u is None or w is None:
            known = w if u is None else u
            others = [q for q in nbrs if q != known]
            if not others:
                continue
            d = vertices[others] - vertices[p]
            ref = vertices[known] - vertices[p]
            cos = d @ ref / np.maximum(np.linalg.norm(d, axis=1) * np.linalg.norm(ref), 1e-300)
            virtual = others[int(np.argmin(cos))]
            u, w = (virtual, w) if u is None else (u, virtual)
        left = set()
        x = w
        for _ in range(len(succ)):
            x = succ.get(x)
            if x is None or x == u or x == w:
                break
            left.add(x)
        lower = [q for q in nbrs if q not in left and q not in (u, w) and not on_path[q]]
        out.extend((p, q) for q in lower)
    return np.array(out, dtype=np.int64).reshape(-1, 2)
