"""Labelling a mesh: orchestrates the stages (``label_mesh``, ``LabelOptions``).

1. orient the mesh (given, default +Y up / +Z front, or the best of 24 axis orientations);
2. find the face in a whole-mesh view, re-frame the camera on it, and turn the camera until it
   looks at the face head-on (the mesh may be rotated arbitrarily);
3. detect landmarks in several views around the frontal one and back-project them;
4. agree on one surface point per landmark, map to FDPs, sharpen them on the geometry;
5. add ears, skull and the head pivot from the shape; measure the face frame and FAPU;
6. return the rig (positions in the user's mesh coordinates, vertex ids in file order).

Each stage is its own module: 1 :mod:`~autofdp.label.orient`, 2 :mod:`~autofdp.label.frontal`,
3 :mod:`~autofdp.label.views` and :mod:`~autofdp.label.backproject`, 4
:mod:`~autofdp.label.fdp_map` and :mod:`~autofdp.label.refine`, 5
:mod:`~autofdp.label.head_points` and :mod:`~autofdp.label.mouth`, 6
:mod:`~autofdp.label.to_rig`; this module only calls them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from autofdp.detect.landmarks import FaceLandmarks, LandmarkDetector
from autofdp.errors import FapuError, MeshError
from autofdp.fapu import FaceFrame
from autofdp.geometry.geodesic import weld_map
from autofdp.geometry.normals import vertex_normals
from autofdp.io.hints import HINT_NAMES, HintError
from autofdp.io.mesh import FaceMesh
from autofdp.label.backproject import Consensus, backproject, combine_views
from autofdp.label.eyes import LEFT_LID, RIGHT_LID, covered_eyes
from autofdp.label.fdp_map import FdpEstimate, landmark_rules, missing_reason
from autofdp.label.frontal import (
    FACE_MARGIN,
    FACE_YFOV,
    LEFT_EYE,
    RIGHT_EYE,
    face_camera_from_box,
    frontalise,
    landmark_frame,
)
from autofdp.label.geometry_hints import shape_hint_sets
from autofdp.label.head_points import GEOMETRY_CONFIDENCE, head_points
from autofdp.label.lip_line import (
    JAW_FRONT_DEPTH,
    first_break,
    lip_fdps,
    lower_lip_on_jaw,
    trace_lip_line,
)
from autofdp.label.mouth import surfaces_behind_lips, tongue_points
from autofdp.label.openings import boundary_loops
from autofdp.label.orient import MIN_FACE_SCORE, choose_orientation, find_face_box
from autofdp.label.refine import cast_in_face_frame, refine_on_geometry
from autofdp.label.scene import LabelScene
from autofdp.label.selfcheck import (
    CROWN_AHEAD,
    CROWN_REACH,
    CROWN_STEP,
    CROWN_XS,
    JAW_CORNERS,
    JAW_WIDENING_REACH,
    JAW_WIDENING_STEP,
    LIP_SPAN_LIMIT,
    LOWER_LIP_SETBACK_LIMIT,
    PROFILE_BREAK_LIMIT,
    PROFILE_STEP,
    Doubt,
    check_labelling,
    ears_off_their_tops,
    face_points,
    face_samples,
    head_asymmetry,
    hint_doubt,
    landmark_points,
    lips_off_corners,
    mirror_images,
    plane_of_symmetry,
)
from autofdp.label.template import (
    face_forward,
    hint_frame,
    snap_hints,
    template_anchors,
    template_landmarks,
)
from autofdp.label.to_rig import assemble_rig
from autofdp.label.views import (
    DEFAULT_VIEWS,
    detect_views,
    onto_frontal_rays,
    silhouette_points,
)
from autofdp.render.camera import Camera, framing_camera
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.shading import STYLES, ambient_occlusion, style_colors
from autofdp.resources import fdp_points

logger = logging.getLogger(__name__)

Progress = Callable[[str], None]


#: What a reviewer should know of a tongue point.
TONGUE_NOTE = "tongue found from the shape behind the lips (no view sees it): check it"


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
    hints : dict of str to (3,) float, optional
        The five hints of :mod:`autofdp.io.hints` (mesh coordinates): the face is framed from
        them (``orientation`` and ``auto_orient`` are then not used).
    hint_source : str
        Where the hints come from, for messages.
    """

    orientation: np.ndarray | None = None
    auto_orient: bool = False
    hints: dict[str, np.ndarray] | None = None
    hint_source: str = "hints"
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
    if options.hints is not None:
        return _label_with_hints(mesh, detector, options, stage)
    surface = mesh.surface
    if not surface:
        raise MeshError(surface.problem)
    # The plain look first; the others (slower: an occlusion term is cast per vertex) only
    # when the detector does not find the face or the self-check doubts the labelling, so a
    # face the detector is sure of is labelled as it always was.
    best, best_rank, failure = None, None, None
    occlusion = None  # cast once, for every look and the shape's hints
    for style in (None, *STYLES):
        if style is not None and occlusion is None:
            occlusion = ambient_occlusion(mesh.vertices, surface.faces)
        colors = None if style is None else style_colors(style, mesh.vertices, surface.faces,
                                                         occlusion)
        try:
            rig = _label_styled(mesh, detector, options, stage, colors)
        except (MeshError, FapuError) as error:
            # The surface was checked above: the face was not found, or its points were
            # inconsistent (a mouth above the nose: no unit to measure); another look may do.
            failure = failure or error
            if style is not None:
                stage("style", f"{style} look: {error}")
            continue
        doubts = rig["labelling"]["doubts"]
        rank = (len(doubts), -median_confidence(rig))
        if style is not None:
            rig["labelling"]["notes"].append(
                f"labelled on the {style} look (render/shading.py): the detector was unsure "
                "of the plain one")
            stage("style", f"{style} look: {len(doubts)} doubts, median confidence "
                           f"{-rank[1]:.2f}")
        if best_rank is None or rank < best_rank:
            best, best_rank = rig, rank
        if not doubts:
            break
    if best is None or best_rank[0]:
        # No look gave a labelling without doubt: let the shape find the five hints.
        found = _label_from_geometry(mesh, detector, options, stage, occlusion)
        if found is not None:
            return found
    if best is None:
        raise failure
    return best


