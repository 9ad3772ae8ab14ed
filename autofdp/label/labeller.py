"""Labelling a mesh: orchestrates the stages.

1. orient the mesh (given, default +Y up / +Z front, or the best of 24 axis orientations);
2. find the face in a whole-mesh view, re-frame the camera on it, and turn the camera until it
   looks at the face head-on (the mesh may be rotated arbitrarily);
3. detect landmarks in several views around the frontal one and back-project them;
4. agree on one surface point per landmark, map to FDPs, sharpen them on the geometry;
5. add ears, skull and the head pivot from the shape; measure the face frame and FAPU;
6. return the rig (positions in the user's mesh coordinates, vertex ids in file order).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from scipy.spatial import cKDTree

from autofdp import __version__
from autofdp.detect.landmarks import FaceLandmarks, LandmarkDetector, landmark_confidence
from autofdp.errors import MeshError
from autofdp.fapu import FaceFrame, frame_from_axes, measure_fapu
from autofdp.geometry.geodesic import weld_map
from autofdp.geometry.normals import vertex_normals
from autofdp.io.mesh import FaceMesh, axis_orientations
from autofdp.io.rigfile import topology_sha256
from autofdp.label.backproject import ViewHits, backproject, closest_to_ray, combine_views
from autofdp.label.fdp_map import FdpEstimate, boundary_loops, landmark_rules
from autofdp.label.head_points import GEOMETRY_CONFIDENCE, head_points
from autofdp.label.mouth import tongue_points
from autofdp.label.refine import (
    LEFT_LID,
    RIGHT_LID,
    cast_in_face_frame,
    covered_eyes,
    missing_reason,
    refine_on_geometry,
    surfaces_behind_lips,
)
from autofdp.label.scene import LabelScene, render_view
from autofdp.render.camera import Camera, framing_camera, look_at
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import Renderer
from autofdp.resources import fdp_points, read_table

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]

#: Views around the frontal one, (yaw, pitch) in degrees about the face's y and x axes.
DEFAULT_VIEWS = ((0, 0), (-20, 0), (20, 0), (-35, 0), (35, 0), (0, -15), (0, 15))

#: Field of view (radians) and margin of the face views: a portrait lens, the face filling
#: two thirds of the image as in the photographs the detector was trained on.
FACE_YFOV = 0.5
FACE_MARGIN = 1.5

#: At most this many re-framings to face the mesh head-on (each turns by what is left).
MAX_FRONTALISE = 8

#: Frontalisation stops when a turn is smaller than this (degrees).
FRONTAL_TOLERANCE = 0.25

#: At most this many times a turn that lost the face is halved.
MAX_HALVINGS = 3

#: A back-projected landmark farther than this (in ES0) from the depth the detector expects
#: for it is hidden or off the silhouette in that view.
DEPTH_TOLERANCE = 0.35

#: Minimum BlazeFace score to accept a face.
MIN_FACE_SCORE = 0.5

#: What a reviewer should know of a tongue point.
TONGUE_NOTE = "tongue found from the shape behind the lips (no view sees it): check it"

#: MediaPipe ids of the eye corners and mouth corners used to frontalise the camera.
_RIGHT_EYE, _LEFT_EYE, _MOUTH = (33, 133), (362, 263), (61, 291)




@dataclass
class LabelOptions:
    """Options of :func:`label_mesh`.

    Attributes
    ----------
    orientation : (3, 3) float, optional
        Rotation taking mesh coordinates to +Y up, +Z front; None = identity.
    auto_orient : bool
        Try the 24 axis-aligned orientations and keep the one the detector likes best.
    image_size : int
        Pixels of the square views.
    views : tuple of (yaw, pitch) degrees
    progress : callable(str), optional
        Receives one line per stage.
    """

    orientation: np.ndarray | None = None
    auto_orient: bool = False
    image_size: int = 512
    views: tuple[tuple[float, float], ...] = DEFAULT_VIEWS
    progress: Progress | None = None
    timings: dict[str, float] = field(default_factory=dict)


class _Stage:
    """Times a stage and reports it."""

    def __init__(self, options: LabelOptions) -> None:
        self.options = options
        self.t0 = time.perf_counter()

    def __call__(self, name: str, message: str) -> None:
        now = time.perf_counter()
        self.options.timings[name] = now - self.t0
        self.t0 = now
        if self.options.progress:
            self.options.progress(message)


def _rotation_about(axis: np.ndarray, degrees: float) -> np.ndarray:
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
    many distinct faces the view showed (``count``, 0 when none scored above the threshold)."""

    box: np.ndarray
    score: float
    count: int


