"""Eye and lip openings: the boundary loops of the mesh that are the eyelid and lip openings.

Where the mesh leaves its eyes or mouth open, their boundary loops are sharper than any
landmark: :func:`autofdp.label.refine.refine_on_geometry` puts the eye and mouth corners at the
ends of these loops and the lid and inner-lip midpoints on their edges. Face frame (x = the
face's left, y up, z forward), lengths in ES0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

logger = logging.getLogger(__name__)

def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges used by exactly one triangle).

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    loops : list of (k,) int64
        Vertex ids in order around each loop. Non-manifold junctions end a loop early.
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.reshape(-1)] == 1]
    if len(boundary) == 0:
        return []
    successor: dict[int, int] = {}
    for a, b in boundary.tolist():
        successor.setdefault(int(a), int(b))
    loops: list[np.ndarray] = []
    seen: set[int] = set()
    for start in successor:
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = successor[start]
        while v != start and v in successor and v not in seen:
            loop.append(v)
            seen.add(v)
            v = successor[v]
        if len(loop) >= 3:
            loops.append(np.asarray(loop, np.int64))
    return loops


@dataclass
class Openings:
    """Boundary loops that are the eyelid and lip openings, in face-frame coordinates."""

    left_eye: np.ndarray | None = None
    right_eye: np.ndarray | None = None
    mouth: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def find_openings(
    face_vertices: np.ndarray,
    loops: list[np.ndarray],
    fdp: dict[str, np.ndarray],
    es0: float,
    skin_distance: list[float] | None = None,
) -> Openings:
    """Pick the boundary loops that are the eye and mouth openings.

    A loop is an opening of a feature when its two extreme points along x match the feature's
    corners from the landmarks within 0.25 ES0, and its height is small (a slit, not the
    whole face's border). Of several such loops (ICT has the lid margin of an eye-blend strip,
    an eye-occlusion film and eyelashes around each eye) the one nearest the skin wins, then
    the best match: by the match alone, the strip's and the film's loops, 0.016 ES0 apart,
    took turns from one labelling of a moved copy to the next.

    Parameters
    ----------
    face_vertices : (n, 3) float
        Vertices in the face frame.
    loops : list of (k,) int
        :func:`boundary_loops`.
    fdp : dict
        Landmark-based FDP points in the face frame (needs the eye and lip corners).
    es0 : float
        Eye separation, for tolerances.
    skin_distance : list of float, optional
        Per loop, the mean distance of its vertices from the skin (the face's own surface).
    """
    openings = Openings()
    targets = {
        "left_eye": ("3.11", "3.7"),
        "right_eye": ("3.12", "3.8"),
        "mouth": ("2.5", "2.4"),
    }
    for name, (a, b) in targets.items():
        if a not in fdp or b not in fdp:
            continue
        best, best_key = None, (np.inf, 0.25 * es0)
        corner_a, corner_b = fdp[a], fdp[b]
        width = abs(corner_b[0] - corner_a[0])
        for k, loop in enumerate(loops):
            p = face_vertices[loop]
            lo, hi = p[np.argmin(p[:, 0])], p[np.argmax(p[:, 0])]
            height = p[:, 1].max() - p[:, 1].min()
            if height > 0.8 * width or len(loop) > 4000:
                continue
            err = max(np.linalg.norm(lo - corner_a), np.linalg.norm(hi - corner_b))
            if err >= 0.25 * es0:
                continue
            key = (skin_distance[k] if skin_distance is not None else 0.0, err)
            if key < best_key:
                best, best_key = loop, key
        setattr(openings, name, best)
        if best is None:
            openings.notes.append(f"no {name.replace('_', ' ')} opening in the mesh")
    return openings
