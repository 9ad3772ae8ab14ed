"""The labelling's self-check: does what was labelled look like a face, seen from the front?

Pure functions over the labelled points (the rig's ``fdp``, ``frame`` and ``fapu``) and what the
labeller knows besides (how far each point's views disagreed, the head's vertices). Each check
that fails gives a :class:`Doubt` (a code, a one-line message, the FDPs concerned); the rig lists
them in ``labelling.doubts`` and ``autofdp label`` exits with status 4.

Everything is measured in the face frame (x = the face's left, y up, z out of the face) in units
of ES0, so that nothing depends on the file's orientation or units. The thresholds sit between
what the corpus meshes give (the scans, ICT, MakeHuman, the MediaPipe faces and the bundled face,
plainly and in the invariance tests' rotations with ``--auto-orient``) and what labellings with
points off their features give (a stylized monkey head labelled on the side of its head and an
ear: the table in docs/notes/stylized_heads.md has the figures); each constant says where it
sits and why.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np

from autofdp.fapu import FaceFrame
from autofdp.resources import fdp_points, read_table


@dataclass(frozen=True)
class Doubt:
    """One reason to doubt a labelling.

    Attributes
    ----------
    code : str
        What failed: one of :data:`DOUBT_CODES` (``mirror``, ``order``, ``proportions``,
        ``lips``, ``ears``, ``chin``, ``jaw``, ``skull``, ``front``, ``symmetry``, ``views``,
        ``confidence`` or ``hint``).
    message : str
        One line for the user: what is wrong and what to do.
    fdps : tuple of str
        The feature points concerned (may be empty for the whole face).
    """

    code: str
    message: str
    fdps: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        """The rig's ``labelling.doubts`` entry."""
        return {"code": self.code, "message": self.message, "fdps": list(self.fdps)}


#: Doubt codes a rig may hold.
DOUBT_CODES = ("mirror", "order", "proportions", "lips", "ears", "chin", "jaw", "skull",
               "front", "symmetry",
               "views", "confidence", "hint")


@cache
def mirror_pairs() -> tuple[tuple[str, str], ...]:
    """(left, right) FDP pairs mirrored about the face's plane (``fdp_mirror.csv``)."""
    return tuple((row["left"], row["right"]) for row in read_table("fdp_mirror.csv"))


#: Points the detector places (landmarks, refined or not); ears, skull, tongue and the head
#: pivot come from the geometry alone and are judged by their own rules, not these checks.
def landmark_points(rig: Mapping) -> list[str]:
    return [i for i, e in rig["fdp"].items()
            if not i.startswith(("6.", "7.", "10.", "11.4", "11.5", "11.6"))
            and e.get("source", "auto") == "auto"]


def face_points(rig: Mapping) -> dict[str, np.ndarray]:
    """The rig's FDP positions in the face frame, in ES0: ``{fdp: (3,)}``."""
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    ids = list(rig["fdp"])
    p = frame.to_face(np.array([rig["fdp"][i]["position"] for i in ids], float)) / es0
    return dict(zip(ids, p, strict=True))


# ----------------------------------------------------------------------------- measures


def mirror_residuals(points: Mapping[str, np.ndarray], ids: set[str]) -> dict[str, float]:
    """Per mirror pair in ``ids``: how far the right point is from the left one's mirror image.

    The plane is x = c, c the median of the pairs' midpoints' x (the frame's origin is between
    the pupils, which are off the plane by however unevenly they were placed). ES0 units.
    """
    pairs = [(a, b) for a, b in mirror_pairs() if a in ids and b in ids]
    if not pairs:
        return {}
    left = np.stack([points[a] for a, _ in pairs])
    right = np.stack([points[b] for _, b in pairs])
    c = float(np.median(0.5 * (left[:, 0] + right[:, 0])))
    mirrored = right * np.array([-1.0, 1.0, 1.0]) + np.array([2 * c, 0.0, 0.0])
    residual = np.linalg.norm(left - mirrored, axis=1)
    return {f"{a}/{b}": float(r) for (a, b), r in zip(pairs, residual, strict=True)}


def face_samples(vertices: np.ndarray, plane_x: float, count: int = 4000) -> np.ndarray:
    """Vertices ``(k, 3)`` of the front of the face, face frame in ES0, for the symmetry test.

    Those within 1.2 ES0 of the plane of symmetry and from 1.6 ES0 below the pupils to 0.8
    above them (the eyes, nose and mouth of any face), in front of the pupils' depth less
    1 ES0; at most ``count`` of them, evenly spaced in the file's order.
    """
    v = np.asarray(vertices, float)
    box = ((np.abs(v[:, 0] - plane_x) < 1.2) & (v[:, 1] > -1.6) & (v[:, 1] < 0.8)
           & (v[:, 2] > -1.0))
    picked = np.flatnonzero(box)
    if len(picked) > count:
        picked = picked[np.linspace(0, len(picked) - 1, count).astype(int)]
    return v[picked]


