"""ARKit's 52 blend shapes and the 15 Oculus visemes as MPEG-4 FAP vectors, and back.

Every shape is a ``(69,)`` vector of low-level FAP values at weight 1 (index = FAP number, in the
FAP's own unit), read from ``autofdp/data/arkit.csv``: the ARKit rows list their FAPs, the Oculus
rows name the MPEG-4 viseme (FAP 1, ``autofdp/data/visemes.csv``) that each one is.

- **ARKit weights -> FAP values** is linear: ``values = weights @ A`` with ``A`` the ``(52, 69)``
  matrix of the ARKit rows (:func:`weights_to_faps`).
- **FAP values -> ARKit weights** is a bounded least-squares fit through the same matrix, weights
  in [0, 1] (:func:`faps_to_weights`, ``scipy.optimize.lsq_linear``). Some shapes are exact
  opposites in FAP space (jawLeft / jawRight, mouthLeft / mouthRight, eyeLookIn / eyeLookOut), so
  a FAP vector gives only their difference; a small ridge picks the answer with one of the two at
  zero, which is what a FAP stream made from ARKit weights through :func:`weights_to_faps` comes
  from whenever a take does not send both at once.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.optimize import lsq_linear

from autofdp.animate.fapstream import N_COLUMNS
from autofdp.animate.highlevel import load_profiles
from autofdp.resources import data_path, fap_table

#: Apple's 52 names in ARFaceAnchor.BlendShapeLocation's documented order (eyes, jaw, mouth,
#: brows, cheeks, nose, tongue); the table must hold exactly these.
ARKIT_NAMES = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft",
    "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft",
    "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight",
    "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)
#: The 15 Oculus (Meta) Lipsync visemes, in Meta's order.
OCULUS_NAMES = (
    "viseme_sil", "viseme_PP", "viseme_FF", "viseme_TH", "viseme_DD", "viseme_kk", "viseme_CH",
    "viseme_SS", "viseme_nn", "viseme_RR", "viseme_aa", "viseme_E", "viseme_I", "viseme_O",
    "viseme_U",
)
#: The eyeball FAPs (yaw l/r, pitch l/r).
EYE_FAPS = (23, 24, 25, 26)

#: Relative weight of the ridge of :func:`faps_to_weights` (see the module docstring): small
#: enough that a weight of a shape sent alone comes back within 1e-4 of itself.
RIDGE = 1e-4


@dataclass(frozen=True)
class Shape:
    """One row of ``arkit.csv``.

    Attributes
    ----------
    set : str
        ``"arkit"`` or ``"oculus"``.
    name : str
        Apple's or Meta's name.
    values : (69,) float64
        FAP values at weight 1 (index = FAP number).
    mpeg4 : int
        Oculus rows: the MPEG-4 viseme id (1-14) it is; 0 for viseme_sil and the ARKit rows.
    note : str
    """

    set: str
    name: str
    values: np.ndarray
    mpeg4: int
    note: str


class TableError(ValueError):
    """``arkit.csv`` is malformed (a broken install or a bad edit: a bug, not user input)."""


def parse_faps(text: str) -> np.ndarray:
    """``"3:1536 4+51:300"`` -> a ``(69,)`` vector of FAP values (FAPs not named are 0).

    Raises
    ------
    TableError
        A token that is not ``fap[+fap...]:value``, a FAP outside 3-68, or one named twice.
    """
    values = np.zeros(N_COLUMNS)
    seen: set[int] = set()
    for token in text.split():
        faps, sep, value = token.partition(":")
        try:
            numbers = [int(f) for f in faps.split("+")]
            number = float(value)
        except ValueError:
            raise TableError(f"bad FAP token {token!r}; expected fap[+fap]:value") from None
        if not sep or not np.isfinite(number):
            raise TableError(f"bad FAP token {token!r}; expected fap[+fap]:value")
        for fap in numbers:
            if not 3 <= fap <= 68 or fap in seen:
                raise TableError(f"FAP {fap} in {token!r} is outside 3-68 or given twice")
            seen.add(fap)
            values[fap] = number
    return values


@cache
def load_shapes() -> tuple[Shape, ...]:
    """Every row of ``autofdp/data/arkit.csv``: the 52 ARKit shapes, then the 15 visemes.

    Raises
    ------
    TableError
        When the file does not hold exactly :data:`ARKIT_NAMES` and :data:`OCULUS_NAMES`.
    """
    text = data_path("arkit.csv").read_text(encoding="utf-8")
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    visemes = load_profiles(kind="viseme")
    shapes = []
    for row in csv.DictReader(io.StringIO("\n".join(lines))):
        if row["set"] not in ("arkit", "oculus"):
            raise TableError(f"{row['name']}: set must be arkit or oculus, got {row['set']!r}")
        mpeg4 = int(row["mpeg4"]) if row["mpeg4"].strip() else 0
        if row["set"] == "oculus":
            if row["faps"].strip():
                raise TableError(f"{row['name']}: an Oculus row takes its FAPs from its viseme")
            values = visemes[mpeg4].astype(np.float64) if mpeg4 else np.zeros(N_COLUMNS)
        else:
            values = parse_faps(row["faps"])
        shapes.append(Shape(row["set"], row["name"], values, mpeg4, row["note"]))
    names = tuple(s.name for s in shapes)
    if names != ARKIT_NAMES + OCULUS_NAMES:
        raise TableError(f"arkit.csv must list the 52 ARKit names then the 15 visemes in order; "
                         f"differs at {set(names) ^ set(ARKIT_NAMES + OCULUS_NAMES) or 'order'}")
    return tuple(shapes)


@cache
def arkit_matrix() -> np.ndarray:
    """``(52, 69)`` float64: row i is ARKit shape :data:`ARKIT_NAMES` [i] at weight 1."""
    matrix = np.stack([s.values for s in load_shapes() if s.set == "arkit"])
    matrix.flags.writeable = False
    return matrix


def weights_to_faps(weights: np.ndarray) -> np.ndarray:
    """ARKit weights ``(f, 52)`` (:data:`ARKIT_NAMES` order) -> FAP values ``(f, 69)``."""
    weights = np.asarray(weights, np.float64)
    return weights @ arkit_matrix()


def fap_scale() -> np.ndarray:
    """``(69,)``: what one unit of each FAP is worth in the fit of :func:`faps_to_weights`.

    A translational FAP unit is 1/1024 of its reference distance and an angle's is 1e-5 rad; both
    are put in "reference distances" (a radian of eyeball turn moves the pupil about one eyeball
    radius, a fifth of ES0, which is taken as 1: the gaze then counts about as much as the lids).
    """
    scale = np.zeros(N_COLUMNS)
    for fap, row in fap_table().items():
        if fap >= 3:
            scale[fap] = 1e-5 if row["unit"] == "AU" else 1.0 / 1024.0
    return scale


def faps_to_weights(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FAP values ``(f, 69)`` -> the ARKit weights in [0, 1] that reproduce them best.

    Each frame solves ``min |S (w A - v)|^2 + RIDGE |w|^2`` over ``0 <= w <= 1`` (bounded-variable
    least squares), ``S`` = :func:`fap_scale`. FAPs no ARKit shape uses (the head, the ears...)
    are left out of the fit; the head goes to Live Link Face's own columns
    (:mod:`autofdp.animate.livelink`).

    Returns
    -------
    weights : (f, 52) float64
        In :data:`ARKIT_NAMES` order.
    residual : (f,) float64
        ``|S (w A - v)|`` over the fitted FAPs per frame, in reference distances (0 when the
        frame is an ARKit combination that is not an opposite pair sent at once).
    """
    values = np.atleast_2d(np.asarray(values, np.float64))
    matrix = arkit_matrix()
    used = np.flatnonzero(np.abs(matrix).sum(axis=0) > 0)
    scale = fap_scale()[used]
    design = (matrix[:, used] * scale).T  # (fitted FAPs, 52)
    ridge = np.sqrt(RIDGE) * np.linalg.norm(design, axis=0).mean()
    system = np.vstack([design, ridge * np.eye(design.shape[1])])
    weights = np.zeros((len(values), design.shape[1]))
    residual = np.zeros(len(values))
    target = values[:, used] * scale
    pad = np.zeros(design.shape[1])
    for k, frame in enumerate(target):
        if not frame.any():
            continue
        result = lsq_linear(system, np.concatenate([frame, pad]), bounds=(0.0, 1.0),
                            method="bvls")
        weights[k] = result.x
        residual[k] = np.linalg.norm(design @ result.x - frame)
    return weights, residual
