"""Expression FAPs from landmarks in the head's own frame, relative to the performer's neutral.

Each frame's landmarks are first brought back into the neutral head's place (the inverse of the
head pose), then into the neutral's MPEG-4 face frame (x the face's left, y up, z out of the
face). A translational FAP is the displacement of its feature point from the neutral along Table
C-1's direction, in the FAPU measured on the neutral: ``value = d . direction / (U0 / 1024)``.
Which landmarks stand for each feature point, how much of the jaw's motion a point on the
jaw carries (taken out, since MPEG-4's lower-lip FAPs are relative to the jaw), and which eye
corners a brow is read against (their displacement taken out: in a head turn the fit's errors
move a brow and the eye below it alike) is ``autofdp/data/capture_landmarks.csv``. The gaze
(23-26) is the iris centre's offset from the middle of its eye corners, read as a turn of an
eyeball of an adult's radius.

The lids (19-22) are read from the iris model's eye contour when the track has it
(:func:`lid_faps`): that model runs on each eye alone, so it sees one eye close while the other
stays open, where the face-mesh model moves both lids together and sees a tenth of a blink.
:func:`autofdp.capture.take.eye_model_lids` averages the contour's closing with the share of the
iris the lids cover (:mod:`autofdp.capture.iris_shade`), which sees a shut eye the contour reads
half open.

In a head turn the near side of the face is nearer the camera and looks larger: its outer brow
reads higher over its eye than the far side's, by an amount that grows with the yaw
(:func:`turn_balanced`, which takes that out of the outer brows 35/36).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from autofdp.capture.pose import NeutralFace
from autofdp.fapu import AU
from autofdp.resources import fap_table, read_table

#: Eyeball radius / ES0 of an adult (12 mm / 63 mm), the lever that turns an iris offset into an
#: eye rotation (the rig's lids turn about a centre this far behind the pupil, too).
EYEBALL_RADIUS_ES0 = 0.19
#: Per gaze FAP (23-26): (iris centre landmark, eye corners, axis index in the face frame, sign).
#: Yaw about y turns +z toward +x (the pupil to the face's left); pitch about x turns +z toward -y
#: (the pupil down).
GAZE = {
    23: (473, (362, 263), 0, 1.0),
    24: (468, (33, 133), 0, 1.0),
    25: (473, (362, 263), 1, -1.0),
    26: (468, (33, 133), 1, -1.0),
}
#: The chin (2.1), whose displacement times each point's jaw share is taken out of the lips.
#: FAP 3 itself is read higher on the chin (``capture_landmarks.csv``: 152 is on the outline,
#: which the landmark model slides over the skin when the head tilts back).
CHIN = (152,)
#: The lids are read as the opening of each eye, (upper FAP, lower FAP) per side: a small error of
#: the head's fit (a nod seen from one camera) moves both lids alike and cancels in the opening,
#: where read one by one it would look like a lid moving by a fifth of the iris.
LID_PAIRS = ((19, 21), (20, 22))
#: The share of a closing the upper lid makes (a blink: the upper lid travels about four fifths of
#: the way, the lower one the rest).
UPPER_LID_SHARE = 0.8
#: The iris model's eye points read for the lids: the upper and lower lid away from the corners
#: (indices into its 71 points, :data:`autofdp.detect.landmarks.EYE_MODEL_LANDMARKS`), and the
#: two corners.
EYE_MODEL_UPPER = (10, 11, 12, 13, 14)
EYE_MODEL_LOWER = (2, 3, 4, 5, 6)
EYE_MODEL_CORNERS = (0, 8)
#: The left/right FAP pairs whose side difference is cleared of what follows the head's yaw
#: (:func:`turn_balanced`): the outer brows. The inner and middle brows' differences follow the
#: yaw too, but balancing them lowered some of them in the round trips (docs/notes/capture.md).
TURN_BALANCED_PAIRS = ((35, 36),)
#: Yaw below which nothing is balanced, radians (5 degrees): a frontal take is left exactly as
#: read, and the yaw jitter of a still head (about a degree) does not enter the fit.
TURN_DEAD_ZONE = np.radians(5.0)


@dataclass(frozen=True)
class Measure:
    """How one translational FAP is read: its landmarks, Table C-1 direction, unit, jaw share,
    and the eye corners a brow is read against (empty for the others)."""

    fap: int
    landmarks: tuple[int, ...]
    direction: np.ndarray
    unit: str
    jaw: float
    unidirectional: bool
    eye: tuple[int, ...] = ()


@cache
def measures() -> tuple[Measure, ...]:
    """The translational FAPs capture writes (``capture_landmarks.csv`` with Table C-1)."""
    table = fap_table()
    out = []
    for row in read_table("capture_landmarks.csv"):
        fap = int(row["fap"])
        entry = table[fap]
        out.append(Measure(
            fap=fap,
            landmarks=tuple(int(i) for i in row["landmarks"].split()),
            direction=np.array([float(entry[k]) for k in ("dx", "dy", "dz")]),
            unit=entry["unit"],
            jaw=float(row["jaw"]),
            unidirectional=entry["sign"] == "U",
            eye=tuple(int(i) for i in row["eye"].split()),
        ))
    return tuple(out)


#: Every FAP capture writes: the translations above, the gaze, and the head (48-50).
def captured_faps() -> list[int]:
    return sorted([m.fap for m in measures()] + list(GAZE) + [48, 49, 50])


def eye_aspect(eye_points: np.ndarray) -> np.ndarray:
    """Each eye's opening over its width, from the iris model's points.

    Parameters
    ----------
    eye_points : (f, 2, 71, 3) float
        The track's eye points (camera frame, px; :class:`~autofdp.capture.tracking.LandmarkTrack`),
        or them brought back into the neutral head's place (what capture passes).

    Returns
    -------
    (f, 2) float
        Mean upper-lid height minus mean lower-lid height, across the corner line, over the
        corner distance, all in the x-y plane. The model predicts the contour in units of its
        crop, which is the eye's width: this ratio is what it measures, and it is independent of
        the head's distance and of an in-plane tilt. A turn or a nod is not: seen turned, an
        eye's width shrinks and its opening does not, so capture undoes the head's pose first.
    """
    xy = eye_points[..., :2]
    a, b = xy[:, :, EYE_MODEL_CORNERS[0]], xy[:, :, EYE_MODEL_CORNERS[1]]
    width = np.linalg.norm(b - a, axis=-1)
    across = np.stack([-(b - a)[..., 1], (b - a)[..., 0]], axis=-1) / width[..., None]
    # the face's right eye (0) runs outer -> inner corner to the image's right, its left eye (1)
    # inner -> outer: "across" points up the face for eye 0 and down for eye 1 (camera y is up)
    opening = ((xy[:, :, list(EYE_MODEL_UPPER)].mean(axis=2)
                - xy[:, :, list(EYE_MODEL_LOWER)].mean(axis=2)) * across).sum(axis=-1)
    return opening * np.array([1.0, -1.0]) / width


def lid_faps(aspect: np.ndarray, neutral_aspect: np.ndarray, neutral_width: np.ndarray,
             irisd0: float) -> np.ndarray:
    """FAPs 19-22 from each eye's opening (:func:`eye_aspect`), relative to the neutral.

    Parameters
    ----------
    aspect : (f, 2) float
        Per frame, the face's right eye then its left.
    neutral_aspect : (2,) float
        The same on the neutral.
    neutral_width : (2,) float
        Each eye's width on the neutral, pixels (the length the aspect is a fraction of).
    irisd0 : float
        IRISD0 of the neutral, pixels.

    Returns
    -------
    (f, 4) float
        FAPs 19, 20, 21, 22 in IRISD/1024: a closing shared :data:`UPPER_LID_SHARE` to the upper
        lid (19 the face's left eye, 20 its right), the rest to the lower (21, 22).
    """
    closing = (neutral_aspect[None] - aspect) * neutral_width[None] / (irisd0 / 1024.0)
    right, left = closing[:, 0], closing[:, 1]
    return np.column_stack([UPPER_LID_SHARE * left, UPPER_LID_SHARE * right,
                            (1 - UPPER_LID_SHARE) * left, (1 - UPPER_LID_SHARE) * right])


def face_coordinates(points: np.ndarray, neutral: NeutralFace) -> np.ndarray:
    """Neutral-placed camera points ``(f, n, 3)`` in the neutral's face frame ``(f, n, 3)``, px."""
    return (points - neutral.frame.origin) @ neutral.frame.axes.T


def expression_faps(local: np.ndarray, neutral_local: np.ndarray, fapu: dict) -> np.ndarray:
    """Translational and gaze FAP values of each frame.

    Parameters
    ----------
    local : (f, 478, 3) float
        The frames' landmarks in the neutral's face frame (:func:`face_coordinates` of the
        head-aligned points), pixels.
    neutral_local : (478, 3) float
        The neutral's landmarks in the same frame.
    fapu : dict
        The neutral's FAPU (pixels; ``"ES0"``... and ``"AU"``).

    Returns
    -------
    (f, 69) float
        Column j is FAP j in its unit (FAPU/1024 or AU); FAPs not captured are 0.
    """
    f = local.shape[0]
    values = np.zeros((f, 69))
    displacement = local - neutral_local[None]
    chin = displacement[:, list(CHIN)].mean(axis=1)
    for m in measures():
        d = displacement[:, list(m.landmarks)].mean(axis=1) - m.jaw * chin
        if m.eye:  # a brow over its own eye (capture_landmarks.csv)
            d = d - displacement[:, list(m.eye)].mean(axis=1)
        v = (d @ m.direction) / (fapu[m.unit + "0"] / 1024.0)
        values[:, m.fap] = np.clip(v, 0, None) if m.unidirectional else v
    for upper, lower in LID_PAIRS:
        closing = values[:, upper] + values[:, lower]  # both count positive toward closed
        values[:, upper] = UPPER_LID_SHARE * closing
        values[:, lower] = (1 - UPPER_LID_SHARE) * closing
    radius = EYEBALL_RADIUS_ES0 * fapu["ES0"]
    for fap, (iris, corners, axis, sign) in GAZE.items():
        offset = local[:, iris, axis] - local[:, list(corners), axis].mean(axis=1)
        rest = neutral_local[iris, axis] - neutral_local[list(corners), axis].mean()
        values[:, fap] = sign * np.arcsin(np.clip((offset - rest) / radius, -1, 1)) / AU
    return values


def turn_excess(yaw: np.ndarray, dead_zone: float = TURN_DEAD_ZONE) -> np.ndarray:
    """``(f,)`` the yaw beyond ``dead_zone`` (radians, signed; 0 inside it), continuous in yaw."""
    return np.sign(yaw) * np.maximum(np.abs(yaw) - dead_zone, 0.0)


def turn_balanced(values: np.ndarray, yaw: np.ndarray,
                  pairs: tuple[tuple[int, int], ...] = TURN_BALANCED_PAIRS,
                  dead_zone: float = TURN_DEAD_ZONE) -> np.ndarray:
    """FAP values with the part of each pair's side difference that follows the yaw taken out.

    Per pair (the face's left FAP, its right), the take's own least-squares slope ``k`` of the
    difference ``left - right`` on the yaw beyond ``dead_zone`` (:func:`turn_excess`) is
    measured over all frames, and ``k * excess / 2`` is taken from the left and given to the
    right: their mean is kept, and so is every side difference that does not follow the turn
    (a one-sided brow at rest, or in a turn where the other side moves too). The slope is the
    take's own, not a constant: how much the near side gains depends on the camera's distance.

    Parameters
    ----------
    values : (f, 69) float
        FAP values of the frames with a face (:func:`expression_faps`).
    yaw : (f,) float
        The head's yaw in those frames, radians (MPEG-4 sign).
    pairs : tuple of (int, int)
        (left FAP, right FAP) pairs.
    dead_zone : float
        Radians.

    Returns
    -------
    (f, 69) float
        A copy; the same values when the head never turns beyond ``dead_zone``. The corrected
        difference is the least-squares residual, so it is never larger (in the sum of squares)
        than the one read.

    Notes
    -----
    It assumes that what the face itself does with one side and not the other is, over the
    take, unrelated to the yaw: a performer who raises the left brow whenever turning left
    would have it taken out.
    """
    out = np.array(values, float, copy=True)
    excess = turn_excess(np.asarray(yaw, float), dead_zone)
    energy = excess @ excess
    if energy == 0.0:
        return out
    for left, right in pairs:
        slope = (excess @ (out[:, left] - out[:, right])) / energy
        out[:, left] -= 0.5 * slope * excess
        out[:, right] += 0.5 * slope * excess
    return out