def _label_from_geometry(mesh: FaceMesh, detector: LandmarkDetector, options: LabelOptions,
                         stage: _Stage, openness: np.ndarray | None = None) -> dict | None:
    """The first labelling without doubt from hints the shape gives
    (:mod:`autofdp.label.geometry_hints`), else the first doubted on its ears alone
    (:func:`autofdp.label.selfcheck.ears_off_their_tops`), or None when there is none;
    ``openness`` the mesh's :func:`autofdp.render.shading.ambient_occlusion` when already cast."""
    from dataclasses import replace

    surface = mesh.surface
    if openness is None:
        openness = ambient_occlusion(mesh.vertices, surface.faces)
    caster = SurfaceCaster(mesh.vertices, surface.faces)
    candidates = shape_hint_sets(mesh.vertices, surface.faces,
                                 vertex_normals(mesh.vertices, surface.faces), openness, caster)
    stage("geometry_hints", f"{len(candidates)} sets of five points found from the shape")
    ears_only = None  # the first set doubted on its ears alone
    for k, found in enumerate(candidates):
        try:
            rig = _label_with_hints(mesh, detector, replace(
                options, hints=found.points, hint_source="the shape (geometry_hints)"), stage,
                from_shape=True)
        except (MeshError, HintError, FapuError) as error:
            # A set whose points cannot measure the FAPU (mr. fixit's: its "nose" below its
            # "mouth") is not a face; the next set may be.
            stage("geometry_hints", f"shape's points {k + 1}: {error}")
            continue
        if found.mouth == "pockets" and not _lips_traced(rig):
            # Two mirrored pockets are a mouth only with a slit between them (else a pair of
            # dents anywhere, e.g. under the jaw, would do).
            stage("geometry_hints", f"shape's points {k + 1}: no slit between the mouth's "
                                    "corner pockets")
            continue
        doubts = rig["labelling"]["doubts"]
        stage("geometry_hints", f"shape's points {k + 1}: {len(doubts)} doubts" + "".join(
            f"; {d['message']}" for d in doubts))
        note = ("the detector did not label the face: labelled from five points the shape "
                "gives (the plane of symmetry, the eye sockets, the mouth, the nose tip); "
                "check them in `autofdp review`")
        if not doubts:
            rig["labelling"]["notes"].append(note)
            return rig
        if ears_only is None and all(d["code"] == "ears" for d in doubts):
            # The face is a face (no doubt on its landmarks); only the ears, which the side
            # search put on the cheeks of a head whose ears stand on its top, are doubted.
            # Kept if no set is free of doubt: the rig is written, doubted (exit 4).
            rig["labelling"]["notes"].append(note)
            ears_only = rig
    return ears_only


def _lips_traced(rig: dict) -> bool:
    """Whether the rig's lips were traced along a slit (:func:`_lips_on_the_slit`)."""
    return all(rig["fdp"].get(fdp, {}).get("method") == "template+lip_line"
               for fdp in ("8.1", "8.2", "2.2", "2.3"))


def median_confidence(rig: dict) -> float:
    """The median confidence of the rig's FDPs (0 when it has none)."""
    values = [float(e["confidence"]) for e in rig["fdp"].values()]
    return float(np.median(values)) if values else 0.0


def _label_styled(mesh: FaceMesh, detector: LandmarkDetector, options: LabelOptions,
                  stage: _Stage, colors: np.ndarray | None) -> dict:
    """One labelling of ``mesh`` drawn with per-vertex ``colors`` (None = the plain look)."""
    rotation = np.eye(3) if options.orientation is None else np.asarray(options.orientation)
    if options.auto_orient:
        rotation, score = choose_orientation(mesh, detector, colors)
        stage("orient", f"orientation chosen from 24 (face score {score:.2f})")
    scene = LabelScene(mesh, rotation, options.image_size, colors)
    try:
        return _label(scene, detector, options, stage)
    finally:
        scene.close()