#: Faces whose box areas are within this ratio of the largest count as equally big; of those,
#: the one nearest the centre of the view is labelled.
SAME_SIZE = 0.8


def _find_face_box(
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
    return FaceBox(box_array[pick], float(score_array[pick]), len(faces))


def _face_camera_from_box(
    scene: LabelScene, camera: Camera, box: np.ndarray
) -> tuple[Camera, np.ndarray] | None:
    """A camera aimed at the face in ``box`` of ``camera``'s image, the face filling the view,
    and the surface points ``(k, 3)`` a grid of rays over the box's middle hit (working
    coordinates)."""
    center = np.array([[0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])]])
    grid = center + (np.stack(np.meshgrid([-0.2, 0, 0.2], [-0.2, 0, 0.2]), -1).reshape(-1, 2)
                     * (box[2:] - box[:2]))
    hits = scene.caster.cast_pixels(camera, grid)
    if not hits.hit.any():
        return None
    target = np.median(hits.point[hits.hit], axis=0)
    distance = np.median(hits.distance[hits.hit])
    half_world = 0.5 * max(box[2] - box[0], box[3] - box[1]) * distance / camera.focal
    half_world *= 1.5  # the box is the inner face; keep forehead and chin in view
    d = half_world / np.tan(0.5 * camera.yfov)
    eye = target - camera.forward * d
    pose = look_at(eye, target, camera.pose[:3, 1])
    return (Camera(pose=pose, yfov=camera.yfov, width=camera.width, height=camera.height),
            hits.point[hits.hit])


@cache
def _symmetry() -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe's mirror pairs ``(p, 2)`` (left, right) and midline landmarks ``(m,)``."""
    rows = read_table("mediapipe_symmetry.csv")
    pairs = np.array([(int(r["left"]), int(r["right"])) for r in rows if r["side"] == "pair"])
    mid = np.array([int(r["left"]) for r in rows if r["side"] == "mid"])
    return pairs, mid


#: MediaPipe's lip-contour points at and next to the mouth corners (outer 61/291, inner
#: 78/308, and their two or three neighbours each way), symmetric left and right.
_MOUTH_CORNERS = (61, 146, 91, 185, 40, 291, 375, 321, 409, 270, 78, 95, 191, 308, 324, 415)


def _landmark_frame(points: np.ndarray) -> FaceFrame:
    """Face frame from back-projected landmarks ``(478, 3)``: x (face's left), y (up), z (out).

    x is the sum of the left-minus-right vectors of MediaPipe's 220 mirror pairs; y runs from
    the mouth corners (16 lip-contour points at and beside them) to the centre of the two
    eyelid contours (32 points), made orthogonal to x: about the "mouth to eyes" up of
    :func:`face_frame`, but averaged over many points, so it hardly moves with the view. (The
    whole lip contour, whose middle sticks out, tilted y back by 6.5 degrees on MediaPipe's
    face; the frame of the two pupils and the two mouth corners turned by 2.8 degrees between
    a mesh and its rescaled copy, which moved the crown and the back of the skull by 15-20 %
    of ES0.) The origin is on the plane of symmetry: the mean of the pairs' midpoints and the
    midline landmarks.
    """
    pairs, mid = _symmetry()
    left, right = points[pairs[:, 0]], points[pairs[:, 1]]
    ok = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
    x = (left[ok] - right[ok]).sum(axis=0)
    x /= np.linalg.norm(x)
    eyes = np.nanmean(points[list(LEFT_LID + RIGHT_LID)], axis=0)
    mouth = np.nanmean(points[list(_MOUTH_CORNERS)], axis=0)
    plane = np.concatenate([0.5 * (left[ok] + right[ok]), points[mid]])
    return frame_from_axes(np.nanmean(plane, axis=0), x, eyes - mouth)


