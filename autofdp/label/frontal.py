"""Frontalisation: turn the camera until it looks at the face head-on.

Whatever the mesh's rotation, the final view is then the same, and so are the landmarks. The
face's axes come from the back-projected landmarks (:func:`landmark_frame`: MediaPipe's mirror
pairs for x, mouth corners to eyelids for y); each turn re-frames the camera on them.
"""

from __future__ import annotations

import logging
from functools import cache

import numpy as np

from autofdp.detect.landmarks import LandmarkDetector
from autofdp.errors import MeshError
from autofdp.fapu import FaceFrame, frame_from_axes
from autofdp.label.backproject import backproject
from autofdp.label.eyes import LEFT_LID, RIGHT_LID
from autofdp.label.scene import LabelScene
from autofdp.render.camera import Camera, framing_camera, look_at
from autofdp.resources import read_table

logger = logging.getLogger(__name__)

#: Field of view (radians) and margin of the face views: a portrait lens, the face filling
#: two thirds of the image as in the photographs the detector was trained on.
FACE_YFOV = 0.5


FACE_MARGIN = 1.5


#: At most this many re-framings to face the mesh head-on (each turns by what is left).
MAX_FRONTALISE = 8


#: Frontalisation stops when a turn is smaller than this (degrees).
FRONTAL_TOLERANCE = 0.25


#: At most this many times a turn that lost the face is halved.
MAX_HALVINGS = 3


#: MediaPipe ids of the eye corners and mouth corners used to frontalise the camera.
RIGHT_EYE, LEFT_EYE, MOUTH = (33, 133), (362, 263), (61, 291)


def face_camera_from_box(
    scene: LabelScene, camera: Camera, box: np.ndarray
) -> tuple[Camera, np.ndarray] | None:
    """A camera aimed at the face in ``box`` of ``camera``'s image, the face filling the view,
    and the surface points ``(k, 3)`` a grid of rays over the box's middle hit (working
    coordinates)."""
    center = np.array([[0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])]])
    grid = center + (np.stack(np.meshgrid([-0.2, 0, 0.2], [-0.2, 0, 0.2]), -1).reshape(-1, 2)
                     * (box[2:] - box[:2]))
    hits = scene.caster.cast_pixels(camera, grid)
    if not hits.hit.any():
        return None
    target = np.median(hits.point[hits.hit], axis=0)
    distance = np.median(hits.distance[hits.hit])
    half_world = 0.5 * max(box[2] - box[0], box[3] - box[1]) * distance / camera.focal
    half_world *= 1.5  # the box is the inner face; keep forehead and chin in view
    d = half_world / np.tan(0.5 * camera.yfov)
    eye = target - camera.forward * d
    pose = look_at(eye, target, camera.pose[:3, 1])
    return (Camera(pose=pose, yfov=camera.yfov, width=camera.width, height=camera.height),
            hits.point[hits.hit])


@cache
def symmetry_landmarks() -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe's mirror pairs ``(p, 2)`` (left, right) and midline landmarks ``(m,)``."""
    rows = read_table("mediapipe_symmetry.csv")
    pairs = np.array([(int(r["left"]), int(r["right"])) for r in rows if r["side"] == "pair"])
    mid = np.array([int(r["left"]) for r in rows if r["side"] == "mid"])
    return pairs, mid


#: MediaPipe's lip-contour points at and next to the mouth corners (outer 61/291, inner
#: 78/308, and their two or three neighbours each way), symmetric left and right.
_MOUTH_CORNERS = (61, 146, 91, 185, 40, 291, 375, 321, 409, 270, 78, 95, 191, 308, 324, 415)


def landmark_frame(points: np.ndarray) -> FaceFrame:
    """Face frame from back-projected landmarks ``(478, 3)``: x (face's left), y (up), z (out).

    x is the sum of the left-minus-right vectors of MediaPipe's 220 mirror pairs; y runs from
    the mouth corners (16 lip-contour points at and beside them) to the centre of the two
    eyelid contours (32 points), made orthogonal to x: about the "mouth to eyes" up of
    :func:`face_frame`, but averaged over many points, so it hardly moves with the view. (The
    whole lip contour, whose middle sticks out, tilted y back by 6.5 degrees on MediaPipe's
    face; the frame of the two pupils and the two mouth corners turned by 2.8 degrees between
    a mesh and its rescaled copy, which moved the crown and the back of the skull by 15-20 %
    of ES0.) The origin is on the plane of symmetry: the mean of the pairs' midpoints and the
    midline landmarks.
    """
    pairs, mid = symmetry_landmarks()
    left, right = points[pairs[:, 0]], points[pairs[:, 1]]
    ok = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
    x = (left[ok] - right[ok]).sum(axis=0)
    x /= np.linalg.norm(x)
    eyes = np.nanmean(points[list(LEFT_LID + RIGHT_LID)], axis=0)
    mouth = np.nanmean(points[list(_MOUTH_CORNERS)], axis=0)
    plane = np.concatenate([0.5 * (left[ok] + right[ok]), points[mid]])
    return frame_from_axes(np.nanmean(plane, axis=0), x, eyes - mouth)