def mirror_images(samples: np.ndarray, plane_x: float) -> np.ndarray:
    """``samples (k, 3)`` reflected about the plane x = ``plane_x``."""
    return samples * np.array([-1.0, 1.0, 1.0]) + np.array([2 * plane_x, 0.0, 0.0])


def head_asymmetry(samples: np.ndarray, mirrored_on_surface: np.ndarray) -> float:
    """Median distance from the mirror images of the face's samples to the surface (ES0).

    ``samples (k, 3)`` from :func:`face_samples`, ``mirrored_on_surface (k, 3)`` the surface
    points closest to their mirror images (:func:`mirror_images`), face frame in ES0. A face
    labelled on its front has the head's plane of symmetry for its own: the images land on
    the surface; one fitted to the side of a head does not.
    """
    if len(samples) < 8:
        return 0.0
    return float(np.median(np.linalg.norm(mirrored_on_surface - samples, axis=1)))


def plane_of_symmetry(points: Mapping[str, np.ndarray], ids: set[str]) -> float:
    """x of the face's plane of symmetry (ES0): the median of the mirror pairs' midpoints."""
    pairs = [(a, b) for a, b in mirror_pairs() if a in ids and b in ids]
    if not pairs:
        return 0.0
    return float(np.median([0.5 * (points[a][0] + points[b][0]) for a, b in pairs]))


# ----------------------------------------------------------------------------- thresholds

#: A mirror pair's residual (ES0) above which the pair is named. The corpus's worst pair is
#: the Lee Perry-Smith scan's outer eye corners (0.25: a real face, shut eyes, asymmetric);
#: the others' worst stay under 0.1 (the jaw and chin corners). The monkey labelled on the
#: side of its head: 4.0 (11.3/11.2), and most pairs above 0.5. 0.45 leaves the scan 1.8x.
MIRROR_PAIR_LIMIT = 0.45

#: Median residual over all landmark pairs (ES0): the corpus 0.008-0.032 (the scan highest),
#: the side-of-head labelling 0.81. 0.12 is four times the scan's.
MIRROR_MEDIAN_LIMIT = 0.12

#: Ratios to ES0 that a face may have. The corpus: ENS0 0.75-0.85, MW0 0.77-1.08 (the bundled
#: face smiles), MNS0 0.15-0.36 (0.15: the smile's parted lips; MakeHuman upright 0.16). Stylized
#: heads get room on both sides (big cartoon eyes make the others small; a snout makes them
#: large); the side-of-head labelling has MNS0 1.05 (its "mouth" far below its "nose"). MW0
#: from 0.2: Suzanne's round mouth hole is 0.24-0.27 ES0 wide between its ends (the five
#: points the shape gives, :mod:`autofdp.label.geometry_hints`; 0.31 with hand-picked hints);
#: both corners on one point (a collapsed mouth) stays far below. MNS0 from 0.05: on a snout the
#: nose's bottom sits just above the lips in the face frame, which tilts along the snout (the
#: goat: 0.090 with hand-picked hints, 0.079 from its shape's five points).
PROPORTIONS = {"ENS0": (0.25, 2.5), "MW0": (0.2, 2.5), "MNS0": (0.05, 0.9)}

#: How far down the nose tip sits from the pupils toward the mouth corners, as a share of the
#: pupils-to-corners height in the face frame: at least this. The corpus 0.51-0.60 (the scan
#: lowest), the goat's snout 0.72, Suzanne 0.43, assimp's mannequin and Sydney 0.73 and 0.57;
#: the Irrlicht dwarf labelled from its shape with its "eyes" on its horns' bases, its "nose"
#: on its helmet's brim between them: 0.33 (exit 0 before this check, every point off its
#: feature). 0.38 sits between the dwarf and Suzanne (a nose this high is on the brow).
NOSE_TIP_DROP = 0.38

#: Median distance (ES0) from the mirror images of the face's vertices to the surface: the
#: corpus 0.003-0.018 (the scan highest), the monkey labelled on the side of its head 0.41.
#: 0.08 is four times the scan's.
HEAD_ASYMMETRY_LIMIT = 0.08

#: Views: a landmark point whose views disagree by more than this (ES0, the consensus's
#: median distance) is unsure. The corpus: median 0.015-0.024, 90th percentile at most 0.042,
#: none above 0.06; the monkey's side of the head: median 0.11.
VIEW_SPREAD_LIMIT = 0.06

#: Share of landmark points over :data:`VIEW_SPREAD_LIMIT` that makes the whole face doubtful:
#: the corpus 0 %, the monkey's side of the head 58 %.
VIEW_SPREAD_SHARE = 0.25

#: Median confidence of the landmark points below which the detector was not sure of the face:
#: the corpus 0.70-0.81 (MakeHuman lowest); the monkey's side of the head 0.21, the issue's
#: koala in a three-quarter view 0.35.
CONFIDENCE_LIMIT = 0.45