def _label(
    scene: LabelScene, detector: LandmarkDetector, options: LabelOptions, stage: _Stage
) -> dict:
    mesh, size = scene.mesh, options.image_size
    whole = scene.whole_view()
    face = find_face_box(detector, scene.render(whole), small_faces=True)
    score = face.score
    if score < MIN_FACE_SCORE:
        raise MeshError(
            f"{mesh.path}: no face found on the mesh (best detector score {score:.2f}); "
            "check its orientation (--up/--front, or --auto-orient), or for a stylized or "
            "animal head give its eyes, nose tip and mouth corners with --hint hints.json"
        )
    # The detector's boxes in the order they are tried: the chosen face, then the others,
    # biggest first. A box the landmark model finds no face in (a baby's knee in a full-body
    # view) gives way to the next.
    others = sorted(face.others, key=lambda b: -float(np.prod(b[2:] - b[:2])))
    failure: MeshError | None = None
    boxes = [face.box, *others]
    for tried in range(len(boxes)):
        aimed = face_camera_from_box(scene, whole, boxes[tried])
        if aimed is None:
            failure = failure or MeshError(
                f"{mesh.path}: the face found in the view is not on the mesh's surface")
            continue
        camera, face_points = aimed
        # The geometric searches (ears, jaw corners, skull, tongue) keep to the chosen head.
        narrowing = scene.narrowing()
        left_out = scene.keep_to_head(face_points)
        try:
            # Turn the camera until it looks at the face head-on: whatever the mesh's
            # rotation, the final view is then the same, and so are the landmarks.
            camera, points = frontalise(scene, detector, camera, size)
        except MeshError as error:
            failure = failure or error
            scene.widen(narrowing)
            continue
        break
    else:
        raise failure if failure is not None else MeshError(f"{mesh.path}: no face found")
    if face.count > 1:
        which = ("the biggest, nearest the centre of the view" if tried == 0 else
                 f"another (the landmark model found no face in the {tried} tried before it,"
                 " the biggest first)")
        note = (f"{face.count} faces seen in the whole-mesh view: labelled {which}"
                + (f"; {left_out} mesh parts of the other heads left out" if left_out else
                   " (the heads are one connected part: the others were not left out)"))
        logger.warning("%s: %s", mesh.path, note)
        scene.notes.append(note)
    stage("find_face", f"face found (score {score:.2f})" + (
        f", {face.count} faces in view" if face.count > 1 else ""))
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
    center = np.nanmedian(points, axis=0)
    es_guess = float(np.linalg.norm(
        np.nanmean(points[list(LEFT_EYE)], axis=0) - np.nanmean(points[list(RIGHT_EYE)], axis=0)
    ))
    views = detect_views(scene, detector, camera, center, es_guess, options.views)
    view_hits, landmark_sets, cameras = views.hits, views.landmarks, views.cameras
    frontal_image, frontal_seen = views.first_image, views.frontal_seen
    stage("views", f"landmarks detected in {len(view_hits)} of {len(options.views)} views")

    consensus = combine_views(view_hits, inlier_radius=0.06 * es_guess,
                              first=0 if frontal_seen else None)
    lost = silhouette_points(scene, cameras[0], landmark_sets[0], view_hits[0], es_guess)
    onto_frontal_rays(consensus, lost, cameras[0], landmark_sets[0])
    covered = covered_eyes(scene, cameras[0], frontal_image, landmark_sets[0])
    placed = np.where(consensus.valid[:, None], consensus.point, lost)
    symmetry = landmark_frame(placed)
    estimates, missing = _map_fdps(scene, consensus, landmark_sets[0], lost, es_guess, covered,
                                   symmetry)
    stage("fdp", f"{len(estimates)} feature points labelled, {len(missing)} missing")
    rig = assemble_rig(scene, estimates, missing, symmetry.axes, consensus.views.max(initial=0),
                       options.timings)
    if _onto_ears_on_top(scene, rig, estimates):
        stage("fdp", "the ears stand on the head's top: their points placed on them")
        rig = assemble_rig(scene, estimates, missing, symmetry.axes,
                           consensus.views.max(initial=0), options.timings)
    to_mesh = scene.rotation.T
    rig["labelling"]["frontal_camera"] = {
        "eye": (to_mesh @ camera.eye).tolist(),
        "forward": (to_mesh @ camera.forward).tolist(),
        "up": (to_mesh @ camera.pose[:3, 1]).tolist(),
        "yfov": camera.yfov,
    }
    spread = {i: e.spread for i, e in estimates.items()}
    rig["labelling"]["doubts"] = [d.as_dict() for d in self_check(scene, rig, spread)]
    stage("selfcheck", f"self-check: {len(rig['labelling']['doubts'])} doubts")
    rig["labelling"]["seconds"]["selfcheck"] = round(options.timings["selfcheck"], 3)
    return rig


