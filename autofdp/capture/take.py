"""A take: a video of a face in, a FAP stream (and what it was measured from) out."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from autofdp.animate.fapstream import N_COLUMNS, FapStream
from autofdp.capture.expression import (
    EYE_MODEL_CORNERS,
    captured_faps,
    expression_faps,
    eye_aspect,
    face_coordinates,
    lid_faps,
    turn_balanced,
)
from autofdp.capture.footage import open_video
from autofdp.capture.pose import HeadPose, NeutralFace, head_faps, head_pose, neutral_face
from autofdp.capture.smoothing import MIN_CUTOFF, one_euro
from autofdp.capture.tracking import FaceTracker, LandmarkTrack, track_frames
from autofdp.errors import VideoError
from autofdp.fapu import AU

#: The lids' One Euro cutoff at rest, Hz: a blink lasts 3-4 frames at 25 frames/s, and the 1.5 Hz
#: of the other FAPs took 0.03-0.06 off the lids' correlation in the round trips; the iris
#: model's contour jitters less than the face mesh's lids.
LID_MIN_CUTOFF = 4.0
#: The jaw's, Hz: the corpus' jaw moves with speech (several openings a second), and at 1.5 Hz the
#: filter's lag took 0.04-0.05 off its correlation in the round trips (ICT 0.92 at 4 Hz, 0.88 at
#: 1.5, when chosen); the chin's landmark jitters little against a jaw travel of hundreds of
#: MNS/1024.
JAW_MIN_CUTOFF = 4.0
#: The least share of an eye's iris disc that must be dark on the neutral for the iris cue to
#: be read (an open eye shows 0.3-0.6 of it; below this the eyes are shut at rest or the
#: eyeballs have no iris to see).
MIN_NEUTRAL_IRIS = 0.1
#: Neutral frames by default: the first 10 with a face (0.4 s at 25 frames/s).
NEUTRAL_FRAMES = 10


@dataclass(frozen=True)
class CaptureOptions:
    """How a take is read.

    Attributes
    ----------
    neutral_frames : int
        The neutral is the mean of the first this many frames (``--neutral-frames N``).
    neutral_frame : int or None
        Or this one frame, 0-based (``--neutral-frame K``); wins when set.
    smooth : bool
        One Euro filtering of the FAPs (:mod:`autofdp.capture.smoothing`).
    """

    neutral_frames: int = NEUTRAL_FRAMES
    neutral_frame: int | None = None
    smooth: bool = True


@dataclass
class Take:
    """Everything a capture measured.

    Attributes
    ----------
    stream : FapStream
        The FAPs: every frame of the video, numbered from 0; a frame without a face transmits
        nothing (its mask row is all False).
    track : LandmarkTrack
        The landmarks of every frame.
    neutral : NeutralFace
        The reference (shape, face frame, FAPU in pixels).
    angles : (f, 3) float
        Head pitch, yaw, roll in radians (MPEG-4 signs; NaN without a face), before smoothing.
    """

    stream: FapStream
    track: LandmarkTrack
    neutral: NeutralFace
    angles: np.ndarray


def neutral_frames(track: LandmarkTrack, options: CaptureOptions) -> np.ndarray:
    """The frames the neutral is averaged over (:class:`CaptureOptions`)."""
    if options.neutral_frame is not None:
        if not 0 <= options.neutral_frame < track.n_frames:
            raise VideoError(f"--neutral-frame {options.neutral_frame}: the video has frames "
                             f"0-{track.n_frames - 1}")
        if not track.found[options.neutral_frame]:
            raise VideoError(f"--neutral-frame {options.neutral_frame}: no face in that frame")
        return np.array([options.neutral_frame])
    if options.neutral_frames < 1:
        raise VideoError(f"--neutral-frames must be at least 1, got {options.neutral_frames}")
    return np.flatnonzero(track.found)[:options.neutral_frames]


def faps_from_track(track: LandmarkTrack, fps: float, options: CaptureOptions = CaptureOptions(),
                    name: str = "autofdp_capture") -> Take:
    """The FAP stream of a tracked take (pose, expressions, smoothing).

    Raises
    ------
    VideoError
        No face in the video, or none in the neutral frames.
    """
    if not track.found.any():
        raise VideoError("no face found in any frame of the video")
    neutral = neutral_face(track.points, track.found, neutral_frames(track, options))
    found = track.found
    values = np.zeros((track.n_frames, N_COLUMNS))
    angles = np.full((track.n_frames, 3), np.nan)
    pose = head_pose(track.points[found], neutral)
    angles[found] = head_faps(pose.rotation, neutral.frame) * AU
    local = face_coordinates(pose.to_neutral(track.points[found]), neutral)
    neutral_local = face_coordinates(neutral.points[None], neutral)[0]
    values[found] = turn_balanced(expression_faps(local, neutral_local, neutral.fapu),
                                  angles[found, 1])
    if track.eye_points is not None:
        # in the head's frame, as the other expressions: in the image, a turned eye's width
        # shrinks and its opening does not, which read as the lids opening wider
        eyes = track.eye_points[found]
        eye_points = track.eye_points.copy()
        eye_points[found] = pose.to_neutral(eyes.reshape(len(eyes), -1, 3)).reshape(eyes.shape)
        values[found, 19:23] = eye_model_lids(eye_points, found, neutral, track.iris_dark)
    values[found, 48:51] = angles[found] / AU
    faps = captured_faps()
    if options.smooth:
        values[:, faps] = smooth_faps(values[:, faps], faps, found, fps)
    mask = np.zeros(values.shape, bool)
    mask[np.ix_(found, faps)] = True
    values[~mask] = 0.0
    stream = FapStream(version="2.1", name=name, fps=float(fps),
                       frame_numbers=np.arange(track.n_frames), values=np.round(values),
                       mask=mask, viseme=np.full((track.n_frames, 4), -1),
                       expression=np.full((track.n_frames, 6), -1))
    return Take(stream=stream, track=track, neutral=neutral, angles=angles)


def eye_model_lids(eye_points: np.ndarray, found: np.ndarray, neutral: NeutralFace,
                   iris_dark: np.ndarray | None = None) -> np.ndarray:
    """FAPs 19-22 ``(found frames, 4)`` from the iris model's eye contours ``(f, 2, 71, 3)``,
    brought back into the neutral head's place (:meth:`HeadPose.to_neutral`).

    The neutral opening and width of each eye are the means over the neutral's frames. With
    ``iris_dark (f, 2)`` (:func:`autofdp.capture.iris_shade.iris_dark_share`), each eye's
    closing is the mean of two fractions: the contour's (``1 -`` opening over the neutral's) and
    the iris' (``1 -`` dark share over the neutral's, the share of the iris the lids cover);
    the contour reads a half-closed lid well and a shut one half open again, the iris reads a
    shut eye and half of a half-closing (the lash line stays dark). An eye whose neutral shows
    less than :data:`MIN_NEUTRAL_IRIS` of dark iris (eyes shut at rest, a mesh's plain
    eyeballs) uses the contour alone.
    """
    aspect = eye_aspect(eye_points[found])
    rest = eye_points[neutral.frames]
    first, last = EYE_MODEL_CORNERS  # the corners, per eye
    width = np.linalg.norm(rest[:, :, last, :2] - rest[:, :, first, :2], axis=-1).mean(axis=0)
    neutral_aspect = eye_aspect(rest).mean(axis=0)
    closing = 1.0 - aspect / neutral_aspect  # (found, 2), the contour's fraction
    if iris_dark is not None:
        neutral_dark = iris_dark[neutral.frames].mean(axis=0)
        usable = neutral_dark >= MIN_NEUTRAL_IRIS
        covered = 1.0 - iris_dark[found] / np.where(usable, neutral_dark, 1.0)
        closing = np.where(usable, 0.5 * (closing + covered), closing)
    return lid_faps(neutral_aspect * (1.0 - closing), neutral_aspect, width,
                    neutral.fapu["IRISD0"])


def smooth_faps(values: np.ndarray, faps: list[int], valid: np.ndarray, fps: float
                ) -> np.ndarray:
    """One Euro filter of FAP columns ``values (f, len(faps))``, in reference units."""
    scale = np.array([1e5 if f in (23, 24, 25, 26, 48, 49, 50) else 1024.0 for f in faps])
    cutoff = np.array([LID_MIN_CUTOFF if 19 <= f <= 22 else JAW_MIN_CUTOFF if f == 3
                       else MIN_CUTOFF for f in faps])
    return one_euro(values / scale, valid, fps, min_cutoff=cutoff) * scale


def capture_video(
    path: str | os.PathLike[str],
    options: CaptureOptions = CaptureOptions(),
    *,
    tracker: FaceTracker | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Take:
    """Capture the FAPs of the face in a video.

    Parameters
    ----------
    path : str or path-like
        Any video ffmpeg reads.
    options : CaptureOptions
    tracker : FaceTracker, optional
        Models already loaded (a new tracker otherwise).
    progress : callable, optional
        ``progress(done, expected)`` after each frame (``expected`` 0 when unknown).

    Raises
    ------
    VideoError
        Unreadable video, no face, or no face in the neutral frames.
    """
    info, frames = open_video(path)
    report = None if progress is None else (lambda done: progress(done, info.frames))
    track = track_frames(frames, tracker, progress=report)
    if track.n_frames == 0:
        raise VideoError(f"{info.path}: has no frames")
    return faps_from_track(track, info.fps, options, name=info.path.stem)


def capture_frames(frames: Iterable[np.ndarray], fps: float,
                   options: CaptureOptions = CaptureOptions()) -> Take:
    """:func:`capture_video` on frames already in memory (each ``(h, w, 3) uint8`` RGB)."""
    return faps_from_track(track_frames(frames), fps, options)


__all__ = ["CaptureOptions", "Take", "capture_video", "capture_frames", "faps_from_track",
           "HeadPose", "NeutralFace"]