def frontal_camera(scene: LabelScene, points: np.ndarray, size: int) -> Camera:
    """A camera looking at the face head-on, fitted to the landmark points ``(478, 3)``."""
    ok = np.isfinite(points).all(axis=1)
    x, y, z = landmark_frame(points).axes
    return framing_camera(points[ok], -z, y, size, size, margin=FACE_MARGIN, yfov=FACE_YFOV)


def camera_between(a: Camera, b: Camera, t: float) -> Camera:
    """The camera a fraction ``t`` of the way from ``a`` to ``b`` (turn and position)."""
    from scipy.spatial.transform import Rotation, Slerp

    turn = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a.pose[:3, :3], b.pose[:3, :3]])))
    pose = np.eye(4)
    pose[:3, :3] = turn([t]).as_matrix()[0]
    pose[:3, 3] = (1 - t) * a.eye + t * b.eye
    return Camera(pose=pose, yfov=b.yfov, width=b.width, height=b.height)


def frontalise(
    scene: LabelScene, detector: LandmarkDetector, camera: Camera, size: int
) -> tuple[Camera, np.ndarray]:
    """Turn ``camera`` until it looks at the face head-on.

    Returns the frontal camera and the rough landmarks ``(478, 3)`` (working coordinates,
    nan where a landmark's ray missed) of the last view the detector accepted.

    Raises
    ------
    MeshError
        When the detector finds no face in the first view, or the eyes and mouth it finds
        are not on the surface.
    """
    mesh = scene.mesh
    caster = scene.caster
    good: tuple[Camera, np.ndarray] | None = None  # the last view the detector accepted
    turns = halvings = 0
    while turns < MAX_FRONTALISE:
        lm = detector.detect(scene.render(camera))
        if not lm:
            if good is None or halvings >= MAX_HALVINGS:
                if good is not None:
                    camera, points = good  # as far as the detector follows
                    break
                raise MeshError(
                    f"{mesh.path}: no face found on the mesh ({lm.reason}); check its "
                    "orientation (--up/--front, or --auto-orient), or for a stylized or "
                    "animal head give its eyes, nose tip and mouth corners with --hint hints.json"
                )
            # A face seen obliquely gives rough axes, and the turn they ask for can overshoot
            # into a view the detector does not take (a random rotation of ICT: presence
            # 0.01 after a 36-degree turn): go half as far.
            camera = camera_between(good[0], camera, 0.5)
            halvings += 1
            continue
        hits = backproject(caster, camera, lm.xy)
        # The axes from the points seen squarely: the outline's grazing hits slide along
        # their rays from one view to the next, and with them the frontal view (on the Lee
        # Perry-Smith scan it never settled, turning by 1-2.5 degrees each time). A view
        # far from frontal may see few squarely: then every hit.
        points = hits.raw_point
        squarely = np.where(hits.valid[:, None], hits.point, np.nan)
        pairs, _ = symmetry_landmarks()
        if hits.valid[pairs].all(axis=1).sum() < 100:
            squarely = points
        if not np.isfinite(points[list(RIGHT_EYE + LEFT_EYE + MOUTH)]).all():
            raise MeshError(f"{mesh.path}: the eyes and mouth the detector found are not on the "
                            "mesh's surface")
        good = (camera, points)
        new_camera = frontal_camera(scene, squarely, size)
        turn = np.degrees(np.arccos(np.clip(
            (np.trace(new_camera.pose[:3, :3].T @ camera.pose[:3, :3]) - 1) / 2, -1, 1)))
        # Near the end, go half way: where successive views ask for turns back and forth
        # (the photo fixture: 0.4-0.5 degrees each time), that settles in the middle.
        camera = new_camera if turns < 3 else camera_between(camera, new_camera, 0.5)
        turns += 1
        logger.debug("frontalise: turned %.2f degrees", turn)
        if turn < FRONTAL_TOLERANCE:
            break
    return camera, points