def _frontal_camera(scene: LabelScene, points: np.ndarray, size: int) -> Camera:
    """A camera looking at the face head-on, fitted to the landmark points ``(478, 3)``."""
    ok = np.isfinite(points).all(axis=1)
    x, y, z = _landmark_frame(points).axes
    return framing_camera(points[ok], -z, y, size, size, margin=FACE_MARGIN, yfov=FACE_YFOV)


def _between(a: Camera, b: Camera, t: float) -> Camera:
    """The camera a fraction ``t`` of the way from ``a`` to ``b`` (turn and position)."""
    from scipy.spatial.transform import Rotation, Slerp

    turn = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a.pose[:3, :3], b.pose[:3, :3]])))
    pose = np.eye(4)
    pose[:3, :3] = turn([t]).as_matrix()[0]
    pose[:3, 3] = (1 - t) * a.eye + t * b.eye
    return Camera(pose=pose, yfov=b.yfov, width=b.width, height=b.height)


def _detect(scene: LabelScene, detector: LandmarkDetector, camera: Camera) -> FaceLandmarks:
    return detector.detect(scene.render(camera))


def _views_around(camera: Camera, center: np.ndarray, views: tuple) -> list[Camera]:
    """Cameras orbiting ``center`` by (yaw, pitch) degrees about the camera's own up/right."""
    cams = []
    for yaw, pitch in views:
        rot = _rotation_about(camera.pose[:3, 1], yaw) @ _rotation_about(camera.pose[:3, 0], pitch)
        pose = np.eye(4)
        pose[:3, :3] = rot @ camera.pose[:3, :3]
        pose[:3, 3] = center + rot @ (camera.eye - center)
        cams.append(Camera(pose=pose, yfov=camera.yfov, width=camera.width, height=camera.height))
    return cams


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
    corners = points[list(_RIGHT_EYE + _LEFT_EYE)]
    if not np.isfinite(corners).all() or not np.isfinite(points[4]).all():
        return 0.0
    pairs, _ = _symmetry()
    if np.isfinite(points[pairs].reshape(len(pairs), -1)).all(axis=1).sum() < 20:
        return 0.0
    frame = _landmark_frame(points)
    width = float(np.linalg.norm(corners[3] - corners[0]))
    protrusion = float((points[4] - corners.mean(axis=0)) @ frame.axes[2]) / max(width, 1e-300)
    logger.debug("face shape: nose %.2f eye widths in front of the eyes", protrusion)
    return float(np.clip(protrusion / 0.2, 0.0, 1.0))


def _choose_orientation(
    mesh: FaceMesh, detector: LandmarkDetector, options: LabelOptions
) -> tuple[np.ndarray, float]:
    """The axis orientation whose whole-mesh view shows the face most surely from the front.

    All 24 are tried with the face detector on the whole view first; the slower search of
    image windows for a small face (a full body) runs only when no whole view shows one that
    the landmark model confirms. The candidates the detector accepts are ranked by
    :func:`_facing_score`, on the whole view or, for a small face, on a view re-framed on it;
    the best is then turned a little while the face looks squarer.
    """
    size = 256
    surface = mesh.surface
    if not surface:
        raise MeshError(surface.problem)
    used = np.unique(surface.faces)
    caster = SurfaceCaster(mesh.vertices, surface.faces)
    with Renderer(render_view(mesh, surface) if surface.changed else mesh, size, size
                  ) as renderer:
        views = []
        for rotation in axis_orientations():
            vertices = mesh.vertices @ rotation.T
            camera = framing_camera(vertices[used], np.array([0.0, 0.0, -1.0]),
                                    np.array([0.0, 1.0, 0.0]), size, size, margin=1.05)
            views.append((rotation, vertices, camera, renderer.draw(vertices, camera)))
        for small_faces in (False, True):
            found = [_find_face_box(detector, view[3], small_faces) for view in views]
            scores = np.array([face.score for face in found])
            facing = np.zeros(len(views))
            for k in np.flatnonzero(scores >= MIN_FACE_SCORE):
                rotation, vertices, camera, image = views[k]
                if small_faces:
                    camera = _zoom_on_box(camera, found[k].box)
                    image = renderer.draw(vertices, camera)
                facing[k] = _facing_score(detector, image, camera, rotation, caster)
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
                    turn = _rotation_about(axis, sign * step)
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


