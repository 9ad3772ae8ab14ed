"""Sharpening labelled feature points on the mesh's own geometry.

The detector is trained on photographs; where the surface is sharper than it, the surface wins
(which rule each FDP takes is in ``autofdp/data/fdp_landmarks.csv``, read by
:mod:`autofdp.label.fdp_map`): eye corners and lid midpoints at the eye openings
(:mod:`autofdp.label.openings`), the inner lip points on the two sides of a lip slit or at the
bottom of the lip valley (:mod:`autofdp.label.lips`), the nose tip, 9.15, the jaw corners and
the chin here. Meshes with closed openings (lips joined by triangles, eyes triangulated over)
keep the landmark. All work is in the face frame (x = the face's left, y up, z forward), lengths
in ES0, so that nothing depends on the file's orientation or units.
"""

from __future__ import annotations

import logging

import numpy as np

from autofdp.fapu import FaceFrame
from autofdp.label.fdp_map import FdpEstimate, landmark_rules
from autofdp.label.lips import joined_lip_corners, lip_contact_points
from autofdp.label.openings import boundary_loops, find_openings
from autofdp.label.scene import LabelScene

logger = logging.getLogger(__name__)


def holes_only(loops: list[np.ndarray], components: np.ndarray) -> list[np.ndarray]:
    """The loops that can be openings: not the only border of their part.

    A part with one border loop has no hole: the loop is its outline (a strip of eyelashes,
    a patch), and a lid or lip point snapped to it would sit on the strip's far edge (MakeHuman's
    lower-lash helper gave its lower edge for the top lid). A hole is a loop of a part that has
    another border too (a skin's eye and mouth openings, an eye film's inner rim).
    """
    if not loops:
        return loops
    part = np.array([components[loop[0]] for loop in loops])
    count = np.bincount(part)
    return [loop for loop, p in zip(loops, part, strict=True) if count[p] > 1]


def refine_on_geometry(
    scene: LabelScene, estimates: dict[str, FdpEstimate], frame: FaceFrame, es0: float
) -> None:
    """Sharpen corners, lid and lip midpoints, nose tip and chin on the geometry (in place)."""
    face_v = frame.to_face(scene.vertices)
    face_fdp = {i: frame.to_face(e.point[None])[0] for i, e in estimates.items()}
    loops = holes_only(boundary_loops(scene.faces), scene.components)
    openings = find_openings(face_v, loops, face_fdp, es0, _skin_distance(scene, estimates, loops))
    rules = {r.fdp: r.refine for r in landmark_rules()}

    def put(fdp: str, p: np.ndarray, how: str) -> None:
        estimates[fdp].point = frame.origin + p @ frame.axes
        estimates[fdp].method = f"landmark+{how}"

    corner_side = {"3.7": ("left_eye", 1), "3.11": ("left_eye", -1), "3.8": ("right_eye", 1),
                   "3.12": ("right_eye", -1), "2.4": ("mouth", 1), "2.5": ("mouth", -1)}
    mids = {"3.1": ("left_eye", True), "3.3": ("left_eye", False), "3.2": ("right_eye", True),
            "3.4": ("right_eye", False), "2.2": ("mouth", True), "2.3": ("mouth", False)}
    if openings.mouth is None and {"8.1", "8.2"} <= set(face_fdp):
        if not lip_contact_points(scene, estimates, face_v, face_fdp, frame, es0):
            joined_lip_corners(scene, estimates, face_v, face_fdp, frame, es0)
        face_fdp = {i: frame.to_face(e.point[None])[0] for i, e in estimates.items()}
    for fdp, refine in rules.items():
        if fdp not in estimates or estimates[fdp].method.endswith(("lip_contact", "lip_valley")):
            continue
        p = face_fdp[fdp]
        if fdp in corner_side and (loop := getattr(openings, corner_side[fdp][0])) is not None:
            put(fdp, refine_corner(face_v, loop, p, corner_side[fdp][1], es0), "opening")
        elif fdp in mids and (loop := getattr(openings, mids[fdp][0])) is not None:
            put(fdp, refine_mid(face_v, loop, p, mids[fdp][1]), "opening")
        elif refine == "nose_tip":
            put(fdp, refine_nose_tip(face_v[scene.used], p, es0), "nose_tip")
        elif refine == "subnasale" and {"9.3", "8.1"} <= set(face_fdp):
            profile = _midline_profile(scene, frame, face_fdp["8.1"][1], face_fdp["9.3"][1], es0)
            put(fdp, refine_subnasale(profile, p, face_fdp["9.3"], face_fdp["8.1"]), "subnasale")
        elif refine == "jaw_corner":
            side = 1.0 if fdp == "2.13" else -1.0
            # Around the landmark's depth, not the whole side of the head: behind the jaw,
            # below the ear, the neck bulges out as far as the jaw does.
            depths = p[2] + np.linspace(-0.6, 0.6, 49) * es0
            local = np.stack([np.full_like(depths, 4.0 * side * es0), np.full_like(depths, p[1]),
                              depths], axis=1)
            hits = _cast_face(scene, frame, local, np.array([-side, 0.0, 0.0]))
            z = refine_jaw_corner(hits, p, side, es0)
            point = _cast_face(scene, frame, np.array([[4.0 * side * es0, p[1], z]]),
                               np.array([-side, 0.0, 0.0]))
            if len(point):
                put(fdp, point[0], "jaw_side")
        elif refine == "chin":
            profile = _midline_profile(scene, frame, p[1] - 0.5 * es0, p[1] + 0.2 * es0, es0)
            put(fdp, refine_chin(profile, p, es0), "chin")


