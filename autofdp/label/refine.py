"""Sharpening labelled feature points on the mesh's own geometry, and what the mesh lacks.

The detector is trained on photographs; where the surface is sharper than it, the surface wins
(the rules themselves are in :mod:`autofdp.label.fdp_map`): eye corners and lid midpoints at the eye
openings, the inner lip points on the two sides of a lip slit or at the bottom of the lip
valley, the nose tip, 9.15 and the chin. Also here: whether the eyes are shut or surfaced over
(the pupils are then estimated), and whether there is anything behind the lips (teeth, tongue).
All work is in the face frame (x = the face's left, y up, z forward), lengths in ES0.
"""

from __future__ import annotations

import logging

import numpy as np

from autofdp.detect.landmarks import FaceLandmarks
from autofdp.fapu import FaceFrame
from autofdp.label.fdp_map import (
    FdpEstimate,
    boundary_loops,
    find_openings,
    landmark_rules,
    lip_contact,
    refine_chin,
    refine_corner,
    refine_deepest_near,
    refine_jaw_corner,
    refine_mid,
    refine_nose_tip,
    refine_subnasale,
)
from autofdp.label.scene import LabelScene
from autofdp.render.camera import Camera

logger = logging.getLogger(__name__)

#: MediaPipe ids of the eyelid contours (from corner round the upper lid and back), per eye.
LEFT_LID = (362, 398, 384, 385, 386, 387, 388, 466, 263, 249, 390, 373, 374, 380, 381, 382)
RIGHT_LID = (33, 246, 161, 160, 159, 158, 157, 173, 133, 155, 154, 153, 145, 144, 163, 7)


def covered_eyes(
    scene: LabelScene, camera: Camera, image: np.ndarray, landmarks: FaceLandmarks
) -> dict[str, str]:
    """Pupils to estimate from the eyelid contour, with the reason: ``{"3.5": note}``.

    The iris model is trusted only where the picture shows an iris: a dark disc inside the
    eyelid contour. Otherwise it answers anyway (it draws open eyes on the Lee Perry-Smith
    scan's shut ones, and on ICT's untextured eyeballs it put a plausible iris in one eye and
    not in the other, so the two pupils came from different rules from one run to the next).
    Then the mesh says why: skin behind the middle of the lids (the ray meets the component
    most landmarks lie on) means the eye is shut or surfaced over; other geometry there is an
    eyeball without a visible iris; nothing there, an eye opening left as a hole. Only the
    first case is a shut eye (the note says "shut", and the lids do not measure IRISD0).
    """
    labels = scene.components
    out: dict[str, str] = {}
    luminance = image.astype(float) @ np.array([0.299, 0.587, 0.114])
    face = scene.caster.cast_pixels(camera, landmarks.xy)
    if not face.hit.any():
        return out
    skin = np.bincount(labels[scene.faces[face.face[face.hit], 0]]).argmax()
    for side, lid, pupil in (("left", LEFT_LID, "3.5"), ("right", RIGHT_LID, "3.6")):
        contour = landmarks.xy[list(lid)]
        dark = dark_iris_fraction(luminance, contour)
        logger.debug("%s eye: dark iris fraction %.3f", side, dark)
        if dark >= DARK_IRIS_FRACTION:
            continue
        middle = scene.caster.cast_pixels(camera, contour.mean(axis=0)[None])
        if not middle.hit[0]:
            out[pupil] = (f"{side} eye opening is a hole (no eyeball): pupil estimated as the "
                          "centre of the eyelid contour")
        elif labels[scene.faces[middle.face[0], 0]] != skin:
            out[pupil] = (f"{side} iris not visible (an eyeball without an iris in the picture): "
                          "pupil estimated as the centre of the eyelid contour")
        else:
            out[pupil] = (f"{side} eye shut or surfaced over (no eyeball or iris between the "
                          "lids): pupil estimated as the centre of the eyelid contour")
    return out


#: Share of dark pixels inside an eye contour that shows an iris (:func:`dark_iris_fraction`).
DARK_IRIS_FRACTION = 0.08


def dark_iris_fraction(luminance: np.ndarray, contour: np.ndarray) -> float:
    """Share of the pixels inside an eye contour darker than 0.55 of the skin around it.

    An open eye shows a dark iris and pupil (measured 16-42 % on the photo fixture); a shut
    lid shows skin (0 % on the Lee Perry-Smith scan).
    """
    import cv2

    inside = np.zeros(luminance.shape, np.uint8)
    cv2.fillPoly(inside, [np.round(contour).astype(np.int32)], 1)
    around = np.zeros_like(inside)
    centre = contour.mean(axis=0)
    cv2.fillPoly(around, [np.round((contour - centre) * 1.8 + centre).astype(np.int32)], 1)
    ring = (around > 0) & (inside == 0)
    if not ring.any() or not inside.any():
        return 0.0
    skin = np.median(luminance[ring])
    return float((luminance[inside > 0] < 0.55 * skin).mean())


def surfaces_behind_lips(
    scene: LabelScene, frame: FaceFrame, estimates: dict[str, FdpEstimate], es0: float
) -> int:
    """How many surfaces a ray meets within 1 ES0 behind the lips' midline (teeth, tongue...)."""
    if not {"2.2", "2.3"} <= set(estimates):
        return 0
    start = 0.5 * (estimates["2.2"].point + estimates["2.3"].point) - frame.axes[2] * 0.02 * es0
    direction = -frame.axes[2]
    count, origin, travelled = 0, start, 0.0
    for _ in range(8):
        hits = scene.caster.cast(origin[None], direction[None])
        if not hits.hit[0] or travelled + hits.distance[0] > es0:
            break
        count += 1
        step = hits.distance[0] + 1e-4 * es0
        origin, travelled = origin + direction * step, travelled + step
    return count