def label_mesh(mesh: FaceMesh, options: LabelOptions | None = None) -> dict:
    """Label the MPEG-4 feature points of a face mesh.

    Parameters
    ----------
    mesh : FaceMesh
    options : LabelOptions

    Returns
    -------
    rig : dict
        The rig file's content (``docs/design.md``) without regions and tables.

    Raises
    ------
    MeshError
        If no face can be found on the mesh.
    """
    options = options or LabelOptions()
    stage = _Stage(options)
    detector = LandmarkDetector()
    rotation = np.eye(3) if options.orientation is None else np.asarray(options.orientation)
    if options.auto_orient:
        rotation, score = _choose_orientation(mesh, detector, options)
        stage("orient", f"orientation chosen from 24 (face score {score:.2f})")
    scene = LabelScene(mesh, rotation, options.image_size)
    try:
        return _label(scene, detector, options, stage)
    finally:
        scene.close()


def _label(
    scene: LabelScene, detector: LandmarkDetector, options: LabelOptions, stage: _Stage
) -> dict:
    mesh, size = scene.mesh, options.image_size
    whole = scene.whole_view()
    face = _find_face_box(detector, scene.render(whole), small_faces=True)
    score = face.score
    if score < MIN_FACE_SCORE:
        raise MeshError(
            f"{mesh.path}: no face found on the mesh (best detector score {score:.2f}); "
            "check its orientation (--up/--front, or --auto-orient) or that it is a face"
        )
    aimed = _face_camera_from_box(scene, whole, face.box)
    if aimed is None:
        raise MeshError(f"{mesh.path}: the face found in the view is not on the mesh's surface")
    camera, face_points = aimed
    # The geometric searches (ears, jaw corners, skull, tongue) keep to the chosen head.
    left_out = scene.keep_to_head(face_points)
    if face.count > 1:
        note = (f"{face.count} faces seen in the whole-mesh view: labelled the biggest, nearest "
                "the centre of the view"
                + (f"; {left_out} mesh parts of the other heads left out" if left_out else
                   " (the heads are one connected part: the others were not left out)"))
        logger.warning("%s: %s", mesh.path, note)
        scene.notes.append(note)
    stage("find_face", f"face found (score {score:.2f})" + (
        f", {face.count} faces in view" if face.count > 1 else ""))

    # Turn the camera until it looks at the face head-on: whatever the mesh's rotation, the
    # final view is then the same, and so are the landmarks.
    caster = scene.caster
    good: tuple[Camera, np.ndarray] | None = None  # the last view the detector accepted
    turns = halvings = 0
    while turns < MAX_FRONTALISE:
        lm = _detect(scene, detector, camera)
        if not lm:
            if good is None or halvings >= MAX_HALVINGS:
                if good is not None:
                    camera, points = good  # as far as the detector follows
                    break
                raise MeshError(
                    f"{mesh.path}: no face found on the mesh ({lm.reason}); check its "
                    "orientation (--up/--front, or --auto-orient) or that it is a face"
                )
            # A face seen obliquely gives rough axes, and the turn they ask for can overshoot
            # into a view the detector does not take (a random rotation of ICT: presence
            # 0.01 after a 36-degree turn): go half as far.
            camera = _between(good[0], camera, 0.5)
            halvings += 1
            continue
        hits = backproject(caster, camera, lm.xy)
        # The axes from the points seen squarely: the outline's grazing hits slide along
        # their rays from one view to the next, and with them the frontal view (on the Lee
        # Perry-Smith scan it never settled, turning by 1-2.5 degrees each time). A view
        # far from frontal may see few squarely: then every hit.
        points = hits.raw_point
        squarely = np.where(hits.valid[:, None], hits.point, np.nan)
        pairs, _ = _symmetry()
        if hits.valid[pairs].all(axis=1).sum() < 100:
            squarely = points
        if not np.isfinite(points[list(_RIGHT_EYE + _LEFT_EYE + _MOUTH)]).all():
            raise MeshError(f"{mesh.path}: the eyes and mouth the detector found are not on the "
                            "mesh's surface")
        good = (camera, points)
        new_camera = _frontal_camera(scene, squarely, size)
        turn = np.degrees(np.arccos(np.clip(
            (np.trace(new_camera.pose[:3, :3].T @ camera.pose[:3, :3]) - 1) / 2, -1, 1)))
        # Near the end, go half way: where successive views ask for turns back and forth
        # (the photo fixture: 0.4-0.5 degrees each time), that settles in the middle.
        camera = new_camera if turns < 3 else _between(camera, new_camera, 0.5)
        turns += 1
        logger.debug("frontalise: turned %.2f degrees", turn)
        if turn < FRONTAL_TOLERANCE:
            break
    stage("frontalise", "camera turned to face the mesh head-on")
    return _label_from_camera(scene, detector, camera, points, options, stage)


