"""Rotational FAPs: the eyeballs (23-26), the head (48-50) and the jaw hinge (FAP 3).

Each entry of the rig's ``"rotations"`` is keyed by the FAP number and holds ``center`` (3,)
and ``axis`` (3,) in mesh coordinates, ``radians_per_unit``, and the ``vertices`` it turns with
their ``weights``: a FAP of value v turns vertex i by ``v * radians_per_unit * weight_i`` about
the axis through the centre. The axis is Table C-1's, turned into mesh coordinates, and the
rotation right-handed, so a positive value gives Table C-1's positive motion (yaw: the front turns
to the face's left; pitch: the front turns down; roll: the face's left side goes up).
The animation applies them after the FaceDefTables: jaw, eyeballs, head last.

Jaw. Table C-1 moves open_jaw's point 2.1 straight down, and the paper does so with a FaceDefTable
of the chin region; a real jaw turns about the temporomandibular joints. ``jaw="rotation"``
(the default) turns the lower face about an axis along the face's x through the rami, level
with the mouth, before the ears (10.7/10.8) or behind the jaw corners 2.13/2.14, by
``MNS0/1024 / |chin - hinge|`` radians per unit, so the chin travels the FAP's distance along its
arc. Looking at both with FAP 3 = 700 on the ICT head
and the MediaPipe face (``benchmarks/bench_regions.py --pictures``): the translation barely opens
the mouth -- the chin moves the full amount but the lower lip, 0.7 ES0 up the chin region, only by
its small weight, so the chin stretches down and the lips stay nearly shut; the hinge rotation
opens the mouth, the whole lower lip and chin move together, the lower teeth and tongue (separate
components below the mouth line) come with them, and the mouth corners blend over 0.3 MW0.
``jaw="translation"`` keeps the paper's behaviour.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np
from scipy.sparse import csgraph

from autofdp.fapu import AU, FaceFrame
from autofdp.geometry.components import neighbour_mean
from autofdp.geometry.harmonic import harmonic_fill
from autofdp.resources import fap_table
from autofdp.rig.falloff import falloff_weights, smoothstep
from autofdp.rig.regions import Barrier, RegionBuilder

logger = logging.getLogger(__name__)

JAW_MODES = ("rotation", "translation")
DEFAULT_JAW = "rotation"

#: Eyeball radius accepted by the sphere fit, in ES0 (adult: 12 mm / 63 mm = 0.19).
EYEBALL_RADIUS_RANGE = (0.08, 0.32)
#: Largest RMS residual of an eyeball's sphere fit, as a fraction of its radius.
EYEBALL_MAX_RESIDUAL = 0.08
#: An iris part without an eyeball (:func:`find_iris_disc`) lies within this of its pupil, in
#: ES0 (an iris is 12 mm across, ES0 about 63 mm).
IRIS_DISC_REACH = 0.15
#: Head pivot (7.1) estimated when unlabelled, face frame, in ES0 from the pupils' midpoint:
#: the occipital condyles sit about 55 mm below the eyes and 70 mm behind the corneas.
HEAD_PIVOT_ESTIMATE = (0.0, -0.85, -1.1)
#: The head weight falls from 1 to 0 over this length down the neck, in ES0.
NECK_BLEND = 0.6
#: Depth of the jaw's opening axis in front of the ears' lower contact points 10.7/10.8, and
#: behind the jaw corners 2.13/2.14 (the jaw's widest point at the corner's height), in ES0.
HINGE_BEFORE_EARS = 0.35
HINGE_BEHIND_JAW_CORNERS = 0.35
#: Jaw hinge when neither ears nor jaw corners are labelled (face frame, ES0 from the pupils).
HINGE_ESTIMATE = (0.0, -0.45, -1.0)
#: Where the ears are labelled, the hinge goes this fraction of the way from the mouth's height
#: up to the ear canal's (between the ears' contact points with the face).
HINGE_TOWARD_CONDYLES = 0.5
#: Half-width (ES0) of the jaw's fade across the plane from its hinge to the mouth corners.
JAW_BLEND = 0.5
#: Times the jaw's weights are averaged over each vertex's neighbours within its fade (never
#: across the lips).
JAW_SMOOTHING = 2

#: A part is another shell of an eyeball when its sphere's centre is within this fraction of the
#: ball's radius of the ball's, its radius within this ratio of the ball's, and it has a vertex
#: within this angle (degrees) of the pupil's direction from the centre.
SHELL_CENTER_TOLERANCE = 0.15
SHELL_RADIUS_RATIO = 1.25
SHELL_PUPIL_ANGLE = 10.0


def rotation_faps_of(fdp_id: str) -> list[int]:
    """The rotational FAPs whose entry depends on feature point ``fdp_id``."""
    return {"3.5": [19, 21, 23, 25], "3.6": [20, 22, 24, 26], "7.1": [48, 49, 50],
            "2.1": [3, 48, 49, 50], "2.13": [3], "2.14": [3],
            "3.1": [19], "3.3": [21], "3.7": [19, 21], "3.11": [19, 21],
            "3.2": [20], "3.4": [22], "3.8": [20, 22], "3.12": [20, 22]}.get(fdp_id, [])


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through points.

    Parameters
    ----------
    points : (k, 3) float
        k >= 4 points, mesh units.

    Returns
    -------
    center : (3,) float
    radius : float
    rms : float
        Root-mean-square distance of the points from the sphere, mesh units.
    """
    points = np.asarray(points, float)
    # |p|^2 = 2 c.p + (r^2 - |c|^2) is linear in (c, r^2 - |c|^2).
    a = np.c_[2.0 * points, np.ones(len(points))]
    b = (points ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    center = sol[:3]
    radius = float(np.sqrt(max(sol[3] + center @ center, 0.0)))
    rms = float(np.sqrt(np.mean((np.linalg.norm(points - center, axis=1) - radius) ** 2)))
    return center, radius, rms


def components(builder: RegionBuilder) -> np.ndarray:
    """Connected component label ``(n,)`` of every vertex (welded graph, no cuts)."""
    _, labels = csgraph.connected_components(builder.solver.graph, directed=False)
    return labels[builder.solver.rep]


def mouth_parts(builder: RegionBuilder, labels: np.ndarray, skin: int) -> np.ndarray:
    """Separate parts whose centre is inside the mouth: teeth, gums, tongue, a mouth bag.

    Behind the lips, between the mouth corners (with a fifth to spare), above the chin and
    below the top lip by less than half the mouth's width (the top molars' crowns and gums sit
    that high); parts drawn as surfaces only.

    Parameters
    ----------
    builder : RegionBuilder
    labels : (n,) int
        Connected part of each vertex (:func:`components`).
    skin : int
        The skin's part (never inside).

    Returns
    -------
    (k,) int64
        Their component labels (``labels``' values).
    """
    fdp = builder.rig["fdp"]
    face = builder.face_coords
    need = [i for i in ("8.1", "8.2", "8.3", "8.4", "2.1") if i in fdp]
    if len(need) < 5:
        return np.zeros(0, np.int64)
    pts = {i: face[builder.fdp_vertex(i)] for i in need}
    counts = np.bincount(labels)
    centres = np.stack([np.bincount(labels, weights=face[:, k]) for k in range(3)], 1) / \
        np.maximum(counts, 1)[:, None]
    # Only parts drawn as surfaces: MakeHuman's loose helper vertices (in no triangle) are not.
    drawn = np.zeros(len(counts), bool)
    drawn[labels[np.unique(np.asarray(builder.solver.faces, np.int64))]] = True
    half = 0.5 * abs(pts["8.3"][0] - pts["8.4"][0])
    inside = ((np.abs(centres[:, 0]) < 1.2 * half)
              & (centres[:, 1] < pts["8.1"][1] + half) & (centres[:, 1] > pts["2.1"][1])
              & (centres[:, 2] < min(pts["8.1"][2], pts["8.2"][2])) & drawn)
    inside[skin] = False
    return np.flatnonzero(inside).astype(np.int64)


#: A part inside the mouth larger than this many times the median one is soft tissue (the
#: gums and tongue as one mesh), not a tooth: it is split vertex by vertex.
SOFT_PART_SIZE = 5.0
#: Fewer parts than this inside the mouth keep the mandible's fade: teeth come in rows.
MIN_DENTITION = 3
#: Rounds of averaging over a soft part's own edges between its upper and lower halves.
SOFT_PART_SMOOTHING = 8


def mouth_part_weights(builder: RegionBuilder, labels: np.ndarray, skin: int,
                       plane_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The jaw's weight on the parts inside the mouth: each tooth rigid, the gums split.

    The mandible's fade across its plane (``plane_weights``) is the skin's: half a cheek
    wide, it runs through the teeth, and played on them it turned ICT's top teeth by a third
    of the jaw and bent each tooth (docs/notes/motion.md). A tooth is bone: it turns with the
    jaw (weight 1) when most of the fade's weight on it says it is the jaw's (mean >= 0.5),
    else it stays with the skull (0). A part much larger than the teeth (gums and tongue in one
    mesh, :data:`SOFT_PART_SIZE`) takes, vertex by vertex, the weight of the nearest tooth,
    averaged over its own edges (:data:`SOFT_PART_SMOOTHING` rounds) where its top and bottom
    halves meet: the bottom gums and the tongue go with the bottom teeth, the top gums stay.
    Without teeth (fewer than :data:`MIN_DENTITION` parts) every part keeps the fade.

    Parameters
    ----------
    builder : RegionBuilder
    labels : (n,) int
        Connected part of each vertex (:func:`components`).
    skin : int
        The skin's part.
    plane_weights : (n,) float
        The mandible's weights across its plane, file order.

    Returns
    -------
    vertices : (k,) int64
        The mouth parts' vertices.
    weights : (k,) float64
        Their jaw weights, in [0, 1].
    """
    from scipy.spatial import cKDTree

    parts = mouth_parts(builder, labels, skin)
    if len(parts) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    if len(parts) < MIN_DENTITION:
        # One or two parts (a mouth bag, a tongue) are no dentition to tell the jaws apart by.
        ids = np.flatnonzero(np.isin(labels, parts))
        return ids, np.asarray(plane_weights, float)[ids]
    counts = np.bincount(labels)
    sizes = counts[parts]
    soft = sizes > SOFT_PART_SIZE * np.median(sizes)
    teeth = parts[~soft]
    w = np.asarray(plane_weights, float).copy()
    means = np.bincount(labels, weights=w) / np.maximum(counts, 1)
    ids = np.flatnonzero(np.isin(labels, parts))
    if len(teeth) == 0:
        return ids, w[ids]
    tooth_ids = np.flatnonzero(np.isin(labels, teeth))
    jaw_side = (means[labels[tooth_ids]] >= 0.5).astype(float)
    w[tooth_ids] = jaw_side
    tree = cKDTree(builder.vertices[tooth_ids])
    faces = np.asarray(builder.solver.faces, np.int64)
    for part in parts[soft]:
        own = np.flatnonzero(labels == part)
        _, nearest = tree.query(builder.vertices[own])
        value = jaw_side[nearest]
        step = neighbour_mean(faces, own, len(labels))
        for _ in range(SOFT_PART_SMOOTHING):
            value = step @ value
        w[own] = value
    return ids, w[ids]


def find_eyeball(vertices: np.ndarray, labels: np.ndarray, pupil: np.ndarray,
                 frame: FaceFrame, es0: float) -> tuple[np.ndarray, np.ndarray] | str:
    """The eyeball behind a pupil: a near-spherical separate component.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.
    labels : (n,) int
        Connected component of each vertex.
    pupil : (3,) float
        The pupil's position (3.5 or 3.6), mesh coordinates.
    frame : FaceFrame
        The face frame.
    es0 : float
        ES0, mesh units.

    Returns
    -------
    (center (3,) float, vertex ids (k,) int64), or a str saying why there is none.
    """
    near = np.linalg.norm(vertices - pupil, axis=1) < 0.35 * es0
    candidates = np.unique(labels[near])
    sizes = np.bincount(labels)
    best = None
    reasons = []
    for comp in candidates:
        if sizes[comp] < 8 or sizes[comp] > 0.5 * len(vertices):
            reasons.append(f"component of {sizes[comp]} vertices")
            continue
        ids = np.flatnonzero(labels == comp)
        center, radius, rms = fit_sphere(vertices[ids])
        lo, hi = EYEBALL_RADIUS_RANGE
        behind = frame.to_face(center[None])[0, 2] < frame.to_face(pupil[None])[0, 2]
        ok = (lo * es0 <= radius <= hi * es0 and rms <= EYEBALL_MAX_RESIDUAL * radius and behind
              and np.linalg.norm(center - pupil) < 1.5 * radius)
        if not ok:
            reasons.append(f"{sizes[comp]}-vertex component fits a sphere of radius "
                           f"{radius / es0:.2f} ES0 with residual {rms / max(radius, 1e-30):.2f}")
            continue
        if best is None or sizes[comp] > sizes[best[0]]:
            best = (comp, center, radius)
    if best is None:
        return "no spherical component behind the pupil (" + "; ".join(reasons[:4]) + ")"
    comp, center, radius = best
    # The iris, cornea and pupil are often separate components in the same ball (the cornea
    # bulges a little beyond the sclera's sphere); they cover the pupil. Overlays that sit on the
    # ball along the lids (tear film, occlusion shells) are rings around the opening: they do
    # not cover the pupil and stay with the lids.
    # A second shell of the same ball (ICT: the sclera inside a clear cornea-and-sclera shell)
    # is a sphere about the same centre, of about the same radius, that covers the pupil's
    # direction: it turns with the ball. The films along the lids are concentric too but are
    # rings around the opening, so they do not cover the pupil's direction.
    gaze = (pupil - center) / max(np.linalg.norm(pupil - center), 1e-30)
    parts = [comp]
    for other in candidates:
        ids = np.flatnonzero(labels == other)
        reach = np.linalg.norm(vertices[ids] - center, axis=1).max() / radius
        gap = np.min(np.linalg.norm(vertices[ids] - pupil, axis=1)) / radius
        own = gap == 0.0  # the pupil's own component (the iris, the cornea)
        shell = False
        if len(ids) >= 8:
            o_center, o_radius, o_rms = fit_sphere(vertices[ids])
            rays = vertices[ids] - center
            cos = (rays @ gaze) / np.maximum(np.linalg.norm(rays, axis=1), 1e-30)
            shell = (np.linalg.norm(o_center - center) < SHELL_CENTER_TOLERANCE * radius
                     and 1 / SHELL_RADIUS_RATIO < o_radius / radius < SHELL_RADIUS_RATIO
                     and o_rms <= EYEBALL_MAX_RESIDUAL * o_radius
                     and cos.max() > np.cos(np.radians(SHELL_PUPIL_ANGLE)))
        if other != comp and sizes[other] < sizes[comp] * 2 and (
                (own and reach < 1.3) or (gap < 0.2 and reach < 1.05) or shell):
            parts.append(other)
    return center, np.flatnonzero(np.isin(labels, parts)).astype(np.int64)


def find_iris_disc(vertices: np.ndarray, labels: np.ndarray, pupil_vertex: int,
                   frame: FaceFrame, es0: float) -> tuple[np.ndarray, np.ndarray] | None:
    """An iris without an eyeball: the pupil's own small part, turning about an estimate.

    Some faces model the iris alone, a disc or cap in front of the skin's eye opening with no
    ball behind it (MediaPipe's face with iris: a centre and four rim points). It is the eye
    all the same: the gaze turns it, thrust moves it. It turns about the eyeball's centre
    estimated :data:`EYEBALL_RADIUS_ESTIMATE` ES0 behind the pupil, the centre the lids then
    turn about too.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates.
    labels : (n,) int
        Connected component of each vertex.
    pupil_vertex : int
        The pupil's (3.5 or 3.6) vertex.
    frame : FaceFrame
    es0 : float
        ES0, mesh units.

    Returns
    -------
    (center (3,) float, vertex ids (k,) int64), or None where the pupil's part is no such disc
    (it is the skin, or reaches beyond :data:`IRIS_DISC_REACH` ES0 of the pupil).
    """
    ids = np.flatnonzero(labels == labels[pupil_vertex])
    pupil = vertices[pupil_vertex]
    if len(ids) < 2 or np.linalg.norm(vertices[ids] - pupil, axis=1).max() > IRIS_DISC_REACH * es0:
        return None
    return pupil - EYEBALL_RADIUS_ESTIMATE * es0 * frame.axes[2], ids.astype(np.int64)


def _face_point(frame: FaceFrame, face_xyz: np.ndarray) -> np.ndarray:
    return frame.origin + np.asarray(face_xyz, float) @ frame.axes


def head_weights(vertices: np.ndarray, frame: FaceFrame, pivot: np.ndarray, chin: np.ndarray,
                 es0: float) -> np.ndarray:
    """Weight of the head rotation per vertex: 1 on the head, smoothly 0 down the neck.

    The boundary is a plane along the face's x through a point just below the pivot and a point
    below the chin; the weight falls from 1 to 0 over ``NECK_BLEND`` ES0 below it (the neck), and
    is exactly 0 further down (a body stays still).

    Returns
    -------
    (n,) float64
        In [0, 1].
    """
    x = frame.axes[0]
    q = pivot - 0.1 * es0 * frame.axes[1]
    c = chin - 0.25 * es0 * frame.axes[1]
    normal = np.cross(c - q, x)
    normal /= np.linalg.norm(normal)
    if normal @ frame.axes[1] < 0:
        normal = -normal
    s = (vertices - q) @ normal
    blend = NECK_BLEND * es0
    return smoothstep((s + blend) / blend)


def _entry(fdp: str, kind: str, center: np.ndarray, axis: np.ndarray, per_unit: float,
           ids: np.ndarray, weights: np.ndarray) -> dict:
    return {"fdp": fdp, "kind": kind, "center": np.asarray(center, float),
            "axis": np.asarray(axis, float), "radians_per_unit": float(per_unit),
            "vertices": np.asarray(ids, np.int64), "weights": np.asarray(weights, float)}


def table_axis(fap: int, frame: FaceFrame) -> np.ndarray:
    """Table C-1's rotation axis of a FAP, unit vector in mesh coordinates."""
    row = fap_table()[fap]
    axis = frame.to_mesh_direction(np.array([float(row["dx"]), float(row["dy"]),
                                             float(row["dz"])]))
    return axis / np.linalg.norm(axis)


#: The jaw's rate is set so that this value of open_jaw moves the chin down by exactly its
#: distance: the drop along the arc is a little less than linear above it and more below, and
#: in the middle of the range that stays within 5 % from 0 to 1024 on a human jaw.
JAW_REFERENCE_VALUE = 256.0


def _jaw_rate(chin: np.ndarray, mns0: float) -> float:
    """Radians per unit of FAP 3 such that :data:`JAW_REFERENCE_VALUE` drops the chin its way.

    ``chin`` is the chin relative to the hinge in the face frame (y up, z forward): turning by
    ``a`` about x drops it by ``z sin a + y (1 - cos a)`` (y < 0: a chin below the hinge drops
    less than it turns).
    """
    y, z = float(chin[1]), float(chin[2])
    target = JAW_REFERENCE_VALUE * mns0 / 1024.0
    # z sin a - y cos a = rho sin(a - psi), so the drop is target at a = psi + asin(...).
    rho, psi = float(np.hypot(y, z)), float(np.arctan2(y, z))
    reach = (target - y) / rho
    if not -1.0 <= reach <= 1.0:
        return target / z / JAW_REFERENCE_VALUE  # cannot drop that far: the small-angle rate
    return (psi + float(np.arcsin(reach))) / JAW_REFERENCE_VALUE


#: How far from the lips (MW0, geodesic) the jaw's weight is the harmonic fill between the lips.
MOUTH_REACH = 0.5
#: A lip's height, MW0 (lips about 8-10 mm high, MW0 about 50 mm).
LIP_HEIGHT = 0.2
#: The fraction of each half of the mouth, at the corner's end, where neither lip is held.
LIP_CORNER_FREE = 0.25


def jaw_around_mouth(builder: RegionBuilder, lips: Barrier, plane_weights: np.ndarray
                     ) -> np.ndarray:
    """The jaw's weight around the mouth: 1 on the lower lip, 0 on the upper, smooth between.

    Within :data:`MOUTH_REACH` of the lips the weight is the harmonic fill
    (:func:`autofdp.geometry.harmonic.harmonic_fill`, on the graph cut between the lips) of 1
    on the lower lip's edge, 0 on the upper lip's and the mandible's plane weights beyond: the
    lower lip and the chin under it turn fully, each mouth corner and the cheek beside it take
    about half (they stretch between the jaws, no crease), the upper lip stays.

    Parameters
    ----------
    builder : RegionBuilder
    lips : Barrier
        The lip barrier.
    plane_weights : (n,) float
        The mandible's weights away from the mouth, file order.

    Returns
    -------
    (n,) float64
    """
    solver = builder.cut_solver
    rep = solver.rep
    values = np.asarray(plane_weights, np.float64)[rep].copy()
    near = np.minimum(lips.upper_distance, lips.lower_distance) < \
        MOUTH_REACH * builder.fapu["MW0"]
    # Both lips are held (lower 1, upper 0) in the middle of the mouth only: towards each
    # corner they are free, so the two sides of the cut meet smoothly at its end instead of
    # a still vertex beside a moving one.
    face_x = builder.face_coords[:, 0]
    xa, xb = face_x[lips.path].min(), face_x[lips.path].max()
    half = 0.5 * (xb - xa) * (1.0 - LIP_CORNER_FREE)
    middle = np.abs(face_x - 0.5 * (xa + xb)) < half
    # Each lip: nearer its own edge than the other's, within LIP_HEIGHT of it.
    height = LIP_HEIGHT * builder.fapu["MW0"]
    # Which side of the mouth line a vertex is on, in the face frame: the race alone can hand
    # a vertex by the corner, through the mouth, to the other lip.
    order = np.argsort(face_x[lips.path], kind="stable")
    line_y = np.interp(face_x, face_x[lips.path][order], builder.face_coords[lips.path, 1][order])
    above = builder.face_coords[:, 1] >= line_y
    upper_lip = middle & above & (lips.upper_distance < lips.lower_distance) & \
        (lips.upper_distance < height)
    lower_lip = middle & ~above & (lips.lower_distance < lips.upper_distance) & \
        (lips.lower_distance < height)
    upper = np.unique(rep[np.concatenate([lips.path[middle[lips.path]],
                                          np.flatnonzero(upper_lip)]).astype(np.int64)])
    # The lower lip's edge (the cut's lower side and the lower contour) and body.
    edge = np.concatenate([lips.cut_edges[:, 1], lips.lower_path]).astype(np.int64)
    lower = np.unique(rep[np.concatenate([edge[middle[edge]], np.flatnonzero(lower_lip)])])
    upper = np.setdiff1d(upper, lower)
    free = near & (builder.labels == builder.skin) & (np.arange(len(rep)) == rep)
    free[lower] = False
    free[upper] = False
    values[lower] = 1.0
    values[upper] = 0.0
    return np.clip(harmonic_fill(solver.graph, values, free)[rep], 0.0, 1.0)


def jaw_rotation(builder: RegionBuilder, rig: Mapping, labels: np.ndarray,
                 head_w: np.ndarray) -> tuple[dict | None, str]:
    """FAP 3 as a rotation about the jaw hinge; ``(entry or None, note)``."""
    fdp = rig["fdp"]
    if "2.1" not in fdp:
        return None, "no jaw rotation: the chin 2.1 is not labelled"
    frame = builder.frame
    es0, mns0 = builder.fapu["ES0"], builder.fapu["MNS0"]
    v = builder.vertices
    chin_id = builder.fdp_vertex("2.1")
    chin = v[chin_id]
    # The axis the jaw opens about, rotation and the condyles' forward glide together, runs
    # through the rami about level with the teeth (near the mandibular foramina): level with
    # the mouth, a third of the way from the ears' front to the jaw's front edge. (About the
    # condyles themselves, before the ears, the chin would move back more than down.)
    face = {i: frame.to_face(v[builder.fdp_vertex(i)][None])[0] for i in fdp
            if i in ("2.2", "2.3", "8.3", "8.4", "10.7", "10.8", "10.9", "10.10", "2.13",
                     "2.14")}
    mouth = [face[i][1] for i in ("2.2", "2.3", "8.3", "8.4") if i in face]
    if "10.7" in face and "10.8" in face:
        depth = 0.5 * (face["10.7"][2] + face["10.8"][2]) + HINGE_BEFORE_EARS * es0
        note = "jaw hinge through the rami, level with the mouth, before the ears 10.7/10.8"
    elif "2.13" in face and "2.14" in face:
        depth = 0.5 * (face["2.13"][2] + face["2.14"][2]) - HINGE_BEHIND_JAW_CORNERS * es0
        note = "jaw hinge through the rami, level with the mouth, behind the jaw corners"
    else:
        depth = HINGE_ESTIMATE[2] * es0
        note = "jaw hinge estimated from the eyes (no ears or jaw corners labelled)"
    height = float(np.mean(mouth)) if mouth else HINGE_ESTIMATE[1] * es0
    ears = [face[i] for i in ("10.7", "10.8", "10.9", "10.10") if i in face]
    if len(ears) == 4:
        # Halfway up to the condyles (level with the ear canal): the axis the opening jaw turns
        # about sits between the condyles and the rami, as the condyles glide forward.
        height += HINGE_TOWARD_CONDYLES * (float(np.mean([e[1] for e in ears])) - height)
    hinge = _face_point(frame, [0.0, height, depth])
    # Table C-1 moves open_jaw's point down: the rate makes the chin's downward travel the
    # FAP's distance (its arc, mostly back as well as down, is longer).
    chin_face = frame.to_face(chin[None])[0]
    lever = float(chin_face[2] - depth)
    if not lever > 0.1 * es0:
        return None, "no jaw rotation: the chin is not in front of the jaw hinge"
    # The lower jaw: below the plane through the hinge axis and the mouth corners, fading over
    # JAW_BLEND across it (the cheeks stretch), never above the lip cut, not down the neck.
    mouth_ids = [builder.fdp_vertex(i) for i in ("8.3", "8.4", "2.4", "2.5") if i in fdp]
    mouth_point = builder.face_coords[mouth_ids].mean(axis=0) if mouth_ids else \
        frame.to_face(chin[None])[0] + np.array([0.0, 0.4 * es0, 0.0])
    tangent = np.array([mouth_point[1] - height, mouth_point[2] - depth])
    tangent /= max(np.linalg.norm(tangent), 1e-30)
    below = np.array([tangent[1], -tangent[0]])  # the plane's normal, pointing down-forward
    if below[0] > 0:
        below = -below
    rel = builder.face_coords[:, 1:] - np.array([height, depth])
    signed = rel @ below
    # A half on the plane, fading to 1 below it and 0 above it over JAW_BLEND each way: the
    # cheeks beside the mouth stretch between the jaws.
    w = smoothstep((signed + JAW_BLEND * es0) / (2.0 * JAW_BLEND * es0))
    # The jaw is in front of the condyles: its ramus reaches back from the hinge to them, before
    # the ears. Fading out at the hinge itself put the whole fade in one edge of a coarse neck
    # (MakeHuman's, under the chin), a still vertex beside moving ones.
    behind = HINGE_BEFORE_EARS * es0
    w *= smoothstep((rel[:, 1] + behind) / (behind + JAW_BLEND * es0))
    # Around the mouth: the lower lip turns, the upper stays, the corners stretch between.
    for barrier in builder.barriers:
        if barrier.name == "lips":
            w = jaw_around_mouth(builder, barrier, w)
    w *= head_w
    # A vertex no kept face uses (a hidden helper's: MakeHuman's hair strips hang from the crown
    # to the neck) is no part of the jaw: by its position alone, a strip's two edges took the
    # jaw's and the neck's weights, one end still beside the other.
    w[~builder.solver.referenced] = 0.0
    # Where the plane, the condyles' or the neck's fade fit within an edge or two (MakeHuman's
    # half-ES0 throat edges), a vertex was held still beside its moving neighbours.
    # Only within the fade: what turns fully with the jaw (the chin) or not at all stays so.
    w = np.where((w > 0.0) & (w < 1.0), builder.neighbour_average(w, JAW_SMOOTHING), w)
    # Teeth, gums and tongue: each tooth with the jaw or the skull, the gums split between.
    inside, inside_w = mouth_part_weights(builder, labels, int(labels[chin_id]), w)
    if len(inside):
        w[inside] = inside_w
        moved = np.unique(labels[inside[inside_w > 0.5]])
        note += (f"; {len(moved)} separate parts inside the mouth (bottom teeth, gums, tongue)"
                 " follow")
    ids = np.flatnonzero(w > 0)
    w = w[ids]
    w[ids == chin_id] = 1.0
    rate = _jaw_rate(chin_face - np.array([0.0, height, depth]), mns0)
    entry = _entry("2.1", "jaw", hinge, frame.axes[0], rate, ids, w)
    return entry, note


#: The eyelids: side -> (upper FAP, upper FDP, lower FAP, lower FDP, the two corners, barrier,
#: pupil). Table C-1: FAP 19/20 close the top lids (down), 21/22 the bottom lids (up), in IRISD.
LIDS = {
    "left": (19, "3.1", 21, "3.3", ("3.7", "3.11"), "left eyelids", "3.5"),
    "right": (20, "3.2", 22, "3.4", ("3.8", "3.12"), "right eyelids", "3.6"),
}
#: How far up (the top lid) or down (the bottom lid) from the lid margin the lid's motion fades
#: out, in ES0: closing, the top lid moves up to its crease (8-10 mm over 63), the skin above
#: stays; the bottom lid down to where it meets the cheek.
LID_REACH = {"upper": 0.2, "lower": 0.2}
#: Opened wider (FAP 19/20 < 0), the levator draws the top lid into the orbit and the skin fold
#: above its crease goes up with it, to below the brow: the fade reaches this far, in ES0.
LID_OPEN_REACH = 0.25
#: The lid margin travels together between its corners; past each corner its motion fades out
#: over this fraction of the eye's width (the skin beside the corner folds with the lid).
LID_CORNER_FADE = 0.15
#: Eyeball radius in ES0 where the mesh has no eyeball to measure (an adult's 12 mm over 63 mm).
EYEBALL_RADIUS_ESTIMATE = 0.19
#: Closing, the top lid draws its lining (the surface behind it that faces the eyeball, up into
#: the socket) down with it: the lining turns by this share of the lid's turn at the margin,
#: fading out over :data:`LID_LINING_REACH` (ES0) from the margin. Opened wider, it stays
#: (:func:`autofdp.rig.assemble.lids_open_wider` takes it back). Both artists' blinks (ICT's,
#: and MakeHuman's held-out one) move it so, neither artist's widened eye: docs/notes/motion.md.
LID_LINING_SHARE = 0.4
LID_LINING_REACH = 1.0


def lids_turn(builder: RegionBuilder, rig: Mapping, side: str) -> bool:
    """Whether one eye's lids can turn: its lid cut and its lid and corner points are there."""
    _, up_fdp, _, low_fdp, corners, name, _ = LIDS[side]
    return all(i in rig["fdp"] for i in (up_fdp, low_fdp, *corners)) and \
        any(b.name == name for b in builder.barriers)


def lid_weights(builder: RegionBuilder, rig: Mapping, side: str, which: str, reach: float,
                regions: Mapping | None = None) -> np.ndarray | None:
    """One lid's turn weights, ``(n,)`` float; None where the lid has no cut or points.

    1 along the lid's margin between the eye's corners, fading to the corners
    (:data:`LID_CORNER_FADE`) and away from the margin over ``reach`` (ES0, cosine), on the lid's
    own side of the eyelid cut only, and within the lid point's region when ``regions`` has it.

    Parameters
    ----------
    builder : RegionBuilder
        The mesh's builder (its eyelid barriers and geodesic solver).
    rig : dict
        The labelled rig.
    side : str
        ``"left"`` or ``"right"`` (:data:`LIDS`).
    which : str
        ``"upper"`` or ``"lower"``.
    reach : float
        How far from the margin the motion fades out, ES0.
    regions : mapping of str to Region, optional
        The regions (the lid point's keeps the weights to its barriers and guards).
    """
    if not lids_turn(builder, rig, side):
        return None
    _, up_fdp, _, low_fdp, corners, name, _ = LIDS[side]
    barrier = next(b for b in builder.barriers if b.name == name)
    point, factor = (up_fdp, barrier.upper_factor) if which == "upper" else \
        (low_fdp, barrier.lower_factor)
    # The lid's own margin: the cut line for the top lid, the lower contour for the bottom one
    # (on an open eye the two are the opening's height apart).
    edge = barrier.path if which == "upper" or len(barrier.lower_path) < 2 \
        else barrier.lower_path
    w = _margin_falloff(builder, edge, point, reach) * _between_corners(builder, corners) * factor
    if regions is not None and point in regions:
        # Within the lid point's own region: its barriers and guards say which skin is this
        # lid's where the traced contour and the opening disagree.
        inside = np.zeros(len(w), bool)
        inside[np.asarray(regions[point].vertices, np.int64)] = True
        w[~inside] = 0.0
    w[builder.fdp_vertex(point)] = 1.0
    return w


def lid_lining_weights(builder: RegionBuilder, rig: Mapping, side: str,
                       center: np.ndarray) -> np.ndarray | None:
    """The top lid's lining's share of the lid's turn, ``(n,)`` float; None without lid cut.

    :data:`LID_LINING_SHARE` times a cosine fade over :data:`LID_LINING_REACH` (ES0) from the
    lid's margin, times how squarely the surface faces the eyeball's centre (its unit normal
    against the direction to ``center``: 0 for skin facing out or sideways), between the eye's
    corners (:data:`LID_CORNER_FADE`) and on the top lid's side of the eyelid cut: whole where
    the barrier's race gives the top lid half or more, fading to 0 toward the bottom lid's
    lining, where deep in the socket the two meet. A mesh without a socket lining gets nothing.

    Parameters
    ----------
    builder : RegionBuilder
        The mesh's builder (eyelid barriers, geodesic solver, normals).
    rig : dict
        The labelled rig.
    side : str
        ``"left"`` or ``"right"`` (:data:`LIDS`).
    center : (3,) float
        The eyeball's centre the lid turns about, mesh coordinates.
    """
    if not lids_turn(builder, rig, side):
        return None
    _, up_fdp, _, _, corners, name, _ = LIDS[side]
    barrier = next(b for b in builder.barriers if b.name == name)
    fade = _margin_falloff(builder, barrier.path, up_fdp, LID_LINING_REACH)
    inward = np.asarray(center, float) - builder.vertices
    inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-30)
    facing = np.clip(np.einsum("ij,ij->i", builder.normals, inward), 0.0, 1.0)
    return LID_LINING_SHARE * fade * facing * _between_corners(builder, corners) * \
        smoothstep(2.0 * barrier.upper_factor)


def _between_corners(builder: RegionBuilder, corners: tuple[str, str]) -> np.ndarray:
    """``(n,)`` 1 between the eye's corner points along the face's x, fading past each over
    :data:`LID_CORNER_FADE` of the eye's width."""
    face = builder.face_coords
    xa, xb = sorted(face[builder.fdp_vertex(c), 0] for c in corners)
    t = (face[:, 0] - xa) / max(xb - xa, 1e-30)
    return smoothstep((t + LID_CORNER_FADE) / LID_CORNER_FADE) * \
        smoothstep((1.0 + LID_CORNER_FADE - t) / LID_CORNER_FADE)


def _margin_falloff(builder: RegionBuilder, edge: np.ndarray, point: str, reach: float
                 ) -> np.ndarray:
    """``(n,)`` a cosine fade from 1 on a lid's margin ``edge`` (vertex ids) to 0 at ``reach``
    ES0 from it, geodesic on the cut surface; 0 beyond and off the surface.

    The lid's own point counts as margin too: a traced contour can run inside a socket, away
    from the skin a shut lid shows (Lee Perry-Smith's scan).
    """
    reach = reach * builder.fapu["ES0"]
    sources = np.unique(np.concatenate([np.asarray(edge, np.int64),
                                        [builder.fdp_vertex(point), builder.skin_vertex(point)]]))
    margin = builder.cut_solver.distance(sources, max_distance=reach)
    return np.where(np.isfinite(margin),
                    falloff_weights(np.nan_to_num(margin, posinf=reach), reach, "cosine"), 0.0)


def top_lid_weights(builder: RegionBuilder, rig: Mapping, side: str, center: np.ndarray,
                    regions: Mapping | None = None) -> np.ndarray | None:
    """The closing top lid's turn weights, ``(n,)`` float: :func:`lid_weights` with
    :data:`LID_REACH` and the lining behind the lid (:func:`lid_lining_weights`), the larger
    of the two; None where the lid cannot turn."""
    w = lid_weights(builder, rig, side, "upper", LID_REACH["upper"], regions)
    if w is None:
        return None
    return np.maximum(w, lid_lining_weights(builder, rig, side, center))


def lid_rotations(builder: RegionBuilder, rig: Mapping, eyeball_centers: Mapping[str, np.ndarray],
                  regions: Mapping | None = None) -> tuple[dict, list[str]]:
    """FAPs 19-22 as the lids turning about the eyeball's centre; ``(entries, notes)``.

    A lid slides over the eye: its margin travels from corner to corner as one, along the
    ball. Each lid FAP turns the lid about the face's x axis through the eyeball's centre (an
    estimate behind the pupil where the mesh has no eyeball) by an angle proportional to the
    value, set so that 1024 brings the lid's FDP to the other lid's height (IRISD0 is the
    opening: Table C-1's full closure). The weights are :func:`lid_weights`' with
    :data:`LID_REACH`, the top lid's with its lining (:func:`top_lid_weights`; a top lid opened
    wider reaches further up and leaves its lining: its tables' second interval,
    :func:`autofdp.rig.assemble.lids_open_wider`). Lashes and films that ride on a lid follow it
    (:func:`autofdp.rig.assemble.carry_attached_parts`).
    """
    fdp = rig["fdp"]
    frame, es0, irisd0 = builder.frame, builder.fapu["ES0"], builder.fapu["IRISD0"]
    face = builder.face_coords
    out: dict = {}
    notes = []
    for side, (up_fap, up_fdp, low_fap, low_fdp, _, _, pupil) in LIDS.items():
        if not lids_turn(builder, rig, side):
            notes.append(f"{side} lids: FaceDefTables (no lid cut or lid points to turn about)")
            continue
        if pupil in eyeball_centers:
            center = np.asarray(eyeball_centers[pupil], float)
        else:
            eye = builder.vertices[builder.fdp_vertex(pupil)] if pupil in fdp else \
                0.5 * (builder.vertices[builder.fdp_vertex(up_fdp)]
                       + builder.vertices[builder.fdp_vertex(low_fdp)])
            center = eye - EYEBALL_RADIUS_ESTIMATE * es0 * frame.axes[2]
        c_face = frame.to_face(center[None])[0]
        for fap, point, which in ((up_fap, up_fdp, "upper"), (low_fap, low_fdp, "lower")):
            w = top_lid_weights(builder, rig, side, center, regions) if which == "upper" \
                else lid_weights(builder, rig, side, which, LID_REACH[which], regions)
            own = builder.fdp_vertex(point)
            ids = np.flatnonzero(w > 1e-6)
            y, z = face[own, 1] - c_face[1], face[own, 2] - c_face[2]
            rho, phi = np.hypot(y, z), np.arctan2(y, z)
            target = y - irisd0 if which == "upper" else y + irisd0
            angle = phi - np.arcsin(np.clip(target / max(rho, 1e-30), -1.0, 1.0))
            # The rig stores a positive rate: the bottom lid turns the other way about -x.
            axis = frame.axes[0] if angle >= 0 else -frame.axes[0]
            out[str(fap)] = _entry(point, "lid", center, axis, abs(angle) / 1024.0, ids, w[ids])
        notes.append(f"{side} lids turn about the "
                     + ("eyeball's centre" if pupil in eyeball_centers else
                        f"estimated eyeball centre ({EYEBALL_RADIUS_ESTIMATE} ES0 behind)"))
    return out, notes


def build_rotations(vertices: np.ndarray, faces: np.ndarray, rig: Mapping, regions: Mapping, *,
                    jaw: str = DEFAULT_JAW, builder: RegionBuilder | None = None) -> dict:
    """Rotation entries of the eyeballs, the head and (``jaw="rotation"``) the jaw.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates, file order.
    faces : (m, 3) int
        Triangles.
    rig : dict
        The labelled rig.
    regions : mapping of str to Region
        The regions: the lids keep to their points' regions (barriers and guards).
    jaw : str
        ``"rotation"`` or ``"translation"`` (no FAP 3 entry: it is a FaceDefTable).
    builder : RegionBuilder, optional
        Reuse its solver and barriers.

    Returns
    -------
    dict
        ``{"23": {"center", "axis", "radians_per_unit", "vertices", "weights", "fdp", "kind"},
        ..., "notes": {"eyeballs": str, "head": str, "jaw": str}}`` with numpy arrays
        (:func:`autofdp.rig.assemble.rotations_entry` makes them JSON-ready).
    """
    if jaw not in JAW_MODES:
        raise ValueError(f"jaw must be one of {JAW_MODES}, got {jaw!r}")
    if builder is None:
        builder = RegionBuilder(vertices, faces, rig)
    frame = builder.frame
    es0 = builder.fapu["ES0"]
    v = builder.vertices
    labels = components(builder)
    out: dict = {}
    notes: dict[str, str] = {}
    fdp = rig["fdp"]

    found = []
    discs = []
    centers: dict[str, np.ndarray] = {}
    for pupil_id, faps in (("3.5", (23, 25)), ("3.6", (24, 26))):
        if pupil_id not in fdp:
            notes[f"eyeball {pupil_id}"] = f"no eyeballs: pupil {pupil_id} is not labelled"
            continue
        result = find_eyeball(v, labels, v[builder.fdp_vertex(pupil_id)], frame, es0)
        if isinstance(result, str):
            disc = find_iris_disc(v, labels, builder.fdp_vertex(pupil_id), frame, es0)
            if disc is None:
                notes[f"eyeball {pupil_id}"] = f"no eyeballs: {result}"
                continue
            result = disc
            discs.append(pupil_id)
        center, ids = result
        found.append(pupil_id)
        if pupil_id not in discs:  # the lids make the same estimate and say so
            centers[pupil_id] = center
        for fap in faps:
            out[str(fap)] = _entry(pupil_id, "eyeball", center, table_axis(fap, frame), AU, ids,
                                   np.ones(len(ids)))
    notes["eyeballs"] = (f"eyeballs found behind {', '.join(found)}"
                         + (f" (iris discs at {', '.join(discs)}, turning about the centre "
                            f"estimated {EYEBALL_RADIUS_ESTIMATE} ES0 behind)" if discs else "")
                         if len(found) == 2 else
                         "no eyeballs: " + "; ".join(n for k, n in notes.items()
                                                      if k.startswith("eyeball ")))
    for key in [k for k in notes if k.startswith("eyeball ")]:
        if len(found) == 2:
            del notes[key]

    lid_entries, lid_notes = lid_rotations(builder, rig, centers, regions)
    out.update(lid_entries)
    notes["lids"] = "; ".join(lid_notes)

    if "7.1" in fdp:
        pivot = v[builder.fdp_vertex("7.1")]
        notes["head"] = "head pivot at 7.1"
    else:
        pivot = _face_point(frame, np.array(HEAD_PIVOT_ESTIMATE) * es0)
        notes["head"] = ("head pivot 7.1 not labelled: estimated "
                         f"{HEAD_PIVOT_ESTIMATE[1]} ES0 below and {-HEAD_PIVOT_ESTIMATE[2]} ES0 "
                         "behind the pupils' midpoint")
    chin = v[builder.fdp_vertex("2.1")] if "2.1" in fdp else \
        _face_point(frame, [0.0, -1.9 * es0, 0.0])
    head_w = head_weights(v, frame, pivot, chin, es0)
    ids = np.flatnonzero(head_w > 0)
    for fap in (48, 49, 50):
        out[str(fap)] = _entry("7.1", "head", pivot, table_axis(fap, frame), AU, ids, head_w[ids])

    if jaw == "rotation":
        entry, note = jaw_rotation(builder, rig, labels, head_w)
        notes["jaw"] = note
        if entry is not None:
            out["3"] = entry
    else:
        notes["jaw"] = "FAP 3 is the paper's translation of the chin region (a FaceDefTable)"
    out["notes"] = notes
    return out