def missing_reason(fdp: str, surfaces_behind_lips: int, tongue: str = "") -> str:
    """Why ``fdp`` is missing; ``tongue`` is what the tongue search found instead of a tongue."""
    part = "tongue" if fdp.startswith("6.") else "teeth"
    if fdp.startswith("6.") and surfaces_behind_lips and tongue:
        return (f"{tongue}; the mesh has surfaces behind the closed lips: place the tongue points "
                "in `autofdp review` if one of them is a tongue")
    if fdp.startswith("6.") or fdp in ("9.8", "9.9", "9.10", "9.11"):
        if surfaces_behind_lips:
            return (f"{part} points are not labelled automatically: the mesh has surfaces behind "
                    "the closed lips, but no view shows them; place them in `autofdp review`")
        return f"the mesh has no {part} (nothing behind the lips)"
    return "not found"


def refine_on_geometry(
    scene: LabelScene, estimates: dict[str, FdpEstimate], frame: FaceFrame, es0: float
) -> None:
    """Sharpen corners, lid and lip midpoints, nose tip and chin on the geometry (in place)."""
    face_v = frame.to_face(scene.vertices)
    face_fdp = {i: frame.to_face(e.point[None])[0] for i, e in estimates.items()}
    loops = boundary_loops(scene.faces)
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
        if not _lip_contact(scene, estimates, face_v, face_fdp, frame, es0):
            _joined_lips(scene, estimates, face_v, face_fdp, frame, es0)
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


def _lip_contact(
    scene: LabelScene,
    estimates: dict[str, FdpEstimate],
    face_v: np.ndarray,
    face_fdp: dict[str, np.ndarray],
    frame: FaceFrame,
    es0: float,
) -> bool:
    """Inner-lip points 2.2-2.9 from where the lips touch, when the lips are separate.

    Returns False (changing nothing) when the lips are joined by triangles.
    """
    seeds = [int(np.argmin(np.linalg.norm(face_v - face_fdp[i], axis=1))) for i in ("8.1", "8.2")]
    slit = lip_contact(face_v, scene.faces, seeds[0], seeds[1], es0)
    if slit is None:
        return False
    upper, lower = face_v[slit.upper], slit.lower_point

    def front_at(x: float) -> tuple[np.ndarray, np.ndarray, int]:
        # The slit is a band of touching lips going back into the mouth; the lip line the
        # front sees (and annotators mark: iBUG 62/66 on ICT) is its front edge.
        found = slit.front_at(x)
        if found is not None:
            return found
        dx = np.abs(upper[:, 0] - x)  # no cut there: the front-most pair of the nearest column
        near = np.flatnonzero(dx < dx.min() + 0.01 * es0)
        k = int(near[np.argmax(upper[near, 2] + lower[near, 2])])
        return upper[k], lower[k], int(slit.lower[k])

    chosen: dict[str, tuple[np.ndarray, int | None]] = {}
    if (np.abs(upper[:, 0]) < 0.05 * es0).any():  # the frame's x = 0 is the midline
        up, low, low_vertex = front_at(0.0)
        chosen["2.2"], chosen["2.3"] = (up, None), (low, low_vertex)
    # The inner-lip midpoints between the middle and the corners, on their own lip: the
    # landmark's ray lands in the slit, as near one lip as the other.
    for fdp in ("2.6", "2.7", "2.8", "2.9"):
        if fdp in face_fdp:
            up, low, low_vertex = front_at(face_fdp[fdp][0])
            chosen[fdp] = (up, None) if fdp in ("2.6", "2.7") else (low, low_vertex)
    # The inner corners: where the slit ends, the middle of its pairs within 0.02 ES0 of
    # its outermost one on that side.
    middle = 0.5 * (upper + lower)
    for fdp, side in (("2.4", 1.0), ("2.5", -1.0)):
        if fdp in face_fdp:
            out = side * middle[:, 0]
            chosen[fdp] = (middle[out > out.max() - 0.02 * es0].mean(axis=0), None)
    for fdp, (p, vertex) in chosen.items():
        if fdp in estimates:
            estimates[fdp].point = frame.origin + p @ frame.axes
            estimates[fdp].method = "landmark+lip_contact"
            estimates[fdp].vertex = vertex
    return True


def _joined_lips(
    scene: LabelScene,
    estimates: dict[str, FdpEstimate],
    face_v: np.ndarray,
    face_fdp: dict[str, np.ndarray],
    frame: FaceFrame,
    es0: float,
) -> None:
    """Inner-lip corners on lips joined by triangles: the deepest points of the lip valley.

    The midpoints 2.2/2.3 keep their landmarks: between them a joined mesh spans the mouth's
    inside, whose deepest point is neither lip.
    """
    used = face_v[scene.used]
    for fdp in ("2.4", "2.5"):
        if fdp in estimates:
            p = refine_deepest_near(used, face_fdp[fdp], 0.08 * es0)
            estimates[fdp].point = frame.origin + p @ frame.axes
            estimates[fdp].method = "landmark+lip_valley"
