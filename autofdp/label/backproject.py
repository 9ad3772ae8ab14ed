"""Back-projection of image landmarks to the surface, and their consensus over several views.

Each view gives, per landmark, the first surface point its pixel's ray meets. A view is
discarded for a landmark when the ray misses, meets the surface at a grazing angle, or meets a
surface facing away from the face (the landmark is hidden behind the nose, say, and the ray
lands on the occluder). The surviving points are combined robustly: the medoid first (a point
that other views agree with), then the mean of the points near it, pulled back onto the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.render.camera import Camera
from autofdp.render.raycast import SurfaceCaster

#: Below this |cos| between ray and surface normal a hit is too grazing to trust (75 degrees).
MIN_COS_INCIDENCE = 0.26


@dataclass(frozen=True)
class ViewHits:
    """Back-projected landmarks of one view.

    Attributes
    ----------
    point : (k, 3) float
        Surface points in the rendered (canonical) frame; nan where invalid.
    face : (k,) int64
        Triangle hit; -1 where invalid.
    valid : (k,) bool
        The landmark was seen on a surface facing the camera, not grazing.
    weight : (k,) float
        Trust in each hit: |cos incidence| times the detector's confidence.
    raw_point : (k, 3) float
        The first hit whatever its angle (nan where the ray missed): a last resort.
    """

    point: np.ndarray
    face: np.ndarray
    valid: np.ndarray
    weight: np.ndarray
    raw_point: np.ndarray


def backproject(
    caster: SurfaceCaster,
    camera: Camera,
    xy: np.ndarray,
    confidence: float = 1.0,
    z: np.ndarray | None = None,
    depth_tolerance: float | None = None,
) -> ViewHits:
    """Back-project landmark pixels ``xy (k, 2)`` of one view onto the surface.

    Parameters
    ----------
    z : (k,) float, optional
        The detector's relative depth of each landmark, pixels (larger = farther).
    depth_tolerance : float, optional
        World units. With ``z``, a hit whose distance differs from the depth the detector
        expects by more than this is invalid: a landmark on the silhouette (chin, jaw line)
        whose pixel falls just outside the face otherwise lands on the neck far behind, and a
        hidden one lands on whatever hides it.
    """
    hits = caster.cast_pixels(camera, xy)
    finite = np.isfinite(xy).all(axis=1)
    valid = hits.hit & finite & (hits.cos_incidence >= MIN_COS_INCIDENCE)
    if z is not None and depth_tolerance is not None and valid.sum() >= 3:
        world_per_pixel = np.median(hits.distance[valid]) / camera.focal
        offset = hits.distance[valid] - z[valid] * world_per_pixel
        expected = np.median(offset) + z * world_per_pixel
        valid &= np.abs(hits.distance - expected) < depth_tolerance
    # The hit triangle must face the camera (a back face means we went through a hole).
    origins, directions = camera.rays(np.where(finite[:, None], xy, 0.0))
    facing = np.einsum("nd,nd->n", caster.face_normals[np.maximum(hits.face, 0)], directions) < 0
    valid &= facing
    point = np.where(valid[:, None], hits.point, np.nan)
    weight = np.where(valid, hits.cos_incidence * confidence, 0.0)
    return ViewHits(point, np.where(valid, hits.face, -1), valid, weight, hits.point)


@dataclass(frozen=True)
class Consensus:
    """Landmark positions agreed over views.

    Attributes
    ----------
    point : (k, 3) float
        Consensus surface points (canonical frame); nan where no view saw the landmark.
    spread : (k,) float
        Median distance of the agreeing views' points from the consensus, world units.
    views : (k,) int
        Number of views that agree.
    valid : (k,) bool
    """

    point: np.ndarray
    spread: np.ndarray
    views: np.ndarray
    valid: np.ndarray


def combine_views(
    views: list[ViewHits], inlier_radius: float, iterations: int = 8, first: int | None = 0
) -> Consensus:
    """Robust consensus of the same landmarks seen in several views.

    A weighted mean whose weights fall off smoothly with the distance from the consensus
    (Welsch's M-estimator, ``exp(-(d / inlier_radius)^2)``), iterated from where view
    ``first``'s ray meets the surface, unless the best-supported view's point leads to a group
    of views with more than twice the support.
    Hard inlier cut-offs made the result jump whenever a view's point crossed the radius
    (several percent of ES0 between a mesh and its moved copy); where the views fall into two
    groups (a nostril's edge, 16 % of ES0 apart on the Lee Perry-Smith scan), starting from the
    best-supported one flipped between them when a third view came and went.

    Parameters
    ----------
    views : list of ViewHits
        One per view, all with the same k landmarks.
    inlier_radius : float
        World units; the scale of the fall-off (a few percent of ES0): a view's point twice
        this far from the consensus counts 2 % as much as one on it.
    iterations : int
        Re-weighting rounds.
    first : int, optional
        The view to start from (the frontal one), or None for the best-supported.
    """
    points = np.stack([v.point for v in views])  # (v, k, 3)
    weights = np.stack([v.weight for v in views])  # (v, k)
    valid = np.stack([v.valid for v in views])
    p = np.nan_to_num(np.transpose(points, (1, 0, 2)))  # (k, v, 3)
    w = np.where(valid.T, weights.T, 0.0)  # (k, v)
    # Start: the view whose point has the most (smoothly weighted) support from the others.
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    support = np.einsum("kj,kij->ki", w, np.exp(-((d / inlier_radius) ** 2)))
    support = np.where(valid.T, support, -1.0)
    k = np.arange(p.shape[0])

    def settle(center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(iterations):
            dist = np.linalg.norm(p - center[:, None, :], axis=-1)
            a = w * np.exp(-((dist / inlier_radius) ** 2))
            total = a.sum(axis=1)
            center = np.where(total[:, None] > 0,
                              np.einsum("kv,kvd->kd", a, p) / np.maximum(total, 1e-300)[:, None],
                              center)
        return center, total

    center, total = settle(p[k, np.argmax(support, axis=1)])
    if first is not None and first < len(views):
        # From where the first view's ray meets the surface, seen squarely or not; kept where
        # the views there carry at least half the support of the best-supported group.
        raw = views[first].raw_point
        known = np.isfinite(raw).all(axis=1)
        mine, mine_total = settle(np.where(known[:, None], raw, center))
        keep = known & (mine_total >= 0.5 * total) & (mine_total > 0)
        center[keep], total[keep] = mine[keep], mine_total[keep]
    dist = np.linalg.norm(p - center[:, None, :], axis=-1)
    inlier = valid.T & (dist < inlier_radius)
    any_view = valid.any(axis=0) & (total > 0)
    center[~any_view] = np.nan
    spread = np.array(
        [np.median(dist[i, inlier[i]]) if inlier[i].any() else np.inf for i in k], float
    )
    return Consensus(center, spread, inlier.sum(axis=1), any_view)


def closest_to_ray(
    caster: SurfaceCaster,
    origin: np.ndarray,
    direction: np.ndarray,
    near: float,
    far: float,
    samples: int = 64,
) -> np.ndarray:
    """The surface point nearest to a ray between distances ``near`` and ``far``: ``(3,)``.

    For a landmark on the silhouette whose ray just misses the surface (or meets what lies
    behind it) this is the silhouette point it marks.
    """
    t = np.linspace(near, far, samples)
    along = origin + t[:, None] * direction
    surface, _, _ = caster.closest(along)
    offset = surface - origin
    off_ray = np.linalg.norm(offset - np.outer(offset @ direction, direction), axis=1)
    return surface[np.argmin(off_ray)]