def _label_from_camera(
    scene: LabelScene,
    detector: LandmarkDetector,
    camera: Camera,
    points: np.ndarray,
    options: LabelOptions,
    stage: _Stage,
) -> dict:
    """Label from the frontal ``camera``; ``points (478, 3)`` are its rough landmarks."""
    mesh, caster = scene.mesh, scene.caster
    center = np.nanmedian(points, axis=0)
    es_guess = float(np.linalg.norm(
        np.nanmean(points[list(_LEFT_EYE)], axis=0) - np.nanmean(points[list(_RIGHT_EYE)], axis=0)
    ))
    view_hits: list[ViewHits] = []
    landmark_sets: list[FaceLandmarks] = []
    cameras: list[Camera] = []
    frontal_image = None
    frontal_seen = False
    for k, cam in enumerate(_views_around(camera, center, options.views)):
        image = scene.render(cam)
        # The frontal view starts the consensus and alone places the face's outline.
        lm = detector.detect(image, augment=k == 0)
        if not lm:
            continue
        frontal_seen |= k == 0 and tuple(options.views[0]) == (0, 0)
        if frontal_image is None:
            frontal_image = image
        view_hits.append(backproject(caster, cam, lm.xy, confidence=float(lm.presence),
                                     z=lm.z, depth_tolerance=DEPTH_TOLERANCE * es_guess))
        landmark_sets.append(lm)
        cameras.append(cam)
    if not view_hits:
        raise MeshError(f"{mesh.path}: landmarks were not found in any view")
    stage("views", f"landmarks detected in {len(view_hits)} of {len(options.views)} views")

    consensus = combine_views(view_hits, inlier_radius=0.06 * es_guess,
                              first=0 if frontal_seen else None)
    lost = _silhouette_points(scene, cameras[0], landmark_sets[0], view_hits[0], es_guess)
    _onto_frontal_rays(consensus, lost, cameras[0], landmark_sets[0])
    covered = covered_eyes(scene, cameras[0], frontal_image, landmark_sets[0])
    placed = np.where(consensus.valid[:, None], consensus.point, lost)
    symmetry = _landmark_frame(placed)
    estimates, missing = _map_fdps(scene, consensus, landmark_sets[0], lost, es_guess, covered,
                                   symmetry)
    stage("fdp", f"{len(estimates)} feature points labelled, {len(missing)} missing")
    rig = _rig(scene, estimates, missing, symmetry.axes, consensus.views.max(initial=0), options)
    to_mesh = scene.rotation.T
    rig["labelling"]["frontal_camera"] = {
        "eye": (to_mesh @ camera.eye).tolist(),
        "forward": (to_mesh @ camera.forward).tolist(),
        "up": (to_mesh @ camera.pose[:3, 1]).tolist(),
        "yfov": camera.yfov,
    }
    return rig


