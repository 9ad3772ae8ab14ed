"""Face tracking through a video: the face mesh on the last frame's crop, re-detected when lost.

MediaPipe's face-mesh graph runs the detector only when it has no face: while the landmark
model's presence score stays above its threshold, the next frame's crop comes from this frame's
landmarks (:meth:`autofdp.detect.landmarks.LandmarkDetector.track`). That is one landmark pass
and two iris passes per frame, which is what makes 30 frames/s on two cores possible.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from autofdp.capture.iris_shade import iris_dark_share
from autofdp.detect.landmarks import (
    EYE_MODEL_LANDMARKS,
    EYE_MODEL_POINTS,
    LANDMARK_COUNT,
    LEFT_IRIS,
    RIGHT_IRIS,
    FaceLandmarks,
    LandmarkDetector,
)


@dataclass
class LandmarkTrack:
    """The landmarks of every frame of a video.

    Attributes
    ----------
    points : (f, 478, 3) float64
        Per frame, MediaPipe's landmarks in a right-handed camera frame, pixels: x to the
        image's right, y up (``-`` image y), z toward the camera (``-`` MediaPipe's depth).
        NaN in frames without a face.
    found : (f,) bool
        Frames with a face.
    iris_valid : (f,) bool
        Frames whose iris results passed the detector's sanity checks.
    detections : int
        How many frames ran the face detector (the first, and each one after the face was lost).
    size : (int, int)
        Image width, height, pixels.
    eye_points : (f, 2, 71, 3) float64
        Per frame, the iris model's eye contours and brows (the face's right eye first; point k
        of an eye stands for face-mesh landmark :data:`EYE_MODEL_LANDMARKS` ``[eye, k]``), in
        the same camera frame; the depth is that of the mesh landmark each point stands for (the
        iris model's own depth is relative to its crop). NaN without a face; None when not
        measured (the lids are then read off the face mesh).
    iris_dark : (f, 2) float64
        Per frame and eye (the face's right first), the share of the iris disc that is dark
        (:func:`autofdp.capture.iris_shade.iris_dark_share`): how much iris the lids leave
        visible. NaN without a face; None when not measured.
    """

    points: np.ndarray
    found: np.ndarray
    iris_valid: np.ndarray
    detections: int
    size: tuple[int, int]
    eye_points: np.ndarray | None = None
    iris_dark: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.found.shape[0])


def camera_points(landmarks: FaceLandmarks) -> np.ndarray:
    """``(478, 3)`` right-handed camera-frame points (x right, y up, z toward the camera), px."""
    return np.column_stack([landmarks.xy[:, 0], -landmarks.xy[:, 1], -landmarks.z])


def camera_eye_points(landmarks: FaceLandmarks) -> np.ndarray:
    """``(2, 71, 3)`` the iris model's eye points in the frame of :func:`camera_points`, px.

    The depth of each is its mesh landmark's (:data:`EYE_MODEL_LANDMARKS`).
    """
    xy = landmarks.eye_contours
    return np.stack([xy[..., 0], -xy[..., 1], -landmarks.z[EYE_MODEL_LANDMARKS]], axis=-1)


class FaceTracker:
    """Landmarks frame after frame: tracked from the previous frame, detected when lost.

    Parameters
    ----------
    detector : LandmarkDetector, optional
        The models (loaded once); a new one by default.
    """

    def __init__(self, detector: LandmarkDetector | None = None) -> None:
        self.detector = detector or LandmarkDetector()
        self.previous: FaceLandmarks | None = None
        self.detections = 0

    def __call__(self, image: np.ndarray) -> FaceLandmarks:
        """The face in ``image (h, w, 3) uint8 RGB``; falsy when there is none."""
        result = None
        if self.previous:
            result = self.detector.track(image, self.previous)
        if not result:
            self.detections += 1
            result = self.detector.detect(image)
        self.previous = result if result else None
        return result


def track_frames(
    frames: Iterable[np.ndarray],
    tracker: FaceTracker | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> LandmarkTrack:
    """Track the face through ``frames`` (each ``(h, w, 3) uint8`` RGB, all the same size).

    ``progress(done)`` is called after every frame.
    """
    tracker = tracker or FaceTracker()
    points, found, iris, eyes, dark = [], [], [], [], []
    size = (0, 0)
    for k, image in enumerate(frames):
        size = (int(image.shape[1]), int(image.shape[0]))
        result = tracker(image)
        if result:
            points.append(camera_points(result))
            eyes.append(camera_eye_points(result))
            dark.append(iris_dark_share(image, eyes[-1], points[-1][[RIGHT_IRIS[0], LEFT_IRIS[0]]]))
        else:
            points.append(np.full((LANDMARK_COUNT, 3), np.nan))
            eyes.append(np.full((2, EYE_MODEL_POINTS, 3), np.nan))
            dark.append(np.full(2, np.nan))
        found.append(bool(result))
        iris.append(bool(result) and result.iris_valid)
        if progress is not None:
            progress(k + 1)
    return LandmarkTrack(
        points=np.array(points, float).reshape(-1, LANDMARK_COUNT, 3),
        found=np.array(found, bool),
        iris_valid=np.array(iris, bool),
        detections=tracker.detections,
        size=size,
        eye_points=np.array(eyes, float).reshape(-1, 2, EYE_MODEL_POINTS, 3),
        iris_dark=np.array(dark, float).reshape(-1, 2),
    )