def self_check(scene: LabelScene, rig: dict, spread: dict[str, float]) -> list[Doubt]:
    """The doubts about ``rig`` (:func:`autofdp.label.selfcheck.check_labelling`).

    ``spread`` is each FDP's view disagreement in working units (the mesh's own: the working
    frame only turns it). The head's symmetry is measured on the surface labelling worked on.
    """
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    # Face frame in ES0 <-> working coordinates: working = rotation @ mesh.
    axes = frame.axes @ scene.rotation.T
    origin = scene.rotation @ frame.origin
    points = face_points(rig)
    plane = plane_of_symmetry(points, set(landmark_points(rig)))
    samples = face_samples((scene.vertices[scene.used] - origin) @ axes.T / es0, plane)
    images = mirror_images(samples, plane)
    on_surface, _, _ = scene.caster.closest(origin + es0 * images @ axes)
    asymmetry = head_asymmetry(images, (on_surface - origin) @ axes.T / es0)
    profile = chin_profile(scene.caster, points, plane, origin, axes, es0)
    widths = jaw_widths(scene.caster, points, origin, axes, es0)
    looked = {i: points[i] for i in landmark_points(rig) if i in points}
    front = front_depths(scene.caster, looked, origin, axes, es0)
    crown = crown_heights(scene.caster, points, origin, axes, es0)
    return check_labelling(rig, spread={i: s / es0 for i, s in spread.items()},
                           asymmetry=asymmetry, chin_profile=profile, jaw_widths=widths,
                           front_depths=front, crown=crown)


#: Confidence of ear points placed on ears that stand on the head's top (amber: by shape).
TOP_EAR_CONFIDENCE = 0.5


def _onto_ears_on_top(scene: LabelScene, rig: dict, estimates: dict[str, FdpEstimate]) -> bool:
    """Move the ear points onto ears that stand on the head's top (in place); whether it did.

    An animal's ears stand on its head's top, above the window the side search looks in,
    which then takes the cheeks. Where an ear rises there and every ear point of its side is
    far below it (:func:`autofdp.label.selfcheck.ears_off_their_tops`, what the ``ears``
    doubt finds), the side's points go onto that ear: its tip is the top (10.1/10.2), its back at
    half height the back (10.3/10.4), its base in front the upper contact with the head
    (10.9/10.10), its base behind the lower one (10.7/10.8) and its base outside the lobe's
    bottom (10.5/10.6), each the nearest surface point.
    """
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    axes = frame.axes @ scene.rotation.T
    origin = scene.rotation @ frame.origin
    points = face_points(rig)
    crown = crown_heights(scene.caster, points, origin, axes, es0)
    if crown is None:
        return False
    depths = _crown_depths(points)
    moved = False
    for side, (rise, x, top, _) in ears_off_their_tops(points, crown).items():
        row = crown[int(np.argmin(np.abs(CROWN_XS - x)))]
        tip = int(np.nanargmin(np.abs(row - top)))
        base = top - rise
        # The ear's own columns: those about the tip standing above half its rise.
        tall = np.nan_to_num(row, nan=-np.inf) > base + 0.5 * rise
        front = back = tip
        while front + 1 < len(row) and tall[front + 1]:
            front += 1
        while back > 0 and tall[back - 1]:
            back -= 1
        z_tip, z_front, z_back = depths[tip], depths[front], depths[back]
        wanted = {1: (x, top, z_tip), 3: (x, 0.5 * (top + base), z_back),
                  9: (x, base, z_front), 7: (x, base, z_back),
                  5: (x + side * 0.5 * (z_front - z_back + CROWN_STEP), base, z_tip)}
        for k, face_xyz in wanted.items():
            fdp = f"10.{k if side > 0 else k + 1}"
            if fdp not in estimates:
                continue
            on, _, _ = scene.caster.closest((origin + es0 * np.asarray(face_xyz) @ axes)[None])
            estimates[fdp].point = on[0]
            estimates[fdp].method = "shape: ear on the head's top"
            estimates[fdp].confidence = TOP_EAR_CONFIDENCE
            moved = True
    return moved


def _crown_depths(points: dict[str, np.ndarray]) -> np.ndarray:
    """z (ES0, face frame) of :func:`crown_heights`' columns."""
    corners = 0.5 * (points["3.7"][2] + points["3.12"][2])
    return corners + np.arange(-CROWN_REACH, CROWN_AHEAD + 1e-9, CROWN_STEP)


def crown_heights(caster: SurfaceCaster, points: dict[str, np.ndarray], origin: np.ndarray,
                  axes: np.ndarray, es0: float) -> np.ndarray | None:
    """The head's top seen from above (:func:`autofdp.label.selfcheck.ears_on_top`).

    Parameters are as :func:`chin_profile`'s (``points`` face frame in ES0).

    Returns
    -------
    (len(CROWN_XS), k) float or None
        y (ES0, face frame) where rays cast down along -y from 6 ES0 above the pupils met the
        head, rows across x (:data:`~autofdp.label.selfcheck.CROWN_XS`), columns every
        :data:`~autofdp.label.selfcheck.CROWN_STEP` along z from ``CROWN_REACH`` behind the
        outer eye corners' depth to ``CROWN_AHEAD`` in front; nan where a ray missed. None
        without the outer eye corners 3.7 and 3.12.
    """
    if not {"3.7", "3.12"} <= set(points):
        return None
    zs = _crown_depths(points)
    xx, zz = np.meshgrid(CROWN_XS, zs, indexing="ij")
    above = 6.0
    starts = np.stack([xx.ravel(), np.full(xx.size, above), zz.ravel()], axis=1)
    hits = caster.cast(origin + es0 * starts @ axes, np.tile(-axes[1], (xx.size, 1)))
    return np.where(hits.hit, above - hits.distance / es0, np.nan).reshape(xx.shape)