#: The lips' points run between the mouth corners, in front of them: a lip point (2.2-2.9,
#: 8.1, 8.2, 8.5-8.10) more than this many ES0 outside the corners (across the face) or behind
#: them (along its depth) is not on the lips. Corpus, goat, Suzannes, assimp's mannequin and
#: Sydney: at most 0.07 outside and 0.10 behind; the Wuson bison's lips traced along its
#: open snout's gape: 0.47 outside, 1.31 behind (on its cheeks).
LIP_SPAN_LIMIT = 0.3

#: The lips' points that :func:`_check_lips` looks at.
LIP_POINTS = ("2.2", "2.3", "2.4", "2.5", "2.6", "2.7", "2.8", "2.9", "8.1", "8.2", "8.5",
              "8.6", "8.7", "8.8", "8.9", "8.10")


#: The ears are on the head: an ear point (10.1-10.10) farther than this many ES0 from the
#: nearer pupil is beyond it (a whole body's shoulders). Corpus, Suzannes, assimp's mannequin
#: and Sydney: at most 2.42 (Sydney; ICT 2.01, Lee Perry-Smith 2.27, Suzanne 2.36); the Wuson
#: bison's ear search, reaching its shoulders: 2.58-3.22.
EAR_REACH_LIMIT = 2.7

#: The lower lip sits under the upper one: the lower lip's middle (the front of 8.2 and 2.3)
#: more than this many ES0 behind the upper lip's 8.1 (along the face's depth) is not on the
#: lower lip. Corpus, goat, Suzannes, assimp's mannequin and Sydney: at most 0.11 (the goat,
#: the MediaPipe faces); the Wuson bison, whose muzzle overhangs its lower jaw: 0.27 with the
#: lower lip on the jaw's front (by eye), 0.54 traced by its mouth corners under the muzzle.
LOWER_LIP_SETBACK_LIMIT = 0.4

#: The chin is on the face's profile below the lower lip: the midline seen from in front,
#: from 8.2's height down to 2.1's, runs on one surface. A step back between two rays
#: :data:`PROFILE_STEP` apart larger than this (ES0) is a break: the rays leave the lower jaw
#: for something hanging behind it. Corpus, goat, Suzannes, mannequin, Sydney: at most 0.08
#: (MakeHuman); the Wuson bison with its chin on its hanging dewlap: 0.34 from the lower
#: jaw's front onto the dewlap, 0.50 from its muzzle onto its jaw with the lower lip left by
#: the corners under the muzzle.
PROFILE_BREAK_LIMIT = 0.25

#: Height between the rays of the chin's profile (ES0).
PROFILE_STEP = 0.02

#: The jaw's corner is the jaw's widest point at its height: behind it the neck is no wider
#: than the jaw (it bulges at most as far, below the ears). A jaw corner 2.13/2.14 where the
#: head, at the corner's height within :data:`JAW_WIDENING_REACH` behind it, reaches more than
#: this many ES0 farther out sideways than the corner is not on the jaw but on a cheek in front
#: of a broad neck. Corpus, goat, Suzannes, assimp's mannequin and Sydney: at most 0.32 (the
#: bundled face, whose mask widens toward its ears; Lee Perry-Smith 0.12, the mannequin 0.18,
#: the others under 0.04); the Wuson bison's jaw corners on its cheek at the mouth's height,
#: its neck and shoulders behind: 0.94. 0.55 sits 1.7x from both.
JAW_WIDENING_LIMIT = 0.55

#: How far behind a jaw corner (ES0, along the face's depth) :data:`JAW_WIDENING_LIMIT` looks,
#: and the step between its rays.
JAW_WIDENING_REACH, JAW_WIDENING_STEP = 1.5, 0.05

#: The jaw corners, each with its side (+1 the face's left).
JAW_CORNERS = {"2.13": 1.0, "2.14": -1.0}

#: The skull's points are on the head: the top of the head 11.4 and its back 11.6 farther
#: than these many ES0 from the pupils' middle are beyond it (on a whole body's back). Corpus,
#: goat, Suzannes, assimp's mannequin: at most 2.75 and 3.30 (Lee Perry-Smith; ICT 2.36 and
#: 2.70); the Wuson bison's, on the hump of its back and at the back of its body: 4.17 and
#: 6.44. Each limit sits about 1.25x from both.
SKULL_REACH_LIMIT = {"11.4": 3.4, "11.6": 4.2}

