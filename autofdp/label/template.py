"""Labelling from five hints: the face frame they give, and a face template laid on the head.

The five hints (eye centres, nose tip, mouth corners; :mod:`autofdp.io.hints`) fix the face's
frame (:func:`hint_frame`: x from the right eye to the left, y from the mouth up to the eyes, z
out of the face), so the labeller can look at the face head-on whatever the file's axes. Where
the detector then finds the face, it labels it as usual; where it cannot (an animal, a stylized
head it does not take for a face), :func:`template_landmarks` lays MediaPipe's 478 landmarks of
the bundled face (its vertices 0-467 are landmarks, ``autofdp/data/demo/README.md``) onto the
mesh: warped by a thin-plate spline that takes the template's five points exactly onto the
hints, then put on the surface. The geometric refinement then sharpens what the shape shows
(openings, the nose tip, the chin, the jaw).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from autofdp.errors import AutofdpError
from autofdp.fapu import FaceFrame, frame_from_axes
from autofdp.io.hints import HINT_NAMES, HintError
from autofdp.label.eyes import LEFT_LID, RIGHT_LID
from autofdp.render.raycast import SurfaceCaster
from autofdp.resources import data_path

#: MediaPipe ids of the template's five points: right and left eye centre (the eyelid contours'
#: means), nose tip, right and left outer mouth corner.
NOSE_TIP, RIGHT_MOUTH, LEFT_MOUTH = 4, 61, 291

#: A hint farther than this from the surface (in eye distances) is not on the mesh.
MAX_HINT_OFF_SURFACE = 0.25


def snap_hints(caster: SurfaceCaster, hints: dict[str, np.ndarray], where: str
               ) -> dict[str, np.ndarray]:
    """The hints put on the surface (the closest point), ``{name: (3,)}``, caster coordinates.

    Raises
    ------
    HintError
        When a hint is far from the surface (:data:`MAX_HINT_OFF_SURFACE`): given in other
        coordinates than the file's, or for another mesh.
    """
    names = list(HINT_NAMES)
    p = np.stack([hints[name] for name in names])
    on, _, _ = caster.closest(p)
    eyes = float(np.linalg.norm(p[1] - p[0]))
    off = np.linalg.norm(on - p, axis=1) / eyes
    if off.max() > MAX_HINT_OFF_SURFACE:
        k = int(np.argmax(off))
        raise HintError(f"{where}: {names[k]} is {off[k]:.1f} eye distances from the mesh's "
                        "surface; give the points in the mesh file's own coordinates")
    return dict(zip(names, on, strict=True))


def hint_frame(hints: dict[str, np.ndarray], where: str = "hints") -> FaceFrame:
    """The face frame of five hints (``{name: (3,)}``): origin between the eyes.

    x runs from the right eye to the left, y from the mouth corners' midpoint up to the eyes'
    (made orthogonal to x), z = x cross y, out of the face.

    Raises
    ------
    HintError
        When the nose tip is not in front of the eyes in that frame: the eyes are swapped (the
        face's own left is the viewer's right) or the nose is not the nose.
    """
    eyes = 0.5 * (hints["left_eye"] + hints["right_eye"])
    mouth = 0.5 * (hints["left_mouth_corner"] + hints["right_mouth_corner"])
    frame = frame_from_axes(eyes, hints["left_eye"] - hints["right_eye"], eyes - mouth)
    nose = frame.to_face(hints["nose_tip"][None])[0]
    mouth_face = frame.to_face(mouth[None])[0]
    if not nose[2] > min(0.0, mouth_face[2]):
        raise HintError(f"{where}: the nose tip is behind the eyes and mouth in the frame the "
                        "hints give; left_eye and right_eye may be swapped (left is the face's "
                        "own left, on the viewer's right)")
    return frame


@cache
def template_face() -> np.ndarray:
    """The template's 478 landmarks ``(478, 3)``: the bundled face, +Y up, +Z front.

    Vertices 0-467 of ``demo/astronaut_face.obj`` are MediaPipe's landmarks; the iris points
    468-477 are put at the eyelid contours' centres (the template has no iris).
    """
    path = data_path("demo/astronaut_face.obj")
    vertices = []
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            if line.startswith("v "):
                vertices.append([float(c) for c in line.split()[1:4]])
                if len(vertices) == 468:
                    break
    if len(vertices) < 468:
        raise AutofdpError(f"{path}: the bundled template face is damaged; reinstall autofdp")
    points = np.full((478, 3), np.nan)
    points[:468] = vertices
    points[468:473] = points[list(RIGHT_LID)].mean(axis=0)
    points[473:478] = points[list(LEFT_LID)].mean(axis=0)
    return points


def template_anchors(points: np.ndarray) -> np.ndarray:
    """The five anchor points ``(5, 3)`` of a landmark set ``(478, 3)``, in :data:`HINT_NAMES`
    order: right eye, left eye (the eyelid contours' centres), nose tip, right, left mouth."""
    return np.stack([np.nanmean(points[list(RIGHT_LID)], axis=0),
                     np.nanmean(points[list(LEFT_LID)], axis=0),
                     points[NOSE_TIP], points[RIGHT_MOUTH], points[LEFT_MOUTH]])


def warp_template(hints: np.ndarray) -> np.ndarray:
    """The template's landmarks ``(478, 3)`` warped so its five anchors land on ``hints (5, 3)``.

    A thin-plate spline in 3-D with an affine part (scipy's ``RBFInterpolator``): exact at the
    five points, the affine part (which five points fix but for three degrees of freedom) gives
    the face its width, height and depth, so a long snout or wide-set eyes stretch the
    template with them. Both in the same frame (the face's, working units).
    """
    from scipy.interpolate import RBFInterpolator

    template = template_face()
    anchors = template_anchors(template)
    warp = RBFInterpolator(anchors, hints - anchors, kernel="thin_plate_spline", degree=1)
    return template + warp(template)


def face_forward(hints: np.ndarray) -> np.ndarray:
    """The way the face looks, ``(3,)`` unit, for five ``hints (5, 3)`` in the working frame.

    Halfway between the frame's z (square to the eyes and mouth) and the way the nose points
    (from the middle of the eyes and mouth corners to the nose tip, square to x): on a human
    face the two are 20 degrees apart; on a snout (a goat's) the nose points along it, to
    where its lips are, and z up its forehead.
    """
    nose = hints[2] - hints[[0, 1, 3, 4]].mean(axis=0)
    nose[0] = 0.0
    nose /= max(float(np.linalg.norm(nose)), 1e-300)
    forward = nose + np.array([0.0, 0.0, 1.0])
    return forward / np.linalg.norm(forward)


def template_landmarks(caster: SurfaceCaster, hints: np.ndarray, es: float) -> np.ndarray:
    """The template laid on the surface: ``(478, 3)`` points, caster coordinates.

    ``hints (5, 3)`` are the snapped hints in a frame with +Y up and +Z out of the face (the
    labeller's working frame, which :func:`hint_frame` sets). Each warped landmark goes where
    a ray from in front of the face (:func:`face_forward`) meets the surface, when that is
    within 0.3 eye distances ``es`` of it (the front of a face); else to the closest surface
    point (a landmark on a snout's side or beyond the silhouette).
    """
    warped = warp_template(hints)
    forward = face_forward(hints)
    origins = warped + forward * (2.0 * es)
    hits = caster.cast(origins, np.ascontiguousarray(np.broadcast_to(-forward, origins.shape)))
    closest, _, _ = caster.closest(warped)
    near = hits.hit & (np.linalg.norm(np.where(hits.hit[:, None], hits.point, np.inf) - warped,
                                      axis=1) < 0.3 * es)
    return np.where(near[:, None], np.where(hits.hit[:, None], hits.point, 0.0), closest)