def front_depths(caster: SurfaceCaster, points: dict[str, np.ndarray], origin: np.ndarray,
                 axes: np.ndarray, es0: float) -> dict[str, float]:
    """Where the surface is first met from in front of each point
    (:func:`autofdp.label.selfcheck.front_hidden`).

    Parameters are as :func:`chin_profile`'s (``points`` face frame in ES0).

    Returns
    -------
    dict of FDP id to float
        Per point, z (ES0, face frame) of the first hit of a ray cast along -z through its x
        and y from 1 ES0 in front of every point; -inf where the ray missed.
    """
    if not points:
        return {}
    ids = list(points)
    starts = np.array([points[i] for i in ids], float)
    front = float(starts[:, 2].max()) + 1.0
    starts[:, 2] = front
    hits = caster.cast(origin + es0 * starts @ axes, np.tile(-axes[2], (len(ids), 1)))
    depth = np.where(hits.hit, front - hits.distance / es0, -np.inf)
    return dict(zip(ids, depth.tolist(), strict=True))


def jaw_widths(caster: SurfaceCaster, points: dict[str, np.ndarray], origin: np.ndarray,
               axes: np.ndarray, es0: float) -> dict[str, np.ndarray]:
    """How far out sideways the head reaches behind each jaw corner, at its height
    (:func:`autofdp.label.selfcheck.jaw_widening`).

    Parameters are as :func:`chin_profile`'s (``points`` face frame in ES0).

    Returns
    -------
    dict of FDP id to (k,) float
        Per jaw corner present (2.13 on the face's left, 2.14 on its right), the side-signed
        x (ES0) where rays cast inward from that side, at the corner's height, met the head,
        every :data:`~autofdp.label.selfcheck.JAW_WIDENING_STEP` from the corner's depth back
        :data:`~autofdp.label.selfcheck.JAW_WIDENING_REACH`; nan where a ray missed.
    """
    out = {}
    for fdp, side in JAW_CORNERS.items():
        if fdp not in points:
            continue
        corner = points[fdp]
        depths = corner[2] - np.arange(0.0, JAW_WIDENING_REACH + 1e-9, JAW_WIDENING_STEP)
        # From well outside any body's side (a whole animal's shoulders reach 1.6 ES0).
        starts = np.stack([np.full_like(depths, 10.0 * side), np.full_like(depths, corner[1]),
                           depths], axis=1)
        hits = caster.cast(origin + es0 * starts @ axes,
                           np.tile(-side * axes[0], (len(depths), 1)))
        out[fdp] = np.where(hits.hit, 10.0 - hits.distance / es0, np.nan)
    return out


def chin_profile(caster: SurfaceCaster, points: dict[str, np.ndarray], plane: float,
                 origin: np.ndarray, axes: np.ndarray, es0: float) -> np.ndarray | None:
    """The face's depth seen from in front along its midline, from the lower lip down to the
    chin (:func:`autofdp.label.selfcheck.profile_break`).

    Parameters
    ----------
    caster : SurfaceCaster
        The surface, working coordinates.
    points : dict of FDP id to (3,) float
        The rig's points, face frame in ES0 (:func:`autofdp.label.selfcheck.face_points`).
    plane : float
        x of the face's plane of symmetry, ES0.
    origin : (3,) float
        The face frame's origin, working coordinates.
    axes : (3, 3) float
        The face frame's axes (rows x, y, z) in working coordinates.
    es0 : float
        ES0, working units.

    Returns
    -------
    (k,) float or None
        z (ES0, face frame) of the first hit of rays cast along -z from in front of the face
        at x = ``plane``, every :data:`~autofdp.label.selfcheck.PROFILE_STEP` from 8.2's
        height down to 2.1's; -inf where a ray missed; None without 8.1, 8.2 and 2.1.
    """
    if not {"8.1", "8.2", "2.1"} <= set(points):
        return None
    heights = np.arange(points["8.2"][1], points["2.1"][1], -PROFILE_STEP)
    # Start in front of everything the profile can meet (the lips and the nose tip).
    front = max(p[2] for p in points.values()) + 1.0
    starts = np.stack([np.full_like(heights, plane), heights, np.full_like(heights, front)], 1)
    hits = caster.cast(origin + es0 * starts @ axes, np.tile(-axes[2], (len(heights), 1)))
    return np.where(hits.hit, front - hits.distance / es0, -np.inf)


#: Confidence of the points the template places (no detector saw them) and of the hinted ones.
TEMPLATE_CONFIDENCE, HINT_CONFIDENCE = 0.5, 0.9

#: The detector's eyes and mouth corners must be within this many eye distances of the hints
#: for its labelling to be kept over the template's.
HINT_AGREEMENT = 0.3


