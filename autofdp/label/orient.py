"""Finding the face: which way up the mesh is, and where in a view its face is.

:func:`choose_orientation` tries the 24 axis orientations (``--auto-orient``) and keeps the one
whose whole-mesh view shows a face most surely from the front; :func:`find_face_box` picks the
face to label in a view (searching image windows for a small face, the biggest of several).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from autofdp.detect.landmarks import LandmarkDetector, landmark_confidence
from autofdp.errors import MeshError
from autofdp.io.mesh import FaceMesh, axis_orientations
from autofdp.label.frontal import LEFT_EYE, RIGHT_EYE, landmark_frame, symmetry_landmarks
from autofdp.label.scene import render_view
from autofdp.render.camera import Camera, framing_camera, look_at
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import Renderer

logger = logging.getLogger(__name__)

#: Minimum BlazeFace score to accept a face.
MIN_FACE_SCORE = 0.5
#: How many of a view's distinct faces the search for a small face looks at.
SMALL_FACE_CANDIDATES = 3


def rotation_about(axis: np.ndarray, degrees: float) -> np.ndarray:
    a = np.deg2rad(degrees)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)


def _crops(size: int) -> list[tuple[int, int, int]]:
    """Square windows (x0, y0, side) of a size x size image: whole, halves and quarters."""
    out = [(0, 0, size)]
    for side in (size // 2, size // 4):
        step = side // 2
        for y0 in range(0, size - side + 1, step):
            for x0 in range(0, size - side + 1, step):
                out.append((x0, y0, side))
    return out


@dataclass
class FaceBox:
    """The face chosen in a view: ``box (4,)`` (x0, y0, x1, y1 pixels), its ``score`` and how
    many distinct faces the view showed (``count``, 0 when none scored above the threshold);
    ``others (k, 4)``: the other faces' boxes, best scored first."""

    box: np.ndarray
    score: float
    count: int
    others: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


#: Faces whose box areas are within this ratio of the largest count as equally big; of those,
#: the one nearest the centre of the view is labelled.
SAME_SIZE = 0.8


def find_face_box(
    detector: LandmarkDetector, image: np.ndarray, small_faces: bool
) -> FaceBox:
    """The face to label in the image, searching crops if needed, and how many faces it shows.

    BlazeFace sees a 128-pixel version of its input, so a face that fills a few percent of a
    full-body view is invisible to it: windows of a half and a quarter of the image find it.
    Boxes of several windows whose centres fall inside each other's are one face. Of several
    faces the biggest is labelled (the file's subject, and the one the landmark model sees with
    most pixels), of faces about as big (:data:`SAME_SIZE`) the one nearest the view's centre
    (where the whole-mesh framing puts the subject).
    """
    size = image.shape[0]
    boxes: list[np.ndarray] = []
    scores: list[float] = []
    best_seen = 0.0
    for x0, y0, side in _crops(size) if small_faces else [(0, 0, size)]:
        found, best = detector.detect_face_boxes(image[y0 : y0 + side, x0 : x0 + side])
        best_seen = max(best_seen, best)
        boxes += [box + np.array([x0, y0, x0, y0], float) for box, _ in found]
        scores += [score for _, score in found]
        if side == size and found and max(score for _, score in found) > 0.85:
            break
    if not boxes:
        return FaceBox(np.zeros(4), best_seen, 0)
    box_array, score_array = np.stack(boxes), np.asarray(scores)
    # one face per group of boxes whose centres lie inside one another's (best score first)
    order = np.argsort(-score_array, kind="stable")
    centres = 0.5 * (box_array[:, :2] + box_array[:, 2:])
    # contains[a, b]: the centre of box b lies inside box a
    lo, hi = box_array[:, None, :2], box_array[:, None, 2:]
    contains = ((lo <= centres[None]) & (centres[None] <= hi)).all(axis=2)
    same = contains | contains.T
    faces: list[int] = []
    for k in order:  # a handful of boxes
        if not same[k, faces].any():
            faces.append(int(k))
    chosen = np.asarray(faces)
    area = np.prod(box_array[chosen, 2:] - box_array[chosen, :2], axis=1)
    big = chosen[area >= SAME_SIZE * area.max()]
    off_centre = np.linalg.norm(centres[big] - 0.5 * size, axis=1)
    pick = int(big[np.argmin(off_centre)])
    others = box_array[[k for k in faces if k != pick]].reshape(-1, 4)
    return FaceBox(box_array[pick], float(score_array[pick]), len(faces), others)


def _facing_score(
    detector: LandmarkDetector, image: np.ndarray, camera: Camera, rotation: np.ndarray,
    caster: SurfaceCaster, shift: np.ndarray | None = None,
) -> float:
    """How surely ``image`` shows a face seen from the front, 0-1.

    BlazeFace alone scores a profile about as high as a frontal face (0.88 against 0.88 for
    the ICT head turned by 90 degrees), so the landmark model's presence and the mean of its
    per-point facing term (:func:`landmark_confidence`, near 0 on a cheek seen edge-on) count,
    and so does the shape the landmarks land on (:func:`_face_shape_score`): the landmark model
    also fits a face, with presence 0.77, to an upside-down forehead and eyes.
    ``camera`` saw the mesh turned by ``rotation`` and moved by ``shift``; ``caster`` casts
    against the mesh as loaded.
    """
    lm = detector.detect(image)
    if not lm:
        return 0.0
    shift = np.zeros(3) if shift is None else shift
    origins, directions = camera.rays(lm.xy)
    hits = caster.cast((origins - shift) @ rotation, directions @ rotation)
    points = np.where(hits.hit[:, None], hits.point, np.nan) @ rotation.T
    return float(lm.face_score * np.mean(landmark_confidence(lm, image.shape))
                 * _face_shape_score(points))


