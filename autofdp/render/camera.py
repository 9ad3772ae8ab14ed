"""The pinhole camera: pose, projection, pixel rays, and cameras aimed at points.

Camera frame (OpenGL): ``pose`` is camera-to-world; the camera looks along its own -Z with +Y
up in the image. :meth:`Camera.project` gives pixel coordinates with the origin at the top-left
corner of the image and pixel centres at integer + 0.5, the convention of ``docs/design.md``.
Plain numpy: nothing here touches OpenGL.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    pose : (4, 4) float
        Camera-to-world transform; the camera looks along its -Z, +Y is image up.
    yfov : float
        Vertical field of view, radians.
    width, height : int
        Image size, pixels.
    """

    pose: np.ndarray
    yfov: float
    width: int
    height: int

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels)."""
        return 0.5 * self.height / np.tan(0.5 * self.yfov)

    @property
    def eye(self) -> np.ndarray:
        """Camera centre ``(3,)`` in world coordinates."""
        return self.pose[:3, 3]

    @property
    def forward(self) -> np.ndarray:
        """Unit viewing direction ``(3,)`` in world coordinates."""
        return -self.pose[:3, 2]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Parameters
        ----------
        points : (n, 3) float
            World coordinates.

        Returns
        -------
        xy : (n, 2) float
            Image pixels, origin top-left, y down.
        depth : (n,) float
            Distance along the viewing direction, world units (positive in front).
        """
        world_to_cam = np.linalg.inv(self.pose)
        cam = np.asarray(points, float) @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        depth = -cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = self.focal * cam[:, 0] / depth + 0.5 * self.width
            y = -self.focal * cam[:, 1] / depth + 0.5 * self.height
        return np.stack([x, y], axis=1), depth

    def rays(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through image points.

        Parameters
        ----------
        xy : (n, 2) float
            Image pixels, origin top-left (pixel centres at integer + 0.5).

        Returns
        -------
        origins : (n, 3) float
        directions : (n, 3) float
            Unit vectors, world coordinates.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        d_cam = np.stack(
            [
                (xy[:, 0] - 0.5 * self.width) / self.focal,
                -(xy[:, 1] - 0.5 * self.height) / self.focal,
                -np.ones(len(xy)),
            ],
            axis=1,
        )
        d = d_cam @ self.pose[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.eye, d.shape).copy(), d


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world pose ``(4, 4)`` at ``eye`` looking at ``target`` with ``up`` roughly up."""
    eye = np.asarray(eye, float)
    back = eye - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross(np.asarray(up, float), back)
    if np.linalg.norm(right) < 1e-9:  # up parallel to the view: pick any perpendicular
        right = np.cross([1.0, 0.0, 0.0] if abs(back[0]) < 0.9 else [0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, true_up, back, eye
    return pose


def framing_camera(
    points: np.ndarray,
    view_dir: np.ndarray,
    up: np.ndarray,
    width: int,
    height: int,
    *,
    yfov: float = 0.5,
    margin: float = 1.1,
    center: np.ndarray | None = None,
) -> Camera:
    """A camera looking along ``view_dir`` that fits ``points`` in the image.

    Parameters
    ----------
    points : (n, 3) float
        World points to fit (e.g. the mesh, or the face's landmarks).
    view_dir : (3,) float
        Direction the camera looks (toward the object), world coordinates.
    up : (3,) float
        World direction that should appear up in the image.
    width, height : int
        Image size, pixels.
    yfov : float
        Vertical field of view, radians.
    margin : float
        Scale of the fitted extent (1 = points touch the border).
    center : (3,) float, optional
        Point to aim at; default the centre of the points' bounding box in the view.
    """
    points = np.asarray(points, float)
    view_dir = np.asarray(view_dir, float) / np.linalg.norm(view_dir)
    pose0 = look_at(-view_dir, np.zeros(3), up)
    right, true_up = pose0[:3, 0], pose0[:3, 1]
    u, v = points @ right, points @ true_up
    if center is None:
        center = (
            right * 0.5 * (u.min() + u.max())
            + true_up * 0.5 * (v.min() + v.max())
            + view_dir * np.median(points @ view_dir)
        )
    half_w = margin * 0.5 * (u.max() - u.min())
    half_h = margin * 0.5 * (v.max() - v.min())
    tan_half = np.tan(0.5 * yfov)
    half_extent = max(half_h, half_w * height / width)
    depth_front = (points - center) @ view_dir
    distance = half_extent / tan_half - depth_front.min()
    distance = max(distance, 1e-6 + (depth_front.max() - depth_front.min()))
    eye = center - view_dir * distance
    return Camera(pose=look_at(eye, center, true_up), yfov=yfov, width=width, height=height)