def _label_with_hints(
    mesh: FaceMesh, detector: LandmarkDetector, options: LabelOptions, stage: _Stage,
    from_shape: bool = False,
) -> dict:
    """Label from the five hints: framed by them, the detector's where it agrees, else the
    template's (:mod:`autofdp.label.template`). ``from_shape``: the hints are the shape's
    (:mod:`autofdp.label.geometry_hints`), whose nose tip is already the most protruding
    point on the plane of symmetry: the template keeps it (a click is only near the tip)."""
    surface = mesh.surface
    if not surface:
        raise MeshError(surface.problem)
    where = options.hint_source
    snapped = snap_hints(SurfaceCaster(mesh.vertices, surface.faces), options.hints, where)
    rotation = hint_frame(snapped, where).axes  # mesh -> working: +Y up, +Z out of the face
    scene = LabelScene(mesh, rotation, options.image_size)
    try:
        hints = np.stack([rotation @ snapped[name] for name in HINT_NAMES])
        es = float(np.linalg.norm(hints[1] - hints[0]))
        template = template_landmarks(scene.caster, hints, es)
        scene.keep_to_head(template)
        camera = framing_camera(template, np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]),
                                options.image_size, options.image_size, margin=FACE_MARGIN,
                                yfov=FACE_YFOV)
        stage("hints", f"face framed from the hints in {where}")
        lm = detector.detect(scene.render(camera))
        if lm:
            points = backproject(scene.caster, camera, lm.xy).raw_point
            seen = template_anchors(points)
            gap = np.linalg.norm(seen - hints, axis=1) / es
            if np.isfinite(gap).all() and gap.max() <= HINT_AGREEMENT:
                rig = _label_from_camera(scene, detector, camera, points, options, stage)
                scene.notes.append(f"framed from the hints in {where}; the detector found the "
                                   "face there")
                return _with_hints(scene, rig, snapped, detector_found=True)
            logger.info("hints: the detector's face is %.2f eye distances off the hints",
                        np.nanmax(gap))
        rig = _label_from_template(scene, camera, template, hints, es, options, stage,
                                   keep_nose=from_shape)
        return _with_hints(scene, rig, snapped, detector_found=False)
    finally:
        scene.close()


def _with_hints(scene: LabelScene, rig: dict, snapped: dict[str, np.ndarray],
                detector_found: bool) -> dict:
    """Record the hints in the rig, and doubt it where its points are far from them."""
    rig["labelling"]["hints"] = {name: [round(float(c), 7) for c in p]
                                 for name, p in snapped.items()}
    rig["labelling"]["notes"] = [*scene.notes, *[n for n in rig["labelling"]["notes"]
                                                 if n not in scene.notes]]
    doubts = rig["labelling"]["doubts"]
    doubt = hint_doubt(rig, snapped, HINT_AGREEMENT)
    if doubt is not None:
        doubts.append(doubt.as_dict())
    return rig


def _label_from_template(
    scene: LabelScene, camera: Camera, template: np.ndarray, hints: np.ndarray, es: float,
    options: LabelOptions, stage: _Stage, keep_nose: bool = False,
) -> dict:
    """Label from the template laid on the mesh (the detector did not find the face).

    The hinted eyes and mouth corners are kept where the hints are, and the nose tip too when
    ``keep_nose``; else it is the most protruding point near its hint."""
    xy, _ = camera.project(template)
    landmarks = FaceLandmarks(xy=xy, z=np.zeros(len(xy)), face_score=0.0,
                              presence=TEMPLATE_CONFIDENCE, iris_valid=True, box=np.zeros(4))
    n = len(template)
    consensus = Consensus(template.copy(), np.zeros(n), np.ones(n, int), np.ones(n, bool))
    symmetry = landmark_frame(template)
    scene.notes.append("the detector did not find the face: labelled from the five hints and "
                       "a face template laid on the mesh; check the points in `autofdp review`")
    estimates, missing = _map_fdps(scene, consensus, landmarks, template, es, {}, symmetry)
    traced = _lips_on_the_slit(scene, estimates, hints, es)
    _jaw_corners_mirrored(estimates, float(hints[:2, 0].mean()), es, scene.caster)
    if traced:
        stage("lips", f"lips traced along the mouth's slit ({traced} points)")
    # The hinted points are the user's own.
    for fdp, k in (("3.6", 0), ("3.5", 1), ("9.3", 2), ("8.4", 3), ("8.3", 4)):
        if fdp != "9.3" or keep_nose:  # else the most protruding point near the hint
            estimates[fdp].point = hints[k]
        estimates[fdp].method = "hint" + estimates[fdp].method.removeprefix("landmark")
        estimates[fdp].confidence = HINT_CONFIDENCE
    for e in estimates.values():
        if e.method.startswith("landmark"):
            e.method = "template" + e.method.removeprefix("landmark")
    stage("fdp", f"{len(estimates)} feature points placed from the template, "
                 f"{len(missing)} missing")
    rig = assemble_rig(scene, estimates, missing, symmetry.axes, 0, options.timings)
    if _onto_ears_on_top(scene, rig, estimates):
        stage("fdp", "the ears stand on the head's top: their points placed on them")
        rig = assemble_rig(scene, estimates, missing, symmetry.axes, 0, options.timings)
    spread = {i: e.spread for i, e in estimates.items()}
    rig["labelling"]["doubts"] = [d.as_dict() for d in self_check(scene, rig, spread)]
    stage("selfcheck", f"self-check: {len(rig['labelling']['doubts'])} doubts")
    return rig