#: MediaPipe's face-outline points the rig uses: jaw corners (2.14, 2.13), chin corners (2.12,
#: 2.11) and hairline (11.1-11.3). The frontal view grazes the surface there.
_OUTLINE = (172, 397, 176, 400, 10, 103, 332)


def _onto_frontal_rays(
    consensus, fallback: np.ndarray, camera: Camera, landmarks: FaceLandmarks
) -> None:
    """Put the face-outline points on their rays in the frontal view (in place).

    ``consensus`` (:func:`combine_views`) and ``fallback (478, 3)`` (for the points no view
    placed) are changed.

    Each view's face outline is a different line on the face, so the views' consensus mixes
    them (the jaw corners' height moved by 5 % of ES0 between a mesh and its moved copy). The
    frontal view's own ray fixes where the point is across the face; the jaw corners then
    find their depth on the side of the jaw (:func:`autofdp.label.fdp_map.refine_jaw_corner`), the
    others on the surface nearest the ray.
    """
    ids = list(_OUTLINE)
    origins, directions = camera.rays(landmarks.xy[ids])
    for k, i in enumerate(ids):
        target = consensus.point if consensus.valid[i] else fallback
        if np.isfinite(target[i]).all():
            along = (target[i] - origins[k]) @ directions[k]
            target[i] = origins[k] + directions[k] * along