#: The face is seen from in front: a landmark point is seen when a ray cast along the face's
#: -z from in front of every point, through the point's x and y, first meets the surface no
#: more than :data:`FRONT_TOLERANCE` ES0 in front of it. The share seen must be at least
#: :data:`FRONT_SEEN_SHARE`. Corpus, goat, Suzanne: 0.79-1.00 (the goat lowest: its mouth under
#: the snout; ICT, LPS, MakeHuman 0.92-0.95, the eyelids' and lips' inner points hidden);
#: Panda3D's low-poly walking panda's head (``models/panda-model.egg.pz``, labelled on its
#: features from its shape): 0.73, its gape's lips and corners under the snout;
#: Panda3D's sample panda (``models/panda.egg.pz``, its head cut at the neck) labelled from five
#: points its shape gave (the "mouth" on its hat's band above the eyes, the "nose tip" on its
#: neck's cut), the face frame looking up into its neck: 0.05 (exit 0 before this check, every
#: point off its feature, the other checks silent: the points are a face in their own frame).
#: 0.5 sits 1.5x under the walking panda, 10x over the sample panda's.
FRONT_TOLERANCE, FRONT_SEEN_SHARE = 0.05, 0.5

#: The ear points that :func:`_check_ears` looks at.
EAR_POINTS = tuple(f"10.{k}" for k in range(1, 11))

#: The head's top seen from above: rays cast down along the face's -y every
#: :data:`CROWN_STEP` ES0, across x in :data:`CROWN_XS` and along z from
#: :data:`CROWN_REACH` behind the outer eye corners' depth to :data:`CROWN_AHEAD` in front.
CROWN_STEP, CROWN_REACH, CROWN_AHEAD = 0.05, 2.6, 0.6
CROWN_XS = np.round(np.arange(-2.5, 2.5 + 1e-9, CROWN_STEP), 6)

#: An ear that stands on the top of the head (an animal's): seen from above, on one side of
#: the face's plane (more than :data:`CROWN_OFF_MIDLINE` ES0 from it), the head's top rises
#: more than :data:`CROWN_EAR_RISE` ES0 above the lowest top between it and the plane at the
#: same depth. When every ear point on that side is more than :data:`CROWN_EAR_BELOW` ES0
#: under that rise's top, they are not on the ear: the side search (``head_points``) put them
#: on the side of the head, on its cheek. ICT, Lee Perry-Smith, MakeHuman, the bundled face,
#: assimp's mannequin (each head's top a dome, falling from the plane outward at every depth,
#: plainly and with ``--auto-orient``): 0.00; Suzanne, the goat and the MediaPipe faces have no
#: skull more than :data:`CROWN_SKULL` above the pupils (not measured; the goat and MediaPipe
#: have no ear points). Panda3D's low-poly walking panda (``models/panda-model.egg.pz``), its
#: ears on top of its head 1.0 ES0 out from the plane: 0.48 / 0.50, its ear points on its
#: cheeks (at most 0.48 ES0 above the pupils) 1.9 under the ears' tops (exit 0 and no doubt
#: before this check). OpenArena's merman, its fins standing up beside its crown: 1.15 / 1.26
#: (no ear points placed: no doubt). 0.25 sits halfway between.
CROWN_OFF_MIDLINE, CROWN_EAR_RISE, CROWN_EAR_BELOW = 0.5, 0.25, 1.0

#: Where the top on the face's plane is the skull's: more than this many ES0 above the pupils.
#: Between neighbouring rays down, a step up or down of more than :data:`CROWN_JUMP` ES0 is
#: off the head's top (past the skull's side down onto the shoulders, an ear sticking out
#: beyond it): the top is followed out from the plane to there.
CROWN_SKULL, CROWN_JUMP = 1.0, 0.3