def _lips_on_the_slit(scene: LabelScene, estimates: dict[str, FdpEstimate], hints: np.ndarray,
                      es: float) -> int:
    """Put the template's lip points on the mouth's slit traced between the hinted corners
    (:mod:`autofdp.label.lip_line`), in place; the number of points moved (0 when the slit's
    middle shows no slit: the template's lips stay)."""
    forward = face_forward(hints)
    corners = hints[3:5]
    guess = _on_surface_from(scene.caster, corners.mean(axis=0), forward, es)
    midline_x = float(hints[:2, 0].mean())
    guess[0] = midline_x
    guess = scene.caster.closest(guess[None])[0][0]
    points = _traced_lips(scene.caster, corners, guess, es, None)
    if points is not None and max(_lips_off(points, corners, es).values()) > LIP_SPAN_LIMIT:
        # The sweep's rays from the side met the cheeks before the slit (a gape set back
        # under a snout's cheeks): the slit seen from in front, if it lies between the corners.
        columns = _traced_lips(scene.caster, corners, guess, es, forward)
        if columns is not None and max(_lips_off(columns, corners, es).values()) \
                <= LIP_SPAN_LIMIT:
            points = columns
    if points is None:
        return 0
    # (the self-check's lower_lip_setback, along the face's forward here)
    lower = max(float(points["8.2"] @ forward), float(points["2.3"] @ forward))
    if (float(points["8.1"] @ forward) - lower) / es > LOWER_LIP_SETBACK_LIMIT:
        # Seen from in front, the muzzle overhangs the lower jaw (the bison): the lower lip
        # traced by the corners, behind the upper lip, goes onto the jaw's front below it.
        up = np.array([0.0, 1.0, 0.0]) - forward[1] * forward
        points = lower_lip_on_jaw(scene.caster, points, forward, up / np.linalg.norm(up), es,
                                  PROFILE_BREAK_LIMIT)
    for fdp, p in points.items():
        if fdp in estimates:
            estimates[fdp].point = p
            estimates[fdp].method = "template+lip_line"
    _snout_midline(scene, estimates, midline_x, es)
    _chin_under_jaw(scene.caster, estimates, forward, es)
    return len(points)


#: The chin under a lower jaw whose profile breaks: how far behind the jaw's front (ES0) the
#: ray up onto its underside is cast, and how far below the break it starts.
CHIN_BEHIND_FRONT, CHIN_RAY_BELOW = 0.1, 0.02


def _chin_under_jaw(caster: SurfaceCaster, estimates: dict[str, FdpEstimate],
                    forward: np.ndarray, es: float) -> None:
    """The chin on the lower jaw's underside where the profile from the lower lip down to the
    template's chin breaks (:func:`autofdp.label.selfcheck.profile_break`: the rays leave
    the jaw for something hanging below and behind it, the bison's dewlap), in place.

    Seen from in front along the midline (``forward``, unit, the way the face looks), the
    jaw's front ends where the profile falls back from the lower lip by more than
    :data:`~autofdp.label.lip_line.JAW_FRONT_DEPTH`: the chin boss 2.10 goes there, the
    bottom of the chin 2.1 on the underside :data:`CHIN_BEHIND_FRONT` behind it (a ray cast
    up from just below the break), the chin's corners 2.11/2.12 moved with 2.1 onto the
    surface nearest them. A profile that does not break (a face's, the goat's, Suzanne's)
    keeps the chin where it is."""
    if not {"8.2", "2.1", "2.10", "2.11", "2.12"} <= set(estimates):
        return
    up = np.array([0.0, 1.0, 0.0]) - forward[1] * forward
    up /= np.linalg.norm(up)
    lip, chin = estimates["8.2"].point, estimates["2.1"].point
    drops = np.arange(0.0, float((lip - chin) @ up), PROFILE_STEP * es)
    if len(drops) < 2:
        return
    origins = lip + 3.0 * es * forward - drops[:, None] * up
    hits = caster.cast(origins, np.tile(-forward, (len(drops), 1)))
    # The lower lip heads the profile (depth 0): on a jaw as thin as the bison's, the ray at
    # its own height may already pass under the jaw.
    depths = np.concatenate([[0.0], np.where(hits.hit, (3.0 * es - hits.distance) / es,
                                             -np.inf)])
    points = np.concatenate([lip[None], hits.point])
    if first_break(depths, PROFILE_BREAK_LIMIT) is None:
        return
    # The jaw's front: the rays from the lower lip down as far forward as it, give or take
    # JAW_FRONT_DEPTH (the break itself may come only further down: seen along a forward
    # tilted down the face, the jaw's underside slopes back by steps smaller than a break).
    on_front = np.cumprod(depths >= -JAW_FRONT_DEPTH).astype(bool)
    boss = points[int(np.flatnonzero(on_front)[-1])]
    start = boss - CHIN_BEHIND_FRONT * es * forward - (PROFILE_STEP + CHIN_RAY_BELOW) * es * up
    under = caster.cast(start[None], up[None])
    if not under.hit[0] or under.distance[0] > 0.5 * es:
        return
    shift = under.point[0] - chin
    estimates["2.1"].point = under.point[0]
    estimates["2.10"].point = boss
    for fdp in ("2.11", "2.12"):
        estimates[fdp].point = caster.closest((estimates[fdp].point + shift)[None])[0][0]
    for fdp in ("2.1", "2.10", "2.11", "2.12"):
        estimates[fdp].method = "template+jaw_underside"