def _skin_distance(
    scene: LabelScene, estimates: dict[str, FdpEstimate], loops: list[np.ndarray]
) -> list[float]:
    """Per boundary loop, the mean distance of its vertices from the skin (mesh units)."""
    from scipy.spatial import cKDTree

    skin = scene.skin_part(np.stack([e.point for e in estimates.values()]))
    used = scene.used
    tree = cKDTree(scene.vertices[used[scene.components[used] == skin]])
    return [float(tree.query(scene.vertices[loop])[0].mean()) for loop in loops]


def cast_in_face_frame(
    scene: LabelScene, frame: FaceFrame, origins: np.ndarray, direction: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rays from ``origins (n, 3)`` along ``direction (3,)``, all in the face frame.

    Returns
    -------
    points : (n, 3) float
        First surface points in the face frame; nan where a ray meets nothing.
    face : (n,) int
        Their triangles; -1 where a ray meets nothing.
    """
    world = frame.origin + np.asarray(origins, float) @ frame.axes
    directions = np.ascontiguousarray(np.broadcast_to(direction @ frame.axes, world.shape))
    hits = scene.caster.cast(world, directions)
    points = np.full(world.shape, np.nan)
    points[hits.hit] = frame.to_face(hits.point[hits.hit])
    return points, hits.face


def _cast_face(
    scene: LabelScene, frame: FaceFrame, origins: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """The hits ``(k, 3)`` of :func:`cast_in_face_frame`, rays that meet nothing left out."""
    points, face = cast_in_face_frame(scene, frame, origins, direction)
    return points[face >= 0]


def _midline_profile(
    scene: LabelScene, frame: FaceFrame, y_low: float, y_high: float, es0: float, samples: int = 80
) -> np.ndarray:
    """The midline profile between two heights as the front sees it: ``(k, 3)``, face frame."""
    y = np.linspace(y_low, y_high, samples)
    local = np.stack([np.zeros(samples), y, np.full(samples, 4.0 * es0)], axis=1)
    return _cast_face(scene, frame, local, np.array([0.0, 0.0, -1.0]))


def refine_corner(
    face_vertices: np.ndarray, loop: np.ndarray, point: np.ndarray, outward: float, es0: float
) -> np.ndarray:
    """The opening's corner on the side of ``point``: its sharpest turn near its end along x.

    ``outward`` is +1 for a corner at the opening's +x end, -1 for the -x end. Among the loop's
    vertices within 0.1 ES0 of its extreme along x, the corner is where the loop turns most
    sharply (the angle between the loop 0.04 ES0 before and after, measured along it, so the
    mesh's density does not change it). The extreme vertex itself flipped between two vertices
    5.6 % of ES0 apart at ICT's inner eye corner when the frame turned a fraction of a degree.
    """
    p = face_vertices[loop]
    x = outward * p[:, 0]
    near = np.flatnonzero(x > x.max() - 0.1 * es0)
    closed = np.vstack([p, p[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    total = arc[-1]
    if total <= 0:
        return p[np.argmax(x)]

    def at(length: np.ndarray) -> np.ndarray:
        length = np.mod(length, total)
        return np.stack([np.interp(length, arc, closed[:, d]) for d in range(3)], axis=1)

    step = 0.04 * es0
    before, after = at(arc[near] - step) - p[near], at(arc[near] + step) - p[near]
    cos = np.einsum("nd,nd->n", before, after) / np.maximum(
        np.linalg.norm(before, axis=1) * np.linalg.norm(after, axis=1), 1e-300)
    return p[near[np.argmax(cos)]]  # the smallest angle between the two ways along the loop


def refine_mid(
    face_vertices: np.ndarray, loop: np.ndarray, point: np.ndarray, upper: bool
) -> np.ndarray:
    """The opening's edge above (``upper``) or below it, halfway between its two ends.

    MPEG-4 puts 3.1-3.4 at the centre of the eyelid and 2.2/2.3 at the middle of the lips:
    the opening's own ends define "centre" better than the landmark's x.
    """
    p = face_vertices[loop]
    point = point.copy()
    point[0] = 0.5 * (p[:, 0].min() + p[:, 0].max())
    center_y = 0.5 * (p[:, 1].max() + p[:, 1].min())
    side = p[:, 1] >= center_y if upper else p[:, 1] < center_y
    candidates = p[side]
    if len(candidates) == 0:
        return point
    return candidates[np.argmin(np.abs(candidates[:, 0] - point[0]))]


def refine_nose_tip(face_vertices: np.ndarray, point: np.ndarray, es0: float) -> np.ndarray:
    """The most protruding vertex (largest z) within 0.2 ES0 of ``point``."""
    near = np.linalg.norm(face_vertices - point, axis=1) < 0.2 * es0
    if not near.any():
        return point
    p = face_vertices[near]
    return p[np.argmax(p[:, 2])]


#: Forward part of the surface normal where the chin point sits: the chin's lower contour as a
#: frontal photograph shows it (the ICT makers' chin vertex has a normal z of 0.6).
CHIN_FACING = 0.55


def refine_chin(profile: np.ndarray, point: np.ndarray, es0: float) -> np.ndarray:
    """Where the midline profile, going down over the chin, turns to face 57 degrees down.

    The detector puts 2.1 on the chin's silhouette in the image; on the mesh that is where the
    surface stops facing the viewer. Taken on the profile and interpolated between its samples
    (not the lowest vertex above a normal threshold, which jumped from vertex to vertex: 7.9 %
    of ES0 on a subdivided copy), it moves smoothly with the mesh and the frame.

    Parameters
    ----------
    profile : (k, 3) float
        The midline profile (face frame), sorted by height, as the front sees it.
    point : (3,) float
        The landmark's estimate (face frame).
    es0 : float
    """
    window = (profile[:, 1] > point[1] - 0.4 * es0) & (profile[:, 1] < point[1] + 0.15 * es0)
    p = profile[window]
    if len(p) < 5:
        return point
    tangent = np.gradient(p[:, 1:], axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    facing = tangent[:, 0]  # the normal (0, -t_z, t_y) has z = t_y
    # From the chin's front-most point down, while the profile is continuous (below the
    # chin the front's rays pass it and land on the neck, far behind).
    i = int(np.argmax(p[:, 2]))
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    limit = 4 * np.median(step)
    while i > 0 and facing[i - 1] >= CHIN_FACING and step[i - 1] < limit:
        i -= 1
    if i == 0 or step[i - 1] >= limit:
        return p[i]
    # interpolate to the crossing of CHIN_FACING between samples i - 1 and i
    t = (facing[i] - CHIN_FACING) / max(facing[i] - facing[i - 1], 1e-12)
    return p[i] + np.clip(t, 0.0, 1.0) * (p[i - 1] - p[i])


def refine_jaw_corner(side_hits: np.ndarray, point: np.ndarray, side: float, es0: float) -> float:
    """Depth (face-frame z) of the jaw corner 2.13/2.14 at the landmark's height.

    The detector puts the jaw corners on the face's outline in the image; back-projected, a
    point on the outline lands anywhere along the side of the jaw, which the view grazes
    (15-25 % of ES0 apart between a mesh and its moved copy). The side of the jaw at that
    height is nearly a wall facing sideways: take the middle of its outermost part, weighted
    by how near each sample is to the outermost, which a small turn of the frame hardly moves.

    Parameters
    ----------
    side_hits : (k, 3) float
        Surface points (face frame) that rays cast inward from the side met at the landmark's
        height, in order of depth.
    point : (3,) float
        The landmark's estimate (face frame).
    side : float
        +1 for the face's left (2.13), -1 for its right.
    es0 : float

    Returns
    -------
    float
        The depth, or the landmark's own when the rays found no side of the jaw.
    """
    out = side * side_hits[:, 0]
    jaw = out > 0.3 * es0
    if jaw.sum() < 3:
        return float(point[2])
    # The jaw's bulge: the widest hit that is a peak inside the window (behind the jaw the
    # neck rises toward the ear; where it reaches the window's end it is not a peak), then
    # the outermost stretch around it.
    inner = np.zeros(len(out), bool)
    inner[2:-2] = (out[2:-2] >= out[1:-3]) & (out[2:-2] >= out[3:-1]) & jaw[2:-2]
    if not inner.any():
        return float(point[2])
    top = int(np.argmax(np.where(inner, out, -np.inf)))
    wall = out > out[top] - 0.03 * es0
    lo = hi = top
    while lo > 0 and wall[lo - 1]:
        lo -= 1
    while hi < len(out) - 1 and wall[hi + 1]:
        hi += 1
    # Weighted by how near the outermost each sample is (no hard cut at the stretch's ends).
    weight = np.exp(-(((out[top] - out[lo : hi + 1]) / (0.02 * es0)) ** 2))
    return float(weight @ side_hits[lo : hi + 1, 2] / weight.sum())


def refine_subnasale(
    profile: np.ndarray, point: np.ndarray, nose_tip: np.ndarray, lip_top: np.ndarray
) -> np.ndarray:
    """9.15, the bottom middle of the nose: the deepest point of the midline profile.

    Between the nose tip and the upper lip the midline profile runs back under the columella
    and out again over the philtrum; the junction (subnasale) is its deepest point. The
    detector's landmark sits on the columella, whose underside the frontal rays graze.

    Parameters
    ----------
    profile : (k, 3) float
        The midline profile as seen from the front (first hits of rays along -z at x = 0),
        face frame.
    point, nose_tip, lip_top : (3,) float
        The landmark's 9.15, 9.3 and 8.1, face frame.
    """
    top, bottom = nose_tip[1], lip_top[1]
    band = (profile[:, 1] < top) & (profile[:, 1] > bottom + 0.25 * (top - bottom))
    if not top > bottom or band.sum() < 4:
        return point
    p = profile[band]
    p = p[np.argsort(-p[:, 1])]  # from the nose tip down
    # The profile first runs back under the columella (|dz| > |dy|), then down the philtrum
    # (|dy| > |dz|): subnasale is where it turns, the first step steeper than 45 degrees
    # after the deepest run backward.
    step = np.diff(p, axis=0)
    back = (step[:, 2] < 0) & (np.abs(step[:, 2]) > np.abs(step[:, 1]))
    if not back.any():
        return p[np.argmin(p[:, 2])]
    after = np.arange(len(step)) > np.flatnonzero(back).max()
    steep = np.flatnonzero(after & (np.abs(step[:, 1]) >= np.abs(step[:, 2])))
    return p[steep[0]] if len(steep) else p[np.argmin(p[:, 2])]