def check_labelling(
    rig: Mapping,
    *,
    spread: Mapping[str, float] | None = None,
    asymmetry: float | None = None,
    chin_profile: np.ndarray | None = None,
    jaw_widths: Mapping[str, np.ndarray] | None = None,
    front_depths: Mapping[str, float] | None = None,
    crown: np.ndarray | None = None,
) -> list[Doubt]:
    """Every doubt about a labelled rig (empty when none).

    Parameters
    ----------
    rig : dict
        The rig (``fdp``, ``frame``, ``fapu``), positions in mesh coordinates.
    spread : dict of FDP id to float, optional
        How far the views disagreed on each point (the consensus's median distance), ES0.
    asymmetry : float, optional
        :func:`head_asymmetry` of the face, ES0.
    chin_profile : (k,) float, optional
        The face's depth (z, ES0) seen from in front along the midline, from 8.2's height
        down to 2.1's every :data:`PROFILE_STEP` (-inf where a ray missed):
        :func:`profile_break`.
    jaw_widths : dict of FDP id to (k,) float, optional
        Per jaw corner (:data:`JAW_CORNERS`), how far out sideways (ES0, on the corner's side)
        the head reaches at the corner's height, every :data:`JAW_WIDENING_STEP` from the
        corner's depth back :data:`JAW_WIDENING_REACH` (nan where a ray missed):
        :func:`jaw_widening`.
    front_depths : dict of FDP id to float, optional
        Per landmark point, the depth (z, ES0) where a ray cast along -z from in front of the
        face through its x and y first met the surface (-inf where it missed):
        :func:`front_hidden`.
    crown : (len(CROWN_XS), k) float, optional
        The head's top seen from above (:data:`CROWN_STEP`): y (ES0, face frame) where rays
        cast down met the head, rows across x (:data:`CROWN_XS`), columns along z from
        :data:`CROWN_REACH` behind the outer eye corners' depth forward; nan where a ray
        missed: :func:`ears_on_top`.
    """
    points = face_points(rig)
    ids = set(landmark_points(rig))
    doubts: list[Doubt] = []
    for check in (_check_order, _check_mirror, _check_proportions, _check_lips, _check_ears,
                  _check_skull, _check_confidence):
        doubt = check(rig, points, ids)
        if doubt is not None:
            doubts.append(doubt)
    if spread:
        doubt = _check_views(spread, ids)
        if doubt is not None:
            doubts.append(doubt)
    if chin_profile is not None and profile_break(chin_profile) > PROFILE_BREAK_LIMIT:
        doubts.append(Doubt(
            "chin", f"the profile from the lower lip down to the chin breaks (a step back of "
            f"{profile_break(chin_profile):.2f} ES0 > {PROFILE_BREAK_LIMIT}): the lower lip or "
            "the chin is not on the lower jaw", ("8.2", "2.1")))
    if jaw_widths:
        doubt = _check_jaw(points, jaw_widths)
        if doubt is not None:
            doubts.append(doubt)
    if front_depths:
        doubt = _check_front(points, front_depths, ids)
        if doubt is not None:
            doubts.append(doubt)
    if crown is not None:
        doubt = _check_ears_on_top(points, crown)
        if doubt is not None:
            doubts.append(doubt)
    if asymmetry is not None and asymmetry > HEAD_ASYMMETRY_LIMIT:
        doubts.append(Doubt(
            "symmetry", f"the face's plane of symmetry is not the head's (mirror distance "
            f"{asymmetry:.2f} ES0 > {HEAD_ASYMMETRY_LIMIT}): the face may be labelled on the "
            "side of the head", tuple(sorted(ids & {"3.5", "3.6", "9.3", "8.3", "8.4"},
                                             key=_sort_key))))
    return doubts


def _check_order(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]) -> Doubt | None:
    """Pupils above the nose tip above the mouth above the chin; left on the left."""
    wrong: list[str] = []
    order = [("3.5", "3.6"), ("9.3",), ("8.1", "8.2", "2.2", "2.3"), ("2.1",)]
    heights = [(group, np.mean([p[i][1] for i in group if i in p]))
               for group in order if any(i in p for i in group)]
    for (upper, y_up), (lower, y_low) in zip(heights, heights[1:], strict=False):
        if not y_up > y_low:
            wrong += [*upper, *lower]
    plane = plane_of_symmetry(p, ids)
    for i in ids:
        side = fdp_points().get(i, {}).get("side")
        if side in ("L", "R") and (p[i][0] - plane) * (1 if side == "L" else -1) < 0:
            if i in ("3.5", "3.6", "3.7", "3.12", "8.3", "8.4", "4.5", "4.6"):
                wrong.append(i)
    if not wrong:
        return None
    wrong = sorted(set(wrong), key=_sort_key)
    return Doubt("order", "the features are not in a face's order (pupils above the nose tip "
                 "above the mouth above the chin, left on the left): " + " ".join(wrong),
                 tuple(wrong))


def _check_mirror(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]) -> Doubt | None:
    residual = mirror_residuals(p, ids)
    if not residual:
        return None
    values = np.array(list(residual.values()))
    bad = {k: v for k, v in residual.items() if v > MIRROR_PAIR_LIMIT}
    median = float(np.median(values))
    if not bad and median <= MIRROR_MEDIAN_LIMIT:
        return None
    worst = sorted(bad or residual, key=lambda k: -residual[k])[:6]
    fdps = tuple(sorted({i for k in worst for i in k.split("/")}, key=_sort_key))
    return Doubt("mirror", f"left and right points do not mirror each other (median "
                 f"{median:.2f} ES0; worst " + ", ".join(f"{k} {residual[k]:.2f}" for k in worst)
                 + ")", fdps)


_FAPU_POINTS = {"ENS0": ("3.5", "3.6", "9.15"), "MW0": ("8.3", "8.4"),
                "MNS0": ("9.15", "2.2"), "nose tip drop": ("3.5", "3.6", "9.3", "8.3", "8.4")}


def _check_proportions(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]
                       ) -> Doubt | None:
    fapu = rig["fapu"]
    es0 = float(fapu["ES0"])
    off = []
    for key, (low, high) in PROPORTIONS.items():
        ratio = float(fapu[key]) / es0
        if not low <= ratio <= high:
            off.append((key, ratio, low, high))
    drop = nose_tip_drop(p)
    if drop is not None and drop < NOSE_TIP_DROP:
        off.append(("nose tip drop", drop, NOSE_TIP_DROP, None))
    if not off:
        return None
    fdps = tuple(sorted({i for key, *_ in off for i in _FAPU_POINTS[key]}, key=_sort_key))
    return Doubt("proportions", "the face's proportions are outside any face's: " + ", ".join(
        f"{key}/ES0 = {r:.2f} (expected {lo:g}-{hi:g})" if hi is not None else
        f"the nose tip {r:.2f} of the way down from the eyes to the mouth (expected at least "
        f"{lo:g}: a nose tip this high is on the brow)" for key, r, lo, hi in off), fdps)


