"""The MPEG-4 face frame and the Facial Animation Parameter Units (FAPU).

FAPU are measured on the neutral face along the face's own axes (ISO/IEC 14496-2 Annex C, as
CANDIDE-3 does), not as 3-D Euclidean distances (as Xface and HMI do): a head turned a little in
the file must not change them. The rig stores the reference distances X0; a FAP of value v in
unit U moves its point by ``v * U0 / 1024``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from autofdp.errors import FapuError

logger = logging.getLogger(__name__)

#: The angle unit, radians (not divided by 1024).
AU = 1e-5

#: Iris diameter / inter-pupil distance of an adult (11.7 mm / 63 mm); used for IRISD0 only when
#: the eyes are closed and the lids cannot measure it.
IRIS_TO_EYE_SEPARATION = 0.186

Positions = Mapping[str, np.ndarray]


@dataclass(frozen=True)
class FaceFrame:
    """The MPEG-4 face frame in mesh coordinates.

    Attributes
    ----------
    origin : (3,) float
        Midpoint of the pupils 3.5/3.6, mesh units.
    axes : (3, 3) float
        Rows are the unit vectors x (the face's left), y (up), z (forward, out of the face),
        in mesh coordinates; a right-handed orthonormal basis.
    """

    origin: np.ndarray
    axes: np.ndarray

    def to_face(self, points: np.ndarray) -> np.ndarray:
        """Mesh coordinates ``(n, 3)`` to face-frame coordinates ``(n, 3)`` (same units)."""
        return (np.asarray(points, float) - self.origin) @ self.axes.T

    def to_mesh_direction(self, direction: np.ndarray) -> np.ndarray:
        """Face-frame direction(s) ``(..., 3)`` to mesh-coordinate direction(s) ``(..., 3)``."""
        return np.asarray(direction, float) @ self.axes

    def as_dict(self) -> dict[str, list[float]]:
        """The rig's ``"frame"`` entry."""
        x, y, z = self.axes
        return {
            "origin": self.origin.tolist(),
            "x": x.tolist(),
            "y": y.tolist(),
            "z": z.tolist(),
        }

    @classmethod
    def from_dict(cls, frame: Mapping[str, list[float]]) -> FaceFrame:
        """Inverse of :meth:`as_dict`."""
        axes = np.array([frame["x"], frame["y"], frame["z"]], dtype=float)
        return cls(origin=np.asarray(frame["origin"], float), axes=axes)


def _mean_of(points: Positions, *ids: str) -> np.ndarray | None:
    have = [np.asarray(points[i], float) for i in ids if i in points]
    return np.mean(have, axis=0) if len(have) == len(ids) else None


def face_frame(points: Positions) -> FaceFrame:
    """The face frame from labelled feature points.

    x runs from the right pupil 3.6 to the left pupil 3.5 (or the eye corners when a pupil is
    missing); y from the mouth up to the eyes, made orthogonal to x; z = x cross y.

    Parameters
    ----------
    points : mapping of FDP id to (3,) float
        Mesh coordinates of the labelled points; needs the eyes and the mouth.

    Raises
    ------
    FapuError
        If the points needed are missing or degenerate.
    """
    left_eye = _mean_of(points, "3.5")
    right_eye = _mean_of(points, "3.6")
    if left_eye is None or right_eye is None:
        left_eye = _mean_of(points, "3.7", "3.11")
        right_eye = _mean_of(points, "3.8", "3.12")
    mouth = _mean_of(points, "8.3", "8.4")
    if mouth is None:
        mouth = _mean_of(points, "2.2")
    if left_eye is None or right_eye is None or mouth is None:
        raise FapuError("cannot set up the face frame: eyes or mouth corners are not labelled")
    if np.linalg.norm(left_eye - right_eye) == 0 or np.linalg.norm(left_eye + right_eye
                                                                   - 2 * mouth) == 0:
        raise FapuError("cannot set up the face frame: eye and mouth points coincide")
    eyes = 0.5 * (left_eye + right_eye)
    return frame_from_axes(eyes, left_eye - right_eye, eyes - mouth)


def frame_from_axes(origin: np.ndarray, x: np.ndarray, up: np.ndarray) -> FaceFrame:
    """The right-handed frame with x along ``x (3,)`` and y along ``up (3,)`` made orthogonal.

    Parameters
    ----------
    origin : (3,) float
        Midpoint of the pupils, mesh units.
    x : (3,) float
        Toward the face's left (need not be unit length).
    up : (3,) float
        Roughly up the face (e.g. mouth to eyes); only its part orthogonal to ``x`` counts.
    """
    x = np.asarray(x, float) / np.linalg.norm(x)
    y = np.asarray(up, float) - x * (np.asarray(up, float) @ x)
    y /= np.linalg.norm(y)
    return FaceFrame(origin=np.asarray(origin, float), axes=np.stack([x, y, np.cross(x, y)]))


def measure_fapu(
    points: Positions, frame: FaceFrame, *, lids_open: bool = True
) -> tuple[dict[str, float], list[str]]:
    """Measure ES0, IRISD0, ENS0, MNS0, MW0 (mesh units) and AU along the face's axes.

    Definitions (../shared/mpeg4/fapu.md): ES0 = 3.5.x - 3.6.x; IRISD0 = 3.1.y - 3.3.y (mean
    with 3.2.y - 3.4.y); ENS0 = pupils.y - 9.15.y; MNS0 = 9.15.y - 2.2.y; MW0 = 8.3.x - 8.4.x.

    Parameters
    ----------
    points : mapping of FDP id to (3,) float
        Mesh coordinates of the labelled points.
    frame : FaceFrame
        The face frame (:func:`face_frame`).
    lids_open : bool
        False when the eyes are shut or surfaced over: the lids then do not measure the iris.

    Returns
    -------
    fapu : dict
        ``{"ES0", "IRISD0", "ENS0", "MNS0", "MW0"}`` in mesh units and ``"AU": 1e-5``.
    notes : list of str
        How any unit was estimated rather than measured.

    Raises
    ------
    FapuError
        If a point a unit needs is missing, or a unit comes out non-positive.
    """
    notes: list[str] = []

    def face(fdp: str) -> np.ndarray:
        if fdp not in points:
            raise FapuError(f"cannot measure the FAPU: feature point {fdp} is not labelled")
        return frame.to_face(np.asarray(points[fdp], float)[None])[0]

    es0 = face("3.5")[0] - face("3.6")[0]
    mw0 = face("8.3")[0] - face("8.4")[0]
    ens0 = 0.5 * (face("3.5")[1] + face("3.6")[1]) - face("9.15")[1]
    # 2.2 is the inner upper lip; where the lips are joined it coincides with the lip line.
    mns0 = face("9.15")[1] - face("2.2")[1]
    lids = [face(top)[1] - face(bottom)[1] for top, bottom in (("3.1", "3.3"), ("3.2", "3.4"))
            if top in points and bottom in points]
    irisd0 = float(np.mean(lids)) if lids else 0.0
    # Closed eyes (a lid distance of almost nothing) cannot measure the iris: the neutral face
    # has the lids tangent to the iris, so fall back on the anthropometric ratio.
    if not lids_open:
        notes.append(f"IRISD0 estimated as {IRIS_TO_EYE_SEPARATION} x ES0: the eyes are shut or "
                     "surfaced over, so the eyelids cannot measure the iris")
        irisd0 = IRIS_TO_EYE_SEPARATION * es0
    elif irisd0 < 0.5 * IRIS_TO_EYE_SEPARATION * es0:
        notes.append(
            f"IRISD0 estimated as {IRIS_TO_EYE_SEPARATION} x ES0: the eyelids measure only "
            f"{irisd0:.4g} (eyes closed or nearly)"
        )
        irisd0 = IRIS_TO_EYE_SEPARATION * es0
    fapu = {"ES0": es0, "IRISD0": irisd0, "ENS0": ens0, "MNS0": mns0, "MW0": mw0}
    bad = [name for name, value in fapu.items() if not value > 0]
    if bad:
        raise FapuError(
            f"FAPU {', '.join(bad)} came out non-positive ({fapu}); the labels are inconsistent "
            "(check the face's orientation with --up/--front or --auto-orient)"
        )
    fapu = {name: float(value) for name, value in fapu.items()}
    fapu["AU"] = AU
    return fapu, notes


def head_mask(vertices: np.ndarray, frame: FaceFrame, es0: float) -> np.ndarray:
    """``(n,) bool``: the vertices of the head, for framing pictures and videos on the face.

    A box in the face frame, in ES0: 1.7 to each side, 1.6 above the pupils (the forehead),
    2.4 below (the chin and the top of the neck), 3.5 behind. On a full body it keeps the head;
    when fewer than 10 vertices fall inside (a mislabelled rig), every vertex.
    """
    local = frame.to_face(vertices)
    mask = (
        (np.abs(local[:, 0]) < 1.7 * es0)
        & (local[:, 1] < 1.6 * es0)
        & (local[:, 1] > -2.4 * es0)
        & (local[:, 2] > -3.5 * es0)
    )
    return mask if mask.sum() >= 10 else np.ones(len(vertices), bool)
