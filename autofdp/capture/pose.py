"""The performer's neutral face and the head's pose relative to it (FAPs 48-50).

The neutral is the mean of the landmarks over the neutral frames (each aligned to the first):
its shape is the model of this performer the head pose is fitted to, so no canonical face is
needed, and the pose is relative to how the performer held the head at rest (MPEG-4's
head FAPs are relative to the neutral face). Per frame, a similarity (scale, rotation,
translation; Umeyama's closed form) takes the neutral's rigid points onto the frame's:
the forehead, the nose and the eye corners, which no expression moves much, re-weighted once so
that a point the landmark model misplaces does not tilt the fit.

Points are in the right-handed camera frame of :class:`~autofdp.capture.tracking.LandmarkTrack`
(x right, y up, z toward the camera, pixels). MediaPipe's depth is a weak-perspective estimate in
the same pixel scale, which is what makes a 3-D fit from one camera possible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.errors import VideoError
from autofdp.fapu import AU, FaceFrame, frame_from_axes, measure_fapu
from autofdp.resources import read_table

#: Landmarks the head pose is fitted on: the eye corners, the nose bridge, tip and wings and the
#: temples (MediaPipe ids), points no FAP moves much. Not the forehead: raised brows drag it up,
#: and a fit that followed it would read a brow raise as the eyes and mouth moving down.
RIGID_LANDMARKS = np.array([
    33, 133, 362, 263,            # eye corners
    168, 6, 197, 195, 5, 4, 1,    # nose bridge to tip
    98, 327, 48, 278,             # nose wings
    127, 356, 162, 389,           # temples
])


@dataclass(frozen=True)
class NeutralFace:
    """The performer at rest: the reference of every FAP.

    Attributes
    ----------
    points : (478, 3) float64
        Mean neutral landmarks, camera frame, pixels.
    frame : FaceFrame
        The MPEG-4 face frame of the neutral in the camera frame: origin between the pupils,
        x the face's own left, y up, z out of the face.
    fapu : dict
        ES0, IRISD0, ENS0, MNS0, MW0 measured on the neutral (pixels), and AU.
    frames : (k,) int
        The video frames averaged.
    """

    points: np.ndarray
    frame: FaceFrame
    fapu: dict
    frames: np.ndarray


def _fdp_landmarks() -> dict[str, np.ndarray]:
    return {row["fdp"]: np.array(row["landmarks"].split(), int)
            for row in read_table("fdp_landmarks.csv")}


def _mirror_pairs() -> np.ndarray:
    """``(p, 2)`` MediaPipe mirror pairs (the face's left, its right)."""
    rows = read_table("mediapipe_symmetry.csv")
    return np.array([(int(r["left"]), int(r["right"])) for r in rows if r["side"] == "pair"])


def neutral_face(points: np.ndarray, found: np.ndarray, frames: np.ndarray) -> NeutralFace:
    """Average the neutral frames and measure the face frame and FAPU on them.

    Parameters
    ----------
    points : (f, 478, 3) float
        A track's landmarks (camera frame, px; NaN where no face).
    found : (f,) bool
        Frames with a face.
    frames : (k,) int
        Candidate neutral frames; those without a face are skipped.

    Raises
    ------
    VideoError
        No neutral frame has a face, or the FAPU cannot be measured on it.
    """
    frames = np.asarray(frames, int)
    frames = frames[(frames >= 0) & (frames < len(found))]
    frames = frames[found[frames]]
    if frames.size == 0:
        raise VideoError("no face in the neutral frames; choose others with --neutral-frames N "
                         "or --neutral-frame K (a frame where the face is at rest and visible)")
    first = points[frames[0]]
    aligned = []
    for k in frames:
        s, rot, t = similarity(first[RIGID_LANDMARKS][None], points[k][RIGID_LANDMARKS][None])
        aligned.append(((points[k] - t[0]) @ rot[0]) / s[0])
    mean = np.mean(aligned, axis=0)
    pairs = _mirror_pairs()
    left_minus_right = (mean[pairs[:, 0]] - mean[pairs[:, 1]]).sum(axis=0)
    pupils = 0.5 * (mean[468] + mean[473])
    mouth = 0.5 * (mean[61] + mean[291])
    frame = frame_from_axes(pupils, left_minus_right, pupils - mouth)
    ids = _fdp_landmarks()
    fdps = {fdp: mean[ids[fdp]].mean(axis=0) for fdp in
            ("3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "8.3", "8.4", "9.15", "2.2")}
    try:
        fapu, _ = measure_fapu(fdps, frame)
    except Exception as exc:  # an AutofdpError naming the unit: a face too small or not at rest
        raise VideoError(f"cannot measure the FAPU on the neutral frames ({exc}); choose "
                         "frames where the face is at rest, eyes open, with --neutral-frames "
                         "or --neutral-frame") from None
    return NeutralFace(points=mean, frame=frame, fapu=fapu, frames=frames)


def similarity(model: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, the similarity taking ``model`` onto ``target`` (Umeyama 1991), batched.

    Parameters
    ----------
    model, target : (f, n, 3) float
        Corresponding points.
    weights : (f, n) float, optional
        Per-point weights (default all 1).

    Returns
    -------
    scale : (f,) float
    rotation : (f, 3, 3) float
        Proper rotations (det +1).
    translation : (f, 3) float
        ``target ~ scale * model @ rotation.T + translation``.
    """
    model = np.broadcast_to(model, target.shape)
    w = np.ones(target.shape[:2]) if weights is None else np.asarray(weights, float)
    w = w / w.sum(axis=1, keepdims=True)
    mu_m = np.einsum("fn,fnk->fk", w, model)
    mu_t = np.einsum("fn,fnk->fk", w, target)
    dm = model - mu_m[:, None]
    dt = target - mu_t[:, None]
    cov = np.einsum("fn,fni,fnj->fij", w, dt, dm)
    u, sing, vt = np.linalg.svd(cov)
    d = np.ones((len(cov), 3))
    d[:, 2] = np.sign(np.linalg.det(u @ vt))
    rotation = u @ (d[:, :, None] * vt)
    var = np.einsum("fn,fnk,fnk->f", w, dm, dm)
    scale = (sing * d).sum(axis=1) / var
    translation = mu_t - scale[:, None] * np.einsum("fij,fj->fi", rotation, mu_m)
    return scale, rotation, translation


@dataclass(frozen=True)
class HeadPose:
    """The head's pose in each frame, relative to the neutral.

    Attributes
    ----------
    scale : (f,) float
        Image size of the head relative to the neutral's.
    rotation : (f, 3, 3) float
        Camera-frame rotation taking the neutral head to the frame's.
    translation : (f, 3) float
        Camera frame, pixels.
    """

    scale: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    def to_neutral(self, points: np.ndarray) -> np.ndarray:
        """Frame points ``(f, n, 3)`` brought back into the neutral head's place ``(f, n, 3)``."""
        moved = points - self.translation[:, None]
        return np.einsum("fnj,fjk->fnk", moved, self.rotation) / self.scale[:, None, None]


def head_pose(points: np.ndarray, neutral: NeutralFace) -> HeadPose:
    """Fit the neutral's rigid points to each frame ``points (f, 478, 3)`` (no NaN rows).

    Two passes: the second weights each point by ``1 / (1 + (r / 2 m)^2)``, r its residual and
    m the frame's median residual, so one misplaced point cannot tilt the head.
    """
    model = neutral.points[RIGID_LANDMARKS][None]
    target = points[:, RIGID_LANDMARKS]
    scale, rotation, translation = similarity(model, target)
    fitted = scale[:, None, None] * np.einsum("nj,fij->fni", model[0], rotation)
    residual = np.linalg.norm(fitted + translation[:, None] - target, axis=2)
    m = np.median(residual, axis=1, keepdims=True) + 1e-9
    weights = 1.0 / (1.0 + (residual / (2 * m)) ** 2)
    return HeadPose(*similarity(model, target, weights))


def head_faps(rotation: np.ndarray, frame: FaceFrame) -> np.ndarray:
    """FAPs 48, 49, 50 (pitch, yaw, roll) in AU from camera-frame head rotations ``(f, 3, 3)``.

    The rotation is written in the neutral's face frame and split the way autofdp's player
    composes it (``R = R_yaw @ R_pitch @ R_roll`` about the face's fixed x, y, z;
    ``autofdp.animate.deform.ROTATION_ORDER``), with Table C-1's signs: pitch positive turns the
    face down (+z toward -y), yaw positive to the face's own left (+z toward +x), roll positive
    tilts the head to its right (+x toward +y).

    Returns
    -------
    (f, 3) float
        Pitch, yaw, roll in AU (1e-5 rad).
    """
    axes = frame.axes
    face = np.einsum("ij,fjk,lk->fil", axes, rotation, axes)
    pitch = np.arcsin(np.clip(-face[:, 1, 2], -1.0, 1.0))
    yaw = np.arctan2(face[:, 0, 2], face[:, 2, 2])
    roll = np.arctan2(face[:, 1, 0], face[:, 1, 1])
    return np.column_stack([pitch, yaw, roll]) / AU