def lips_off_corners(p: Mapping[str, np.ndarray]) -> dict[str, float]:
    """How far each lip point (:data:`LIP_POINTS`) lies outside the mouth corners 8.3/8.4
    across the face (x) or behind them (-z), the larger, ES0 (``p`` from :func:`face_points`:
    face frame in ES0); empty without the corners."""
    if not {"8.3", "8.4"} <= set(p):
        return {}
    low, high = sorted((p["8.3"][0], p["8.4"][0]))
    depth = 0.5 * (p["8.3"][2] + p["8.4"][2])
    return {i: float(max(low - p[i][0], p[i][0] - high, depth - p[i][2]))
            for i in LIP_POINTS if i in p}


def lower_lip_setback(p: Mapping[str, np.ndarray]) -> float | None:
    """How far the lower lip's middle (the front of its outer and inner points 8.2 and 2.3)
    lies behind the upper lip's 8.1 along the face's depth, ES0 (``p`` from
    :func:`face_points`: face frame in ES0, z out of the face); None without 8.1 and 8.2."""
    if not {"8.1", "8.2"} <= set(p):
        return None
    lower = max(p["8.2"][2], p["2.3"][2]) if "2.3" in p else p["8.2"][2]
    return float(p["8.1"][2] - lower)


def profile_break(depths: np.ndarray) -> float:
    """The largest step back (ES0) between successive depths ``(k,)`` of a profile going down
    (z out of the face, -inf where nothing was hit); 0 for fewer than two."""
    z = np.asarray(depths, float)
    if len(z) < 2:
        return 0.0
    with np.errstate(invalid="ignore"):
        step = z[:-1] - z[1:]
    # A miss after a hit is a break (inf); two misses in a row are not a new one (nan).
    return float(np.max(np.where(np.isnan(step), 0.0, step)))


def _check_lips(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]) -> Doubt | None:
    off = {i: v for i, v in lips_off_corners(p).items() if v > LIP_SPAN_LIMIT}
    setback = lower_lip_setback(p)
    if not off and not (setback is not None and setback > LOWER_LIP_SETBACK_LIMIT):
        return None
    reasons = []
    if off:
        worst = max(off, key=off.get)
        reasons.append(f"lip points lie outside or behind the mouth corners (worst {worst} "
                       f"{off[worst]:.2f} ES0 > {LIP_SPAN_LIMIT}): the lips are not between "
                       "them: " + " ".join(sorted(off, key=_sort_key)))
    if setback is not None and setback > LOWER_LIP_SETBACK_LIMIT:
        off.update({i: setback for i in ("8.2", "2.3") if i in p})
        reasons.append(f"the lower lip's middle lies {setback:.2f} ES0 behind the upper lip 8.1 "
                       f"(> {LOWER_LIP_SETBACK_LIMIT}): it is not on the lower lip")
    fdps = tuple(sorted(off, key=_sort_key))
    return Doubt("lips", "; ".join(reasons), fdps)


def ears_from_pupils(p: Mapping[str, np.ndarray]) -> dict[str, float]:
    """How far each ear point (:data:`EAR_POINTS`) lies from the nearer pupil 3.5/3.6, ES0
    (``p`` from :func:`face_points`: face frame in ES0); empty without the pupils."""
    if not {"3.5", "3.6"} <= set(p):
        return {}
    pupils = np.stack([p["3.5"], p["3.6"]])
    return {i: float(np.linalg.norm(pupils - p[i], axis=1).min()) for i in EAR_POINTS if i in p}


def _check_ears(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]) -> Doubt | None:
    off = {i: v for i, v in ears_from_pupils(p).items() if v > EAR_REACH_LIMIT}
    if not off:
        return None
    fdps = tuple(sorted(off, key=_sort_key))
    worst = max(off, key=off.get)
    return Doubt("ears", f"ear points lie beyond the head (worst {worst} {off[worst]:.2f} ES0 "
                 f"from the nearer pupil > {EAR_REACH_LIMIT}): " + " ".join(fdps), fdps)


