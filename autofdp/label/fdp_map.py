"""From face-mesh landmarks to MPEG-4 feature points: the table, the estimate, the gaps.

``autofdp/data/fdp_landmarks.csv`` says which MediaPipe landmarks give each feature point (their
mean) and which geometric refinement sharpens it (:mod:`autofdp.label.refine`);
:class:`FdpEstimate` is a point being labelled, and :func:`missing_reason` says why an FDP the
mesh lacks is missing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from autofdp.resources import read_table

logger = logging.getLogger(__name__)


@dataclass
class FdpEstimate:
    """One feature point being labelled.

    Attributes
    ----------
    point : (3,) float
        Surface point in the working (canonical) frame.
    confidence : float
        0-1.
    method : str
        How it was found, e.g. ``"landmark"``, ``"landmark+eye_corner"``, ``"estimated"``.
    note : str
        Anything a reviewer should know ("eyes closed: ...").
    interior : bool
        The point is inside the head (7.1), not on the surface.
    vertex : int, optional
        The vertex the point must own, when the nearest one may be on the wrong side of a
        slit (a lower-lip point where the lips touch).
    spread : float
        How far its views disagreed (the largest consensus spread of its landmarks), working
        units; nan for points no view placed.
    """

    point: np.ndarray
    confidence: float
    method: str
    note: str = ""
    interior: bool = False
    vertex: int | None = None
    spread: float = float("nan")


@dataclass(frozen=True)
class LandmarkRule:
    """One row of ``fdp_landmarks.csv``."""

    fdp: str
    landmarks: tuple[int, ...]
    refine: str


def landmark_rules() -> list[LandmarkRule]:
    """The landmark-to-FDP table."""
    return [
        LandmarkRule(row["fdp"], tuple(int(i) for i in row["landmarks"].split()), row["refine"])
        for row in read_table("fdp_landmarks.csv")
    ]


def missing_reason(fdp: str, surfaces_behind_lips: int, tongue: str = "") -> str:
    """Why ``fdp`` is missing; ``tongue`` is what the tongue search found instead of a tongue."""
    part = "tongue" if fdp.startswith("6.") else "teeth"
    if fdp.startswith("6.") and surfaces_behind_lips and tongue:
        return (f"{tongue}; the mesh has surfaces behind the closed lips: place the tongue points "
                "in `autofdp review` if one of them is a tongue")
    if fdp.startswith("6.") or fdp in ("9.8", "9.9", "9.10", "9.11"):
        if surfaces_behind_lips:
            return (f"{part} points are not labelled automatically: the mesh has surfaces behind "
                    "the closed lips, but no view shows them; place them in `autofdp review`")
        return f"the mesh has no {part} (nothing behind the lips)"
    return "not found"
