"""The views: landmarks detected in several views around the frontal one, back-projected.

Each view is the frontal camera orbited about the face (:data:`DEFAULT_VIEWS`, yaw and pitch
in degrees); a landmark counts in a view only where its ray meets the surface near the depth
the detector expects (:data:`DEPTH_TOLERANCE`). The frontal view alone places the face's
outline (:func:`onto_frontal_rays`) and the points no view placed (:func:`silhouette_points`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.detect.landmarks import FaceLandmarks, LandmarkDetector
from autofdp.errors import MeshError
from autofdp.label.backproject import ViewHits, backproject, closest_to_ray
from autofdp.label.orient import rotation_about
from autofdp.label.scene import LabelScene
from autofdp.render.camera import Camera

#: Views around the frontal one, (yaw, pitch) in degrees about the face's y and x axes.
DEFAULT_VIEWS = ((0, 0), (-20, 0), (20, 0), (-35, 0), (35, 0), (0, -15), (0, 15))


#: A back-projected landmark farther than this (in ES0) from the depth the detector expects
#: for it is hidden or off the silhouette in that view.
DEPTH_TOLERANCE = 0.35


def views_around(camera: Camera, center: np.ndarray, views: tuple) -> list[Camera]:
    """Cameras orbiting ``center`` by (yaw, pitch) degrees about the camera's own up/right."""
    cams = []
    for yaw, pitch in views:
        rot = rotation_about(camera.pose[:3, 1], yaw) @ rotation_about(camera.pose[:3, 0], pitch)
        pose = np.eye(4)
        pose[:3, :3] = rot @ camera.pose[:3, :3]
        pose[:3, 3] = center + rot @ (camera.eye - center)
        cams.append(Camera(pose=pose, yfov=camera.yfov, width=camera.width, height=camera.height))
    return cams


#: MediaPipe's face-outline points the rig uses: jaw corners (2.14, 2.13), chin corners (2.12,
#: 2.11) and hairline (11.1-11.3). The frontal view grazes the surface there.
_OUTLINE = (172, 397, 176, 400, 10, 103, 332)


def onto_frontal_rays(
    consensus, fallback: np.ndarray, camera: Camera, landmarks: FaceLandmarks
) -> None:
    """Put the face-outline points on their rays in the frontal view (in place).

    ``consensus`` (:func:`combine_views`) and ``fallback (478, 3)`` (for the points no view
    placed) are changed.

    Each view's face outline is a different line on the face, so the views' consensus mixes
    them (the jaw corners' height moved by 5 % of ES0 between a mesh and its moved copy). The
    frontal view's own ray fixes where the point is across the face; the jaw corners then
    find their depth on the side of the jaw (:func:`autofdp.label.refine.refine_jaw_corner`), the
    others on the surface nearest the ray.
    """
    ids = list(_OUTLINE)
    origins, directions = camera.rays(landmarks.xy[ids])
    for k, i in enumerate(ids):
        target = consensus.point if consensus.valid[i] else fallback
        if np.isfinite(target[i]).all():
            along = (target[i] - origins[k]) @ directions[k]
            target[i] = origins[k] + directions[k] * along


def silhouette_points(
    scene: LabelScene, camera: Camera, landmarks: FaceLandmarks, hits: ViewHits, es: float
) -> np.ndarray:
    """Fallback positions ``(478, 3)`` for landmarks no view placed: nearest to their rays."""
    origins, directions = camera.rays(landmarks.xy)
    depth = np.median(np.linalg.norm(hits.point[hits.valid] - camera.eye, axis=1))
    out = np.full((len(landmarks.xy), 3), np.nan)
    for i in np.flatnonzero(~hits.valid):
        out[i] = closest_to_ray(scene.caster, origins[i], directions[i], depth - 1.5 * es,
                                depth + 1.5 * es)
    return out


@dataclass
class Views:
    """The views in which the detector found the face, in the order of ``options.views``.

    Attributes
    ----------
    hits : list of ViewHits
        Each view's landmarks back-projected (working coordinates).
    landmarks : list of FaceLandmarks
        Each view's detection.
    cameras : list of Camera
    first_image : (h, w, 3) uint8
        The picture of the first view that found the face.
    frontal_seen : bool
        The frontal view (0, 0) found it (and is ``hits[0]``).
    """

    hits: list[ViewHits]
    landmarks: list[FaceLandmarks]
    cameras: list[Camera]
    first_image: np.ndarray
    frontal_seen: bool


def detect_views(
    scene: LabelScene,
    detector: LandmarkDetector,
    camera: Camera,
    center: np.ndarray,
    es_guess: float,
    views: tuple[tuple[float, float], ...],
) -> Views:
    """Detect and back-project the landmarks in each view about ``center (3,)``.

    Raises
    ------
    MeshError
        When no view shows the face.
    """
    view_hits: list[ViewHits] = []
    landmark_sets: list[FaceLandmarks] = []
    cameras: list[Camera] = []
    frontal_image = None
    frontal_seen = False
    for k, cam in enumerate(views_around(camera, center, views)):
        image = scene.render(cam)
        # The frontal view starts the consensus and alone places the face's outline.
        lm = detector.detect(image, augment=k == 0)
        if not lm:
            continue
        frontal_seen |= k == 0 and tuple(views[0]) == (0, 0)
        if frontal_image is None:
            frontal_image = image
        view_hits.append(backproject(scene.caster, cam, lm.xy, confidence=float(lm.presence),
                                     z=lm.z, depth_tolerance=DEPTH_TOLERANCE * es_guess))
        landmark_sets.append(lm)
        cameras.append(cam)
    if not view_hits:
        raise MeshError(f"{scene.mesh.path}: landmarks were not found in any view")
    return Views(view_hits, landmark_sets, cameras, frontal_image, frontal_seen)