def ears_on_top(crown: np.ndarray) -> dict[float, tuple[float, float, float]]:
    """Per side (+1 the face's left, -1 its right), how far the head's top seen from above
    (``crown`` as :func:`check_labelling`'s) rises, at its highest off the face's plane (more
    than :data:`CROWN_OFF_MIDLINE` ES0 from it), above the lowest top between it and the plane
    at the same depth: ``(rise, x, y)``, ES0, with where it is and how high its top is (a
    dome, falling from the plane outward: 0). Only at depths where the top on the plane is
    the skull's (more than :data:`CROWN_SKULL` ES0 above the pupils: behind a head cut open
    at its back, or a mask, the rays fall inside); a gap (rays that missed) or a jump
    (:data:`CROWN_JUMP`) ends a side."""
    crown = np.asarray(crown, float)
    middle = int(np.argmin(np.abs(CROWN_XS)))
    skull = np.nan_to_num(crown[middle], nan=-np.inf) > CROWN_SKULL
    out = {}
    for side in (1.0, -1.0):
        rows = np.arange(middle, len(CROWN_XS)) if side > 0 else np.arange(middle, -1, -1)
        h = crown[rows][:, skull]
        # Connected to the plane's top: rows out to the first miss or jump at each depth.
        step = np.abs(np.diff(h, axis=0, prepend=h[:1]))
        reached = np.cumprod(np.isfinite(h) & (np.nan_to_num(step, nan=np.inf) <= CROWN_JUMP),
                             axis=0).astype(bool)
        low = np.minimum.accumulate(np.where(reached, h, np.inf), axis=0)
        off = (side * CROWN_XS[rows] > CROWN_OFF_MIDLINE)[:, None]
        rise = np.where(reached & off, h - low, -np.inf)
        if not np.isfinite(rise).any():
            continue
        i, j = np.unravel_index(int(np.argmax(rise)), rise.shape)
        out[side] = (float(rise[i, j]), float(CROWN_XS[rows[i]]), float(h[i, j]))
    return out


def ears_off_their_tops(p: Mapping[str, np.ndarray], crown: np.ndarray
                        ) -> dict[float, tuple[float, float, float, list[str]]]:
    """The sides whose ears stand on the head's top (:func:`ears_on_top`, a rise over
    :data:`CROWN_EAR_RISE`) while every ear point of the side is more than
    :data:`CROWN_EAR_BELOW` ES0 under the ear's top: ``{side: (rise, x, top, ear points)}``
    (``p`` face frame in ES0, as :func:`face_points`)."""
    out = {}
    for side, (rise, x, top) in ears_on_top(crown).items():
        ids = [i for i in (EAR_POINTS[0::2] if side > 0 else EAR_POINTS[1::2]) if i in p]
        if rise > CROWN_EAR_RISE and ids and all(p[i][1] < top - CROWN_EAR_BELOW for i in ids):
            out[side] = (rise, x, top, ids)
    return out


def _check_ears_on_top(p: Mapping[str, np.ndarray], crown: np.ndarray) -> Doubt | None:
    off, worst = [], ""
    for rise, x, top, ids in ears_off_their_tops(p, crown).values():
        off += ids
        worst = worst or (f"{rise:.2f} ES0 at x {x:+.2f} to {top:.2f} above the pupils, "
                          f"the ear points at most {max(p[i][1] for i in ids):.2f}")
    if not off:
        return None
    fdps = tuple(sorted(off, key=_sort_key))
    return Doubt("ears", f"the ears stand on the top of the head (rising {worst}; > "
                 f"{CROWN_EAR_RISE}): the ear points are on its cheeks: " + " ".join(fdps), fdps)


def skull_from_eyes(p: Mapping[str, np.ndarray]) -> dict[str, float]:
    """How far each skull point (:data:`SKULL_REACH_LIMIT`'s) lies from the pupils' middle,
    ES0 (``p`` from :func:`face_points`: face frame in ES0); empty without the pupils."""
    if not {"3.5", "3.6"} <= set(p):
        return {}
    middle = 0.5 * (p["3.5"] + p["3.6"])
    return {i: float(np.linalg.norm(p[i] - middle)) for i in SKULL_REACH_LIMIT if i in p}


def _check_skull(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]) -> Doubt | None:
    off = {i: v for i, v in skull_from_eyes(p).items() if v > SKULL_REACH_LIMIT[i]}
    if not off:
        return None
    fdps = tuple(sorted(off, key=_sort_key))
    return Doubt("skull", "the skull's points lie beyond the head (" + ", ".join(
        f"{i} {off[i]:.2f} ES0 from the pupils' middle > {SKULL_REACH_LIMIT[i]}" for i in fdps)
        + ")", fdps)


def jaw_widening(p: Mapping[str, np.ndarray], widths: Mapping[str, np.ndarray]
                 ) -> dict[str, float]:
    """How much farther out sideways than each jaw corner the head reaches behind it, ES0.

    ``p`` from :func:`face_points` (face frame in ES0); ``widths`` as
    :func:`check_labelling`'s ``jaw_widths``. 0 where no ray behind the corner met the head.
    """
    out = {}
    for fdp, side in JAW_CORNERS.items():
        if fdp in p and fdp in widths and np.isfinite(widths[fdp]).any():
            out[fdp] = max(0.0, float(np.nanmax(widths[fdp]) - side * p[fdp][0]))
    return out


