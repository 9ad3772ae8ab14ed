"""The head's pose under a pinhole camera: a rigid 3-D fit whose focal length the video gives.

A camera sees the near half of a turned head larger than the far half. The similarity fit of
:func:`autofdp.capture.pose.head_pose` has one scale for the whole head, so in a head turn the
points far from the fitted ones (the outer brows, above the eyes and out to the sides) move with
the turn: the near brow reads raised, the far one lowered, by a few percent of their height
above the eyes. This module models the camera instead. The neutral's landmarks (image x, y and
MediaPipe's depth, all pixels) become a rigid 3-D model in front of a pinhole camera of focal
``f`` pixels whose optical axis goes through the image centre, the neutral face ``f`` pixels
away (at that distance a pixel of the image is a pixel of the model, the scale MediaPipe's depth
is in). Per frame, the rotation and translation that project the model's rigid points onto the
frame's are fitted (Gauss-Newton on the reprojection error, the perspective-n-point problem),
and every landmark is taken back into the neutral's place along its own camera ray, at the depth
the fitted model gives it.

The focal length is the video's own: the one under which the rigid points stay most rigid over
the take (:func:`estimate_focal`), searched over a range of fields of view. No camera
calibration is read.

Frames are those of :class:`~autofdp.capture.tracking.LandmarkTrack`: x right, y up, z toward
the camera, pixels, origin at the image's top-left corner (so the image centre is
``(w / 2, -h / 2)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.capture.pose import RIGID_LANDMARKS, NeutralFace, similarity

#: Focal lengths searched by :func:`estimate_focal`, as multiples of the image height: vertical
#: fields of view from about 100 deg (0.4) to 6 deg (10), a phone's wide camera to a long lens.
FOCAL_HEIGHTS = np.geomspace(0.4, 10.0, 15)
#: Gauss-Newton steps of the pose fit (it starts from the similarity's rotation, and the
#: reprojection error stops falling after 3-4 steps on the round trips' head turns).
POSE_ITERATIONS = 6


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera in the track's frame.

    Attributes
    ----------
    focal : float
        Focal length, pixels.
    centre : (2,) float
        The principal point in the track's frame (the image centre, ``(w / 2, -h / 2)``), px.
    """

    focal: float
    centre: np.ndarray

    @classmethod
    def for_image(cls, size: tuple[int, int], focal: float) -> PinholeCamera:
        """A camera of ``focal`` pixels whose principal point is the centre of ``size (w, h)``."""
        return cls(focal=float(focal), centre=np.array([0.5 * size[0], -0.5 * size[1]]))

    def project(self, points: np.ndarray) -> np.ndarray:
        """Camera-space points ``(..., 3)`` (the camera at 0 looking down -z) to track x, y
        ``(..., 2)``, px."""
        depth = -points[..., 2:3]
        return self.centre + self.focal * points[..., :2] / depth

    def unproject(self, xy: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Track x, y ``(..., 2)`` at ``depth (...)`` in front of the camera to camera space
        ``(..., 3)``."""
        lateral = (xy - self.centre) * (depth / self.focal)[..., None]
        return np.concatenate([lateral, -depth[..., None]], axis=-1)


def reference_depth(neutral: NeutralFace) -> float:
    """MediaPipe's depth (track z, px) of the neutral's rigid points, their mean: the model's
    reference plane, put ``focal`` pixels from the camera."""
    return float(neutral.points[RIGID_LANDMARKS, 2].mean())


def neutral_model(points: np.ndarray, camera: PinholeCamera, z_reference: float) -> np.ndarray:
    """Track points ``(n, 3)`` seen by ``camera`` as camera-space points ``(n, 3)``.

    A point at track depth ``z_reference`` is ``camera.focal`` pixels from the camera; MediaPipe's
    depth is in the pixels of that plane, so the others are nearer or farther by their z
    difference.
    """
    depth = camera.focal - (points[..., 2] - z_reference)
    return camera.unproject(points[..., :2], depth)


def to_track(model_points: np.ndarray, camera: PinholeCamera, z_reference: float) -> np.ndarray:
    """The inverse of :func:`neutral_model`: camera-space points ``(..., 3)`` to track points."""
    depth = -model_points[..., 2]
    return np.concatenate([camera.project(model_points),
                           (z_reference + camera.focal - depth)[..., None]], axis=-1)


def _rodrigues(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(f, 3, 3)`` of rotation vectors ``(f, 3)``."""
    angle = np.linalg.norm(omega, axis=1)
    axis = omega / np.maximum(angle, 1e-12)[:, None]
    k = np.zeros((len(omega), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    k = k - k.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def fit_rigid(model: np.ndarray, image: np.ndarray, camera: PinholeCamera,
              rotation: np.ndarray, translation: np.ndarray, weights: np.ndarray,
              iterations: int = POSE_ITERATIONS) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the weighted reprojection error, batched over frames.

    Parameters
    ----------
    model : (n, 3) float
        Camera-space model points, relative to their pivot (the pose turns about 0).
    image : (f, n, 2) float
        Their images per frame, track x, y, px.
    camera : PinholeCamera
    rotation, translation : (f, 3, 3), (f, 3) float
        Starting pose: ``camera point = rotation @ model + translation``.
    weights : (f, n) float
        Per-point weights.

    Returns
    -------
    rotation : (f, 3, 3) float
    translation : (f, 3) float
    """
    sw = np.sqrt(weights)[..., None]
    for _ in range(iterations):
        turned = np.einsum("fij,nj->fni", rotation, model)
        q = turned + translation[:, None]
        depth = -q[..., 2]
        residual = (camera.project(q) - image) * sw  # (f, n, 2)
        # d(projection)/dq: f / d * [[1, 0, x / d], [0, 1, y / d]]
        g = camera.focal / depth
        dproj = np.zeros(q.shape[:2] + (2, 3))
        dproj[..., 0, 0] = dproj[..., 1, 1] = g
        dproj[..., :, 2] = (g / depth)[..., None] * q[..., :2]
        # q changes by omega x turned + dt: d q / d omega = -[turned]x
        cross = np.zeros(q.shape[:2] + (3, 3))
        cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = \
            -turned[..., 2], turned[..., 1], -turned[..., 0]
        cross = cross - np.swapaxes(cross, -1, -2)
        jac = np.concatenate([dproj @ -cross, dproj], axis=-1) * sw[..., None]  # (f, n, 2, 6)
        jac = jac.reshape(len(q), -1, 6)
        normal = np.einsum("fki,fkj->fij", jac, jac) + 1e-9 * np.eye(6)
        gradient = np.einsum("fki,fk->fi", jac, residual.reshape(len(q), -1))
        step = -np.linalg.solve(normal, gradient[..., None])[..., 0]
        rotation = _rodrigues(step[:, :3]) @ rotation
        translation = translation + step[:, 3:]
    return rotation, translation


@dataclass(frozen=True)
class PerspectiveHeadPose:
    """The head's pose in each frame under a pinhole camera, relative to the neutral.

    Attributes
    ----------
    rotation : (f, 3, 3) float
        Camera-frame rotation taking the neutral head to the frame's (as
        :class:`~autofdp.capture.pose.HeadPose`'s).
    translation : (f, 3) float
        Where the model's pivot goes, camera space.
    camera : PinholeCamera
    model : (478, 3) float
        The neutral in camera space.
    pivot : (3,) float
        The mean of the model's rigid points, the point the head turns about.
    z_reference : float
        :func:`reference_depth` of the neutral.
    residual : (f,) float
        Weighted RMS reprojection error of the rigid points, px.
    """

    rotation: np.ndarray
    translation: np.ndarray
    camera: PinholeCamera
    model: np.ndarray
    pivot: np.ndarray
    z_reference: float
    residual: np.ndarray

    def to_neutral(self, points: np.ndarray) -> np.ndarray:
        """Frame points ``(f, n, 3)`` (track frame; n = all 478 landmarks, or the first n)
        brought back into the neutral head's place ``(f, n, 3)``, track frame.

        Each point is put on its camera ray at the depth the fitted model gives its landmark,
        turned back with the head and seen again by the neutral's camera: what moved on the
        face moves, and the head's turn and the camera's perspective are taken out.
        """
        n = points.shape[1]
        model = self.model[:n] - self.pivot
        placed = np.einsum("fij,nj->fni", self.rotation, model) + self.translation[:, None]
        depth = -placed[..., 2]
        ray = self.camera.unproject(points[..., :2], depth)
        back = np.einsum("fni,fij->fnj", ray - self.translation[:, None], self.rotation)
        return to_track(back + self.pivot, self.camera, self.z_reference)


def perspective_head_pose(points: np.ndarray, neutral: NeutralFace, camera: PinholeCamera
                          ) -> PerspectiveHeadPose:
    """Fit the neutral's rigid points to each frame ``points (f, 478, 3)`` (no NaN rows).

    Starts from the similarity of :func:`~autofdp.capture.pose.head_pose` (the head's image
    scale gives its distance), fits, then refits with each point weighted by
    ``1 / (1 + (r / 2 m)^2)`` (r its reprojection error, m the frame's median) so that one
    misplaced point cannot tilt the head.
    """
    z_reference = reference_depth(neutral)
    model = neutral_model(neutral.points, camera, z_reference)
    pivot = model[RIGID_LANDMARKS].mean(axis=0)
    rigid = model[RIGID_LANDMARKS] - pivot
    image = points[:, RIGID_LANDMARKS, :2]
    scale, rotation, _ = similarity(neutral.points[RIGID_LANDMARKS][None],
                                    points[:, RIGID_LANDMARKS])
    centre_xy = image.mean(axis=1)
    translation = camera.unproject(centre_xy, -pivot[2] / scale)
    weights = np.ones(image.shape[:2])
    for _ in range(2):
        rotation, translation = fit_rigid(rigid, image, camera, rotation, translation, weights)
        q = np.einsum("fij,nj->fni", rotation, rigid) + translation[:, None]
        error = np.linalg.norm(camera.project(q) - image, axis=2)
        m = np.median(error, axis=1, keepdims=True) + 1e-9
        weights = 1.0 / (1.0 + (error / (2 * m)) ** 2)
    rms = np.sqrt((weights * error ** 2).sum(axis=1) / weights.sum(axis=1))
    return PerspectiveHeadPose(rotation=rotation, translation=translation, camera=camera,
                               model=model, pivot=pivot, z_reference=z_reference, residual=rms)


def estimate_focal(points: np.ndarray, neutral: NeutralFace, size: tuple[int, int],
                   heights: np.ndarray = FOCAL_HEIGHTS) -> float:
    """The focal length (px) under which the rigid points fit the take best.

    Parameters
    ----------
    points : (f, 478, 3) float
        The take's landmarks (no NaN rows).
    neutral : NeutralFace
    size : (int, int)
        Image width, height, px.
    heights : (k,) float
        Candidate focal lengths in image heights.

    Returns
    -------
    float
        The candidate with the least summed squared reprojection error of the rigid points,
        refined by a parabola through it and its neighbours (in log focal).
    """
    candidates = np.asarray(heights, float) * size[1]
    cost = np.array([np.sum(perspective_head_pose(
        points, neutral, PinholeCamera.for_image(size, f)).residual ** 2) for f in candidates])
    k = int(np.argmin(cost))
    if 0 < k < len(cost) - 1:
        x = np.log(candidates[k - 1:k + 2])
        a, b, _ = np.polyfit(x, cost[k - 1:k + 2], 2)
        if a > 0:
            return float(np.exp(np.clip(-b / (2 * a), x[0], x[2])))
    return float(candidates[k])
