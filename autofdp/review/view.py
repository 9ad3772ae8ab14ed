"""What the review window draws and where a click lands: markers, colours, picking, the view.

Plain numpy (the ray cast uses open3d's tensor ``RaycastingScene``, not a GUI), so it is tested
without a display. open3d's pinhole convention: ``intrinsic (3, 3)`` with pixel centres at
integer coordinates, ``extrinsic (4, 4)`` world-to-camera with the camera looking along +Z and
y down (OpenGL's camera turned half a turn about its x axis).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

#: Marker radius in ES0: normal, low confidence (and the pick distance for a marker click).
MARKER_RADIUS, LOW_MARKER_RADIUS, SELECTED_MARKER_RADIUS = 0.035, 0.06, 0.07
#: Label text height, ES0.
LABEL_HEIGHT = 0.075

GREEN, AMBER, RED = (0.16, 0.67, 0.24), (0.92, 0.59, 0.08), (0.86, 0.16, 0.16)
SELECTED_COLOUR, LABEL_COLOUR = (0.15, 0.45, 1.0), (0.05, 0.05, 0.05)
BASE_COLOUR = (0.78, 0.74, 0.70)


def confidence_colour(confidence: float) -> tuple[float, float, float]:
    """Marker RGB in [0, 1]: green >= 0.7, amber >= 0.4, red below (as the overview picture)."""
    return GREEN if confidence >= 0.7 else AMBER if confidence >= 0.4 else RED


def heat_colours(weights: np.ndarray) -> np.ndarray:
    """``(n,) float`` weights in [0, 1] -> ``(n, 3) float64`` RGB, blue -> cyan -> yellow -> red."""
    stops = np.array([[0.1, 0.2, 0.9], [0.0, 0.8, 0.9], [1.0, 0.9, 0.1], [0.9, 0.1, 0.05]])
    t = np.clip(np.asarray(weights, dtype=np.float64), 0.0, 1.0) * (len(stops) - 1)
    k = np.minimum(t.astype(int), len(stops) - 2)
    f = (t - k)[:, None]
    return stops[k] * (1 - f) + stops[k + 1] * f



def pixel_ray(intrinsic: np.ndarray, extrinsic: np.ndarray, x: float, y: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """The viewing ray through a window position.

    Parameters
    ----------
    intrinsic : (3, 3) float
        open3d pinhole matrix (pixel centres at integer coordinates).
    extrinsic : (4, 4) float
        World-to-camera (open3d: camera looks along +Z, y down).
    x, y : float
        Cursor position, pixels from the window's top-left corner (GLFW: a pixel spans
        ``[i, i+1)``, so its centre is ``i + 0.5``).

    Returns
    -------
    origin : (3,) float64
        Camera centre, world coordinates.
    direction : (3,) float64
        Unit ray direction, world coordinates.
    """
    rot, t = extrinsic[:3, :3], extrinsic[:3, 3]
    d_cam = np.linalg.solve(intrinsic, np.array([x - 0.5, y - 0.5, 1.0]))
    direction = rot.T @ d_cam
    return -rot.T @ t, direction / np.linalg.norm(direction)


def project_points(intrinsic: np.ndarray, extrinsic: np.ndarray, points: np.ndarray
                   ) -> np.ndarray:
    """``(k, 3)`` world points -> ``(k, 2)`` cursor positions (inverse of :func:`pixel_ray`)."""
    cam = np.asarray(points, float) @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    uv = cam @ intrinsic.T
    return uv[:, :2] / uv[:, 2:3] + 0.5


class SurfacePicker:
    """Cast one ray into the neutral mesh: which triangle, where.

    Parameters
    ----------
    vertices : (n, 3) float
        File-order vertices.
    faces : (m, 3) int
        Triangles.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.faces = np.asarray(faces, dtype=np.int64)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                                 o3d.core.Tensor(self.faces.astype(np.uint32)))

    def pick(self, origin: np.ndarray, direction: np.ndarray
             ) -> tuple[int, np.ndarray] | None:
        """First hit of the ray: ``(face id, (3,) surface point)``, or None for a miss."""
        ray = np.concatenate([origin, direction]).astype(np.float32)[None]
        hit = self.scene.cast_rays(self._o3d.core.Tensor(ray))
        t = float(hit["t_hit"].numpy()[0])
        if not np.isfinite(t):
            return None
        return int(hit["primitive_ids"].numpy()[0]), origin + t * direction


def face_view(vertices: np.ndarray, rig: Mapping, intrinsic: np.ndarray, width: int,
              height: int) -> tuple[np.ndarray, np.ndarray]:
    """The opening view: the head framed from the front, as the overview and videos frame it.

    Parameters
    ----------
    vertices : (n, 3) float
        Neutral file-order vertices, mesh units.
    rig : mapping
        The rig (its ``frame`` and ``fapu.ES0`` pick the head: :func:`autofdp.fapu.head_mask`).
    intrinsic : (3, 3) float
        The window's current open3d intrinsic; its principal point is kept (open3d refuses
        any other), its focal length replaced.
    width, height : int
        Window size, pixels.

    Returns
    -------
    intrinsic : (3, 3) float64
    extrinsic : (4, 4) float64
        open3d world-to-camera.
    """
    from autofdp.animate.video import face_camera

    camera = face_camera(vertices, rig, width, height)
    out = np.array(intrinsic, dtype=np.float64)
    out[0, 0] = out[1, 1] = camera.focal
    # OpenGL camera-to-world (looks along -Z, y up) -> open3d world-to-camera (+Z, y down)
    extrinsic = np.diag([1.0, -1.0, -1.0, 1.0]) @ np.linalg.inv(camera.pose)
    return out, extrinsic


def view_ray(control, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The ray through window position ``(x, y)`` of an open3d view control's camera."""
    params = control.convert_to_pinhole_camera_parameters()
    return pixel_ray(np.asarray(params.intrinsic.intrinsic_matrix), np.asarray(params.extrinsic),
                     x, y)


def view_project(control, points: np.ndarray) -> np.ndarray:
    """``(k, 3)`` mesh points -> ``(k, 2)`` window positions under a view control's camera."""
    params = control.convert_to_pinhole_camera_parameters()
    return project_points(np.asarray(params.intrinsic.intrinsic_matrix),
                          np.asarray(params.extrinsic), points)