def _face_shape_score(points: np.ndarray) -> float:
    """0-1: back-projected landmarks ``(478, 3)`` lie on a face: the nose in front of the eyes.

    The nose tip (landmark 4) stands 0.4-0.6 eye widths in front of the eye corners on a face;
    a fit to something else puts it level with them or behind.
    """
    corners = points[list(RIGHT_EYE + LEFT_EYE)]
    if not np.isfinite(corners).all() or not np.isfinite(points[4]).all():
        return 0.0
    pairs, _ = symmetry_landmarks()
    if np.isfinite(points[pairs].reshape(len(pairs), -1)).all(axis=1).sum() < 20:
        return 0.0
    frame = landmark_frame(points)
    width = float(np.linalg.norm(corners[3] - corners[0]))
    protrusion = float((points[4] - corners.mean(axis=0)) @ frame.axes[2]) / max(width, 1e-300)
    logger.debug("face shape: nose %.2f eye widths in front of the eyes", protrusion)
    return float(np.clip(protrusion / 0.2, 0.0, 1.0))


def choose_orientation(
    mesh: FaceMesh, detector: LandmarkDetector, vertex_colors: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """The axis orientation whose whole-mesh view shows the face most surely from the front.

    All 24 are tried with the face detector on the whole view first; the slower search of
    image windows for a small face (a full body) runs only when no whole view shows one that
    the landmark model confirms. The candidates the detector accepts are ranked by
    :func:`_facing_score`, on the whole view or, for a small face, on a view re-framed on it;
    the best is then turned a little while the face looks squarer. ``vertex_colors (n, 3)``
    (file order, optional) draw the mesh in another look (:mod:`autofdp.render.shading`).
    """
    size = 256
    surface = mesh.surface
    if not surface:
        raise MeshError(surface.problem)
    used = np.unique(surface.faces)
    caster = SurfaceCaster(mesh.vertices, surface.faces)
    with Renderer(render_view(mesh, surface) if surface.changed else mesh, size, size,
                  vertex_colors) as renderer:
        views = []
        for rotation in axis_orientations():
            vertices = mesh.vertices @ rotation.T
            camera = framing_camera(vertices[used], np.array([0.0, 0.0, -1.0]),
                                    np.array([0.0, 1.0, 0.0]), size, size, margin=1.05)
            views.append((rotation, vertices, camera, renderer.draw(vertices, camera)))
        for small_faces in (False, True):
            found = [find_face_box(detector, view[3], small_faces) for view in views]
            scores = np.array([face.score for face in found])
            facing = np.zeros(len(views))
            for k in np.flatnonzero(scores >= MIN_FACE_SCORE):
                rotation, vertices, camera, image = views[k]
                if not small_faces:
                    facing[k] = _facing_score(detector, image, camera, rotation, caster)
                    continue
                # The biggest "face" of a small body can be its chest: the others (a few)
                # are looked at too, and the one the landmark model takes best is kept.
                for box in [found[k].box, *found[k].others[:SMALL_FACE_CANDIDATES - 1]]:
                    zoomed = _zoom_on_box(camera, box)
                    score = _facing_score(detector, renderer.draw(vertices, zoomed), zoomed,
                                          rotation, caster)
                    if score > facing[k]:
                        facing[k] = score
                        found[k] = replace(found[k], box=box)
            # A whole view of a body can score 0.5 on its torso; only a face the landmark
            # model confirms ends the search.
            if facing.max() > 0:
                break
        best = int(np.argmax(facing)) if facing.max() > 0 else int(np.argmax(scores))
        logger.debug("orientation scores: detector %s, facing %s", np.round(scores, 2),
                     np.round(facing, 2))
        rotation, vertices, camera, _ = views[best]
        if scores[best] < MIN_FACE_SCORE:
            return rotation, float(scores[best])
        # The nearest of the 24 can still leave the face turned by up to ~60 degrees, which
        # the landmark model may not take (a random rotation of ICT: presence 0.38): turn the
        # mesh about the face's centre, with the camera fixed on it, by 30 and then 15
        # degrees about the view's x and y while the face looks squarer.
        if small_faces:
            camera = _zoom_on_box(camera, found[best].box)
        center = camera.eye + camera.forward * float(np.linalg.norm(
            np.median(vertices[used], axis=0) - camera.eye))
        hit = caster.cast(((camera.eye @ rotation))[None], (camera.forward @ rotation)[None])
        if hit.hit[0]:
            center = hit.point[0] @ rotation.T
        best_facing = facing[best]
        for step in (30.0, 15.0):
            best_rotation = rotation
            for axis in np.eye(3)[:2]:
                for sign in (1.0, -1.0):
                    turn = rotation_about(axis, sign * step)
                    candidate = turn @ rotation
                    shift = center - turn @ center
                    image = renderer.draw(mesh.vertices @ candidate.T + shift, camera)
                    score = _facing_score(detector, image, camera, candidate, caster, shift)
                    if score > best_facing:
                        best_facing, best_rotation = score, candidate
            rotation = best_rotation
        logger.debug("orientation refined: facing %.2f -> %.2f", facing[best], best_facing)
    return rotation, float(scores[best])


def _zoom_on_box(camera: Camera, box: np.ndarray) -> Camera:
    """``camera`` narrowed (same eye) so that the face box ``(4,)`` pixels fills half the view."""
    center = 0.5 * (box[:2] + box[2:])
    origin, direction = camera.rays(center[None])
    half = 0.5 * max(box[2] - box[0], box[3] - box[1])
    yfov = 2 * np.arctan(2 * half / camera.focal)
    pose = look_at(camera.eye, camera.eye + direction[0], camera.pose[:3, 1])
    return Camera(pose=pose, yfov=float(yfov), width=camera.width, height=camera.height)
