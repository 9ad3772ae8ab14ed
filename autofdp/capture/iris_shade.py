"""How much of each iris a frame shows: a second cue for the lids, read off the image.

The iris model's eye contour follows a closing lid only part of the way: on a shut eye it
still draws an opening (its training saw few shut eyes; in the round trips a shut lid read
about a quarter of the way closed, less than a half-closed one). What a shut eye does show is
that the iris is gone: skin (and the lash line) where the dark iris and pupil were. Per eye,
this module measures the share of a disc of the iris's size, centred on the iris model's
centre, that is dark against the eye's own surroundings; relative to the neutral's share, one
minus it is the fraction of the iris the lids cover (:func:`autofdp.capture.take.eye_model_lids`
averages it with the contour's closing).
"""

from __future__ import annotations

import numpy as np

#: Iris radius over the eye's corner distance: an adult iris is 11.7 mm across a 28-30 mm
#: palpebral fissure (the iris fallback of :mod:`autofdp.detect.landmarks` uses the same 0.2).
IRIS_RADIUS_EYE_WIDTH = 0.2
#: A pixel is iris (or pupil) when darker than this share of the eye area's bright level: skin
#: and sclera are near that level, an iris well below it (a brown iris reflects a third to a
#: half of what skin does). Chosen once from that, not fitted to a clip.
DARK_SHARE = 0.6
#: The bright level: this percentile of a box 1.2 eye-widths wide and one tall around the eye
#: (skin, sclera), per frame, so the cue does not follow the lighting or the exposure.
BRIGHT_PERCENTILE = 90
#: The disc is sampled on a grid of this step (in iris radii): about 200 pixels.
GRID_STEP = 0.125
_GRID = np.mgrid[-1:1 + 1e-9:GRID_STEP, -1:1 + 1e-9:GRID_STEP].reshape(2, -1).T
DISC = _GRID[(_GRID ** 2).sum(axis=1) <= 1.0]


def grey(image: np.ndarray) -> np.ndarray:
    """``(h, w)`` float32 luma (Rec. 601) of an ``(h, w, 3) uint8`` RGB image."""
    return image.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)


def iris_dark_share(image: np.ndarray, eye_points: np.ndarray, iris_centres: np.ndarray
                    ) -> np.ndarray:
    """Per eye, the share of the iris disc darker than :data:`DARK_SHARE` of the eye's bright.

    Parameters
    ----------
    image : (h, w, 3) uint8
        The frame, RGB.
    eye_points : (2, 71, 3) float
        The iris model's eye points of the frame in the track's camera frame (x right, y up,
        pixels; :func:`autofdp.capture.tracking.camera_eye_points`): points 0 and 8 are each
        eye's corners.
    iris_centres : (2, 3) float
        The iris centres in the same frame (landmarks 468 and 473), the face's right eye first.

    Returns
    -------
    (2,) float
        In [0, 1]: about the iris' share of the disc on an open eye, near 0 on a shut one (the
        lash line stays).
    """
    h, w = image.shape[:2]
    out = np.zeros(2)
    for eye in range(2):
        a, b = eye_points[eye, 0, :2], eye_points[eye, 8, :2]
        width = float(np.hypot(*(b - a)))
        # camera y is up: image row = -y
        mid = np.array([(a[0] + b[0]) / 2, -(a[1] + b[1]) / 2])
        x0, x1 = (np.clip([mid[0] - 0.6 * width, mid[0] + 0.6 * width], 0, w)).astype(int)
        y0, y1 = (np.clip([mid[1] - 0.5 * width, mid[1] + 0.5 * width], 0, h)).astype(int)
        if width <= 0 or x1 - x0 < 2 or y1 - y0 < 2:
            continue
        box = grey(image[y0:y1, x0:x1])
        bright = np.percentile(box, BRIGHT_PERCENTILE)
        centre = np.array([iris_centres[eye, 0], -iris_centres[eye, 1]])
        xy = np.rint(centre + IRIS_RADIUS_EYE_WIDTH * width * DISC).astype(int)
        cols, rows = np.clip(xy[:, 0], 0, w - 1), np.clip(xy[:, 1], 0, h - 1)
        values = grey(image[rows, cols])
        out[eye] = float((values < DARK_SHARE * bright).mean())
    return out
