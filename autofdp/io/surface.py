"""Connected surface of a mesh: triangle soups welded, duplicate triangles dropped.

:func:`check_surface` keeps file vertex ids (``SurfaceCheck.rep`` names the vertex standing for
each welded position); labelling and regions work on its ``faces``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

logger = logging.getLogger(__name__)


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
