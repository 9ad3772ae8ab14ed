"""The eyes as the pictures show them: open with an iris, shut, or surfaced over.

The iris model answers even for shut eyes; :func:`covered_eyes` trusts it only where the
picture shows a dark iris inside the eyelid contour (:func:`dark_iris_fraction`), and otherwise
says why, so the pupils are estimated from the eyelid contour (:data:`LEFT_LID`,
:data:`RIGHT_LID`).
"""

from __future__ import annotations

import logging

import numpy as np

from autofdp.detect.landmarks import FaceLandmarks
from autofdp.label.scene import LabelScene
from autofdp.render.camera import Camera

logger = logging.getLogger(__name__)

#: MediaPipe ids of the eyelid contours (from corner round the upper lid and back), per eye.
LEFT_LID = (362, 398, 384, 385, 386, 387, 388, 466, 263, 249, 390, 373, 374, 380, 381, 382)
RIGHT_LID = (33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7)


def covered_eyes(
    scene: LabelScene, camera: Camera, image: np.ndarray, landmarks: FaceLandmarks
) -> dict[str, str]:
    """Pupils to estimate from the eyelid contour, with the reason: ``{"3.5": note}``.

    The iris model is trusted only where the picture shows an iris: a dark disc inside the
    eyelid contour. Otherwise it answers anyway (it draws open eyes on the Lee Perry-Smith
    scan's shut ones, and on ICT's untextured eyeballs it put a plausible iris in one eye and
    not in the other, so the two pupils came from different rules from one run to the next).
    Then the mesh says why: skin behind the middle of the lids (the ray meets the component
    most landmarks lie on) means the eye is shut or surfaced over; other geometry there is an
    eyeball without a visible iris; nothing there, an eye opening left as a hole. Only the
    first case is a shut eye (the note says "shut", and the lids do not measure IRISD0).
    """
    labels = scene.components
    out: dict[str, str] = {}
    luminance = image.astype(float) @ np.array([0.299, 0.587, 0.114])
    face = scene.caster.cast_pixels(camera, landmarks.xy)
    if not face.hit.any():
        return out
    skin = np.bincount(labels[scene.faces[face.face[face.hit], 0]]).argmax()
    for side, lid, pupil in (("left", LEFT_LID, "3.5"), ("right", RIGHT_LID, "3.6")):
        contour = landmarks.xy[list(lid)]
        dark = dark_iris_fraction(luminance, contour)
        logger.debug("%s eye: dark iris fraction %.3f", side, dark)
        if dark >= DARK_IRIS_FRACTION:
            continue
        middle = scene.caster.cast_pixels(camera, contour.mean(axis=0)[None])
        if not middle.hit[0]:
            out[pupil] = (f"{side} eye opening is a hole (no eyeball): pupil estimated as the "
                          "centre of the eyelid contour")
        elif labels[scene.faces[middle.face[0], 0]] != skin:
            out[pupil] = (f"{side} iris not visible (an eyeball without an iris in the picture): "
                          "pupil estimated as the centre of the eyelid contour")
        else:
            out[pupil] = (f"{side} eye shut or surfaced over (no eyeball or iris between the "
                          "lids): pupil estimated as the centre of the eyelid contour")
    return out


#: Share of dark pixels inside an eye contour that shows an iris (:func:`dark_iris_fraction`).
DARK_IRIS_FRACTION = 0.08


def dark_iris_fraction(luminance: np.ndarray, contour: np.ndarray) -> float:
    """Share of the pixels inside an eye contour darker than 0.55 of the skin around it.

    An open eye shows a dark iris and pupil (measured 16-42 % on the photo fixture); a shut
    lid shows skin (0 % on the Lee Perry-Smith scan).
    """
    import cv2

    inside = np.zeros(luminance.shape, np.uint8)
    cv2.fillPoly(inside, [np.round(contour).astype(np.int32)], 1)
    around = np.zeros_like(inside)
    centre = contour.mean(axis=0)
    cv2.fillPoly(around, [np.round((contour - centre) * 1.8 + centre).astype(np.int32)], 1)
    ring = (around > 0) & (inside == 0)
    if not ring.any() or not inside.any():
        return 0.0
    skin = np.median(luminance[ring])
    return float((luminance[inside > 0] < 0.55 * skin).mean())