def _check_jaw(p: Mapping[str, np.ndarray], widths: Mapping[str, np.ndarray]) -> Doubt | None:
    off = {i: v for i, v in jaw_widening(p, widths).items() if v > JAW_WIDENING_LIMIT}
    if not off:
        return None
    worst = max(off, key=off.get)
    fdps = tuple(sorted(off, key=_sort_key))
    return Doubt("jaw", f"the head behind the jaw corners reaches farther out than they do "
                 f"(worst {worst} {off[worst]:.2f} ES0 > {JAW_WIDENING_LIMIT}, within "
                 f"{JAW_WIDENING_REACH} ES0 behind): they are not on the jaw's corner: "
                 + " ".join(fdps), fdps)


def front_hidden(p: Mapping[str, np.ndarray], depths: Mapping[str, float]) -> list[str]:
    """The points of ``depths`` that something in front of them hides (``p`` face frame in
    ES0, ``depths`` as :func:`check_labelling`'s ``front_depths``): the surface seen from in
    front along the point's ray is more than :data:`FRONT_TOLERANCE` ES0 in front of it."""
    return sorted((i for i, z in depths.items() if i in p and z > p[i][2] + FRONT_TOLERANCE),
                  key=_sort_key)


def _check_front(p: Mapping[str, np.ndarray], depths: Mapping[str, float], ids: set[str]
                 ) -> Doubt | None:
    looked = {i: z for i, z in depths.items() if i in ids and i in p}
    if not looked:
        return None
    hidden = front_hidden(p, looked)
    seen = 1.0 - len(hidden) / len(looked)
    if seen >= FRONT_SEEN_SHARE:
        return None
    return Doubt("front", f"the face is not seen from in front: {len(hidden)} of {len(looked)} "
                 f"points are behind the surface seen from the face's front (seen "
                 f"{seen:.2f} < {FRONT_SEEN_SHARE}): the face may be labelled looking into or "
                 "out of the head", tuple(hidden))


def nose_tip_drop(p: Mapping[str, np.ndarray]) -> float | None:
    """How far down from the pupils toward the mouth corners the nose tip 9.3 is, as a share
    of their height difference (``p`` from :func:`face_points`: face frame, y up); None
    without the points or when the corners are not below the pupils (the order check's)."""
    if not {"3.5", "3.6", "9.3", "8.3", "8.4"} <= set(p):
        return None
    eyes = 0.5 * (p["3.5"][1] + p["3.6"][1])
    height = eyes - 0.5 * (p["8.3"][1] + p["8.4"][1])
    if not height > 0:
        return None
    return float((eyes - p["9.3"][1]) / height)


def _check_confidence(rig: Mapping, p: Mapping[str, np.ndarray], ids: set[str]
                      ) -> Doubt | None:
    conf = {i: float(rig["fdp"][i].get("confidence", 1.0)) for i in ids}
    if not conf:
        return None
    median = float(np.median(list(conf.values())))
    if median >= CONFIDENCE_LIMIT:
        return None
    low = sorted((i for i, c in conf.items() if c < CONFIDENCE_LIMIT), key=_sort_key)
    return Doubt("confidence", f"the detector was unsure of the face (median confidence "
                 f"{median:.2f} < {CONFIDENCE_LIMIT})", tuple(low))


def _check_views(spread: Mapping[str, float], ids: set[str]) -> Doubt | None:
    values = {i: s for i, s in spread.items() if i in ids and np.isfinite(s)}
    if not values:
        return None
    unsure = sorted((i for i, s in values.items() if s > VIEW_SPREAD_LIMIT), key=_sort_key)
    share = len(unsure) / len(values)
    if share <= VIEW_SPREAD_SHARE:
        return None
    return Doubt("views", f"the views disagree on {len(unsure)} of {len(values)} points (by "
                 f"more than {VIEW_SPREAD_LIMIT} ES0)", tuple(unsure))


def hint_doubt(rig: Mapping, hints: Mapping[str, np.ndarray], limit: float) -> Doubt | None:
    """A doubt when the labelled eyes, nose tip or mouth corners are off the user's hints.

    ``hints``: ``{name: (3,)}`` (:data:`autofdp.io.hints.HINT_NAMES`), mesh coordinates;
    ``limit`` in ES0.
    """
    from autofdp.io.hints import HINT_NAMES

    es0 = float(rig["fapu"]["ES0"])
    off = {}
    for name, fdp in HINT_NAMES.items():
        if fdp in rig["fdp"]:
            d = np.linalg.norm(np.asarray(rig["fdp"][fdp]["position"]) - hints[name]) / es0
            if d > limit:
                off[fdp] = d
    if not off:
        return None
    return Doubt("hint", "labelled points are off the hints: " + ", ".join(
        f"{fdp} by {d:.2f} ES0" for fdp, d in off.items()), tuple(off))


def _sort_key(fdp: str) -> tuple[int, int]:
    group, index = fdp.split(".")
    return int(group), int(index)