def _traced_lips(caster: SurfaceCaster, corners: np.ndarray, guess: np.ndarray, es: float,
                 front: np.ndarray | None) -> dict[str, np.ndarray] | None:
    """The lip points ``{fdp: (3,)}`` (working frame) of the slit traced between the mouth
    ``corners (2, 3)`` (:func:`trace_lip_line`, swept or, with ``front``, in columns seen
    from in front), or None when its middle shows no slit or no lips above and below it (a
    round hole)."""
    line = trace_lip_line(caster, corners[0], corners[1], guess, es, front)
    if line.depth[len(line.depth) // 2] <= 0:
        return None
    points = lip_fdps(line)
    if not points["8.1"][1] > points["8.2"][1] or points["2.2"][1] < points["2.3"][1]:
        return None
    return points


def _lips_off(points: dict[str, np.ndarray], corners: np.ndarray, es: float
              ) -> dict[str, float]:
    """How far (ES) each lip point of ``points`` (working frame) lies outside the mouth
    ``corners (2, 3)`` or behind them (:func:`autofdp.label.selfcheck.lips_off_corners`)."""
    scaled = {fdp: p / es for fdp, p in points.items()}
    scaled["8.4"], scaled["8.3"] = corners[0] / es, corners[1] / es
    return lips_off_corners(scaled)


def _snout_midline(scene: LabelScene, estimates: dict[str, FdpEstimate], midline_x: float,
                   es: float) -> None:
    """Under a snout, the nose's bottom (9.15) and the chin (2.1) of the template are not
    above and below the traced lips (the snout's tip overhangs its mouth in the face frame
    of eyes and mouth corners): 9.15 then goes on the surface half way from the upper
    lip's middle up to the nose tip, and 2.1 to the lowest midline vertex under the lower
    lip (within 0.5 ES0 behind it and 0.1 in front), in place. A face whose points are
    already in that order keeps them."""
    y = {i: estimates[i].point[1] for i in ("9.3", "9.15", "8.1", "8.2", "2.1")
         if i in estimates}
    if len(y) < 5:
        return
    if not y["9.15"] > y["8.1"]:
        between = estimates["8.1"].point + 0.5 * (estimates["9.3"].point
                                                  - estimates["8.1"].point)
        estimates["9.15"].point = scene.caster.closest(between[None])[0][0]
        estimates["9.15"].method = "template+snout"
    if not y["2.1"] < y["8.2"]:
        lip = estimates["8.2"].point
        v = scene.vertices[scene.used]
        near = ((np.abs(v[:, 0] - midline_x) < 0.05 * es) & (v[:, 1] < lip[1])
                & (v[:, 2] > lip[2] - 0.5 * es) & (v[:, 2] < lip[2] + 0.1 * es))
        if near.any():
            estimates["2.1"].point = v[near][np.argmin(v[near][:, 1])]
            estimates["2.1"].method = "template+snout"


#: Jaw corners of a template labelling farther apart than this (ES0) from each other's mirror
#: image: one is on a cheek (the goat's right one, 0.81 ES0 forward of its left).
JAW_MIRROR_LIMIT = 0.3


def _jaw_corners_mirrored(estimates: dict[str, FdpEstimate], midline_x: float, es: float,
                          caster: SurfaceCaster) -> None:
    """Template jaw corners 2.13/2.14 that do not mirror each other: the one farther back
    (the jaw's corner is behind the cheek's bulge, which the side rays may find instead) is
    kept and mirrored onto the other side (in place)."""
    if not {"2.13", "2.14"} <= set(estimates):
        return
    left, right = estimates["2.13"], estimates["2.14"]
    image = right.point * np.array([-1.0, 1.0, 1.0]) + np.array([2 * midline_x, 0.0, 0.0])
    if np.linalg.norm(image - left.point) <= JAW_MIRROR_LIMIT * es:
        return
    keep, other = (left, right) if left.point[2] < right.point[2] else (right, left)
    mirrored = keep.point * np.array([-1.0, 1.0, 1.0]) + np.array([2 * midline_x, 0.0, 0.0])
    other.point = caster.closest(mirrored[None])[0][0]
    other.method = "template+mirrored"


def _on_surface_from(caster: SurfaceCaster, point: np.ndarray, forward: np.ndarray, es: float
                     ) -> np.ndarray:
    """Where a ray from two eye distances in front of ``point`` back along ``forward`` meets
    the surface (the closest surface point when it meets nothing)."""
    hit = caster.cast((point + 2.0 * es * forward)[None], (-forward)[None])
    return hit.point[0].copy() if hit.hit[0] else caster.closest(point[None])[0][0]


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
    the face's frame from the landmarks (:func:`landmark_frame`), working coordinates.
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
                                          method, note, spread=s)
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