def _silhouette_points(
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


def _map_fdps(
    scene: LabelScene,
    consensus,
    frontal_landmarks: FaceLandmarks,
    fallback: np.ndarray,
    es_guess: float,
    covered: dict[str, str],
    symmetry: FaceFrame,
) -> tuple[dict[str, FdpEstimate], dict[str, str]]:
    """Landmark consensus -> FDP estimates in the working frame, refined on the geometry.

    ``fallback (478, 3)`` places the landmarks no view saw (silhouette points); ``covered``
    names the pupils to estimate from the eyelid contour (:func:`covered_eyes`); ``symmetry`` is
    the face's frame from the landmarks (:func:`_landmark_frame`), working coordinates.
    """
    points = consensus.point.copy()
    lost = ~consensus.valid
    points[lost] = fallback[lost]
    spread = np.where(consensus.valid, consensus.spread, 0.06 * es_guess)
    estimates: dict[str, FdpEstimate] = {}
    notes_closed = dict(covered)
    for side, lid, pupil_id in (("left", LEFT_LID, "3.5"), ("right", RIGHT_LID, "3.6")):
        if pupil_id not in notes_closed and not frontal_landmarks.iris_valid:
            notes_closed[pupil_id] = (f"{side} iris not found by the iris model: pupil "
                                      "estimated as the centre of the eyelid contour")
        if pupil_id in notes_closed:
            points[473 if pupil_id == "3.5" else 468] = np.nanmean(points[list(lid)], axis=0)
    for rule in landmark_rules():
        p = points[list(rule.landmarks)]
        if not np.isfinite(p).all():
            continue
        s = float(np.max(spread[list(rule.landmarks)]))
        confidence = float(np.clip(1.0 - s / (0.08 * es_guess), 0.05, 1.0))
        confidence *= float(frontal_landmarks.presence)
        note = notes_closed.get(rule.fdp, "")
        method = "estimated" if note else "landmark"
        estimates[rule.fdp] = FdpEstimate(p.mean(axis=0), confidence * (0.5 if note else 1.0),
                                          method, note)
    # Snap means of several landmarks and estimated pupils onto the surface.
    ids = list(estimates)
    surface, _, _ = scene.caster.closest(np.stack([estimates[i].point for i in ids]))
    for i, p in zip(ids, surface, strict=True):
        estimates[i].point = p

    # The rules below work in the face frame with x = 0 on the plane of symmetry (midline
    # points, the middle of the lips): the pupils' midpoint is off it by however unevenly
    # the two pupils were placed.
    axes = symmetry.axes
    pupils = 0.5 * (estimates["3.5"].point + estimates["3.6"].point)
    frame = FaceFrame(pupils + axes[0] * ((symmetry.origin - pupils) @ axes[0]), axes)
    es0 = float((estimates["3.5"].point - estimates["3.6"].point) @ axes[0])
    refine_on_geometry(scene, estimates, frame, es0)
    face_v = frame.to_face(scene.vertices[scene.used])
    # Open borders of the surface, on the mesh welded where it is split along UV seams (a
    # glTF scan's seam runs over the crown, which then looked like the edge of a face mask).
    rep = weld_map(scene.vertices)
    rim = np.zeros(len(scene.vertices), bool)
    for loop in boundary_loops(rep[scene.faces]):
        rim[loop] = True
    rim = rim[rep]
    rim_face = rim[scene.faces].any(axis=1)

    def cast(origins: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points, face = cast_in_face_frame(scene, frame, origins, direction)
        return points, (face >= 0) & rim_face[np.maximum(face, 0)]

    head, missing = head_points(face_v, rim[scene.used], {i: frame.to_face(e.point[None])[0]
                                                          for i, e in estimates.items()}, es0,
                                cast)
    for i, e in head.items():
        e.point = frame.origin + e.point @ frame.axes
        estimates[i] = e
    inside = surfaces_behind_lips(scene, frame, estimates, es0)
    tongue = _tongue(scene, frame, estimates, es0) if inside else ""
    for fdp in fdp_points():
        if fdp not in estimates and fdp not in missing:
            missing[fdp] = missing_reason(fdp, inside, tongue)
    return estimates, missing


def _tongue(scene: LabelScene, frame: FaceFrame, estimates: dict[str, FdpEstimate],
            es0: float) -> str:
    """Add the tongue points 6.1-6.4 from the geometry (in place); else why there are none."""
    labels = scene.components
    lips = {i: frame.to_face(e.point[None])[0] for i, e in estimates.items()
            if i in ("2.2", "2.3", "8.1", "8.3", "8.4")}
    skin = scene.skin_part(np.stack([e.point for e in estimates.values()]))
    normals = vertex_normals(scene.vertices, scene.faces) @ frame.axes.T
    found = tongue_points(frame.to_face(scene.vertices), scene.faces, labels, normals, skin,
                          lips, es0)
    if isinstance(found, str):
        return found
    for fdp, p in found.items():
        estimates[fdp] = FdpEstimate(frame.origin + p @ frame.axes, GEOMETRY_CONFIDENCE,
                                     "geometry", note=TONGUE_NOTE)
    return ""



def _rig(
    scene: LabelScene,
    estimates: dict[str, FdpEstimate],
    missing: dict[str, str],
    axes: np.ndarray,
    n_views: int,
    options: LabelOptions,
) -> dict:
    """Assemble the rig in the user's mesh coordinates (``axes (3, 3)``: working frame)."""
    mesh, rotation = scene.mesh, scene.rotation
    ids = sorted(estimates, key=_fdp_sort_key)
    working = np.stack([estimates[i].point for i in ids])
    surface, face, bary = scene.caster.closest(working)
    # The FDP's vertex: the corner of its triangle it is closest to (the paper moves vertices);
    # a point the geometry put on a vertex (an opening's corner, a lip's side of the slit)
    # keeps that vertex, which may not be the nearest corner of the nearest triangle.
    vertex = scene.faces[face, np.argmax(bary, axis=1)]
    tree = cKDTree(scene.vertices[scene.used])
    distance, nearest = tree.query(working)
    exact = distance < 1e-7 * np.ptp(scene.vertices[scene.used], axis=0).max()
    vertex[exact] = scene.used[nearest[exact]]
    for k, fdp in enumerate(ids):
        if estimates[fdp].vertex is not None:
            vertex[k] = estimates[fdp].vertex
    # The skin is the connected part most points landed on; a point that snapped to an
    # eyelash strip or an eye-occlusion ring hovering over the skin (ICT, MakeHuman) moves to
    # the closest point of the skin instead, so its FAPs move the face (to the nearest skin
    # vertex, it jumped by 3.4 % of ES0 when the point fell on the ring in one labelling and
    # on the skin in the next). Pupils may be on an eyeball.
    labels = scene.components
    skin = np.bincount(labels[vertex]).argmax()
    skin_faces = scene.faces[labels[scene.faces[:, 0]] == skin]
    es0_guess = np.linalg.norm(working[ids.index("3.5")] - working[ids.index("3.6")]) if {
        "3.5", "3.6"} <= set(ids) else np.ptp(scene.vertices[scene.used], axis=0).max()
    off_skin = [k for k, fdp in enumerate(ids) if labels[vertex[k]] != skin
                and fdp not in ("3.5", "3.6") and not fdp.startswith("6.")]
    if off_skin:
        point, face, bary = SurfaceCaster(scene.vertices, skin_faces).closest(surface[off_skin])
        near = np.linalg.norm(point - surface[off_skin], axis=1) < 0.1 * es0_guess
        for k, p, f, b in zip(np.asarray(off_skin)[near], point[near], face[near], bary[near],
                              strict=True):
            vertex[k] = skin_faces[f, np.argmax(b)]
            surface[k] = p
    # Two FDPs on one vertex would move it by both their FAPs (on a low-poly mask the inner
    # upper and lower lip points can snap to the same corner): the less confident one takes
    # the nearest free vertex instead. The head pivot 7.1 is inside the head; it owns nothing.
    taken: set[int] = set()
    for k in sorted(range(len(ids)), key=lambda k: -estimates[ids[k]].confidence):
        if estimates[ids[k]].interior:
            continue
        if int(vertex[k]) in taken:
            _, near = tree.query(surface[k], k=min(16, len(scene.used)))
            free = [int(scene.used[j]) for j in np.atleast_1d(near) if scene.used[j] not in taken]
            if free:
                vertex[k] = free[0]
        taken.add(int(vertex[k]))
    to_mesh = rotation.T
    fdp_out: dict[str, dict] = {}
    for k, fdp in enumerate(ids):
        e = estimates[fdp]
        position = e.point if e.interior else surface[k]
        entry = {
            "vertex": int(vertex[k]),
            "position": [round(float(c), 7) for c in position @ to_mesh.T],
            "confidence": round(float(e.confidence), 3),
            "source": "auto",
            "method": e.method,
        }
        if e.interior:
            entry["interior"] = True
        if e.note:
            entry["note"] = e.note
        fdp_out[fdp] = entry
    positions = {i: np.asarray(v["position"]) for i, v in fdp_out.items()}
    frame = FaceFrame(0.5 * (positions["3.5"] + positions["3.6"]), axes @ rotation)
    shut = any("shut" in fdp_out.get(p, {}).get("note", "") for p in ("3.5", "3.6"))
    fapu, fapu_notes = measure_fapu(positions, frame, lids_open=not shut)
    return {
        "format": "autofdp-rig",
        "version": 1,
        "generator": f"autofdp {__version__}",
        "mesh": {
            "path": str(mesh.path),
            "sha256": mesh.sha256,
            "vertices": int(len(mesh.vertices)),
            "faces": int(len(mesh.faces)),
            "topology": topology_sha256(mesh.faces),
        },
        "frame": frame.as_dict(),
        "fapu": fapu,
        "fdp": fdp_out,
        "missing": dict(sorted(missing.items(), key=lambda kv: _fdp_sort_key(kv[0]))),
        "labelling": {
            "orientation": rotation.tolist(),
            "views": int(n_views),
            "notes": [*scene.notes, *fapu_notes],
            "seconds": {k: round(v, 3) for k, v in options.timings.items()},
        },
    }


def _fdp_sort_key(fdp: str) -> tuple[int, int]:
    group, index = fdp.split(".")
    return int(group), int(index)
