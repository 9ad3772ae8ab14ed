"""Feature points the face detector does not see: ears (10.x), skull (11.4-11.6), pivot (7.1).

They come from the mesh's shape in the face frame (x = face's left, y up, z forward, lengths in
ES0), with low confidence, and only where the mesh has the part: a face mask has no ears and no
back of the head, so those points are reported missing with the reason.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage

from autofdp.label.fdp_map import FdpEstimate
from autofdp.label.selfcheck import SKULL_REACH_LIMIT

#: The ear points, the face's left then right.
EAR_IDS = tuple(f"10.{k}" for k in range(1, 11))

#: Confidence of points placed by these geometric rules (a reviewer should check them).
GEOMETRY_CONFIDENCE = 0.35


#: Spacing of the grid of rays cast at the side of the head to find an ear, in ES0.
EAR_GRID = 0.02

#: How far behind the outer eye corners (ES0) the ear search reaches forward; for a bump
#: beside a broad neck (:func:`ear_bump`), how far it reaches forward (the Wuson bison's small
#: ears reach to 0.5 ES0 behind its eyes in its face frame, tilted along its snout).
EAR_FRONT, EAR_BUMP_FRONT = 0.6, 0.3

#: How deep (ES0) below its top a bump beside a broad neck is taken as the ear at most.
EAR_BUMP_DEPTH = 0.5

#: Cast ``(origins (n, 3), direction (3,)) -> (points (n, 3), nan where missed; on_rim (n,))``,
#: all in the face frame; ``on_rim`` marks hits on a triangle at an open border of the mesh.
Cast = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


#: Depth (ES0) of the ear's outermost part that :func:`_ear_points` cuts (its deepest cut).
EAR_DEPTH = 0.16


def _part_around(out: np.ndarray, seed: tuple[int, int], depth: float) -> np.ndarray:
    """``(ny, nz) bool``: the cells of the side-view grid ``out`` (how far out sideways the
    head is; -inf where no ear can be) connected to ``seed`` that reach within ``depth``
    of it (8-neighbours)."""
    labels, _ = ndimage.label(out >= out[seed] - depth, structure=np.ones((3, 3), bool))
    return labels == labels[seed]


def _reaches_body(part: np.ndarray) -> bool:
    """A part of the grid (rows up the head, columns forward) that touches the grid's lower
    or back edge: something that goes on below or behind where an ear can be (a neck, a
    body), not an ear."""
    return bool(part[0, :].any() or part[:, 0].any())


def ear_bump(out: np.ndarray, depth: float = EAR_DEPTH) -> np.ndarray | None:
    """The ear's outermost part in the side-view grid ``out`` (``(ny, nz)``, rows up the
    head, columns forward; how far out sideways the head reaches, -inf where no ear can be;
    ``depth`` in the same units): the outermost part within ``depth`` of its top, or, when
    that part reaches the grid's lower or back edge (a neck or shoulders broader than the
    ears, going on below or behind the window), the outermost bump whose part reaches
    no edge of the grid nor anything farther out. ``(ny, nz) bool``, or None when there is
    no such bump."""
    top = np.unravel_index(int(np.argmax(out)), out.shape)
    part = _part_around(out, top, depth)
    if not _reaches_body(part):
        return part
    # Local tops, outermost first; a cell inside a part already turned away has a part
    # that contains it (a lower level), so it is turned away too.
    peaks = np.isfinite(out) & (out >= ndimage.maximum_filter(out, size=3))
    rejected = part.copy()
    for flat in np.argsort(-np.where(peaks, out, -np.inf), axis=None):
        seed = np.unravel_index(int(flat), out.shape)
        if not peaks[seed]:
            break
        if rejected[seed]:
            continue
        part = _part_around(out, seed, depth)
        # Inside the window on every side: a bump cut by its top or front edge is hair or a
        # cheek reaching on beyond it (Sydney's hair above its eyes), not an ear.
        inside = not (part[-1, :].any() or part[:, -1].any())
        if inside and not _reaches_body(part) and out[part].max() <= out[seed]:
            return part
        rejected |= part
    return None


def _ear_points(
    cast: Cast, side: float, fdp: dict[str, np.ndarray], es0: float
) -> dict[str, np.ndarray] | str:
    """Ear points on one side (``side`` = +1 for the face's left) or the reason there are none.

    The ear is the part of the head that sticks out sideways between the brow and the nose
    base, behind the eyes. Rays on a regular grid (:data:`EAR_GRID`) come in from that side;
    the ear is where they stop within 0.12 ES0 of the outermost hit (of the outermost bump
    when a broad neck or shoulders reach farther out: :func:`ear_bump`). A grid, not the mesh's
    vertices, so that neither the mesh's density (a decimated copy) nor which vertex is
    extreme (a flat stretch, under the slightest turn) moves the points; extremes are the
    mean of the hits within one grid step of them.
    """
    eye_y = fdp["3.5"][1] if "3.5" in fdp else 0.0
    nose_y = fdp["9.15"][1] if "9.15" in fdp else eye_y - 0.75 * es0
    eye_z = fdp["3.7"][2] if "3.7" in fdp else 0.0
    ys = np.arange(nose_y - 0.6 * es0, eye_y + 0.5 * es0, EAR_GRID * es0)
    zs = np.arange(eye_z - 2.6 * es0, eye_z - EAR_BUMP_FRONT * es0, EAR_GRID * es0)
    # The first columns are the search's own (up to EAR_FRONT behind the eyes); the rest, up
    # to EAR_BUMP_FRONT, only for a bump beside a broad neck (a small ear close behind them).
    own = len(np.arange(eye_z - 2.6 * es0, eye_z - EAR_FRONT * es0, EAR_GRID * es0))
    yy, zz = np.meshgrid(ys, zs, indexing="ij")
    origins = np.stack([np.full(yy.size, 4.0 * side * es0), yy.ravel(), zz.ravel()], axis=1)
    hits, on_rim = cast(origins, np.array([-side, 0.0, 0.0]))
    found = np.isfinite(hits).all(axis=1) & (side * np.nan_to_num(hits[:, 0]) > 0.9 * es0)
    in_own = (np.arange(yy.size) % len(zs)) < own
    if (found & in_own).sum() < 10:
        return "mesh has no ears (no surface beside and behind the eyes)"
    # How far out the head is at each ray of the grid, mesh units (rows up, columns forward).
    out = np.where(found, side * np.nan_to_num(hits[:, 0]), -np.inf).reshape(yy.shape)
    plain = not _reaches_body(_part_around(out[:, :own], np.unravel_index(
        int(np.argmax(out[:, :own])), (len(ys), own)), EAR_DEPTH * es0))
    if plain:
        # The outermost part is a bump: every hit within each cut's depth of the outermost.
        top = out[:, :own].max()

        def cut(depth: float) -> np.ndarray:
            """Indices of the ear's hits: within ``depth`` (ES0) of its top."""
            return np.flatnonzero(found & in_own & (out.ravel() > top - depth * es0))

        cuts = (0.08, 0.1, 0.12, 0.14, 0.16)
    else:
        bump = ear_bump(out, EAR_DEPTH * es0)
        if bump is None:
            return "mesh has no ears (nothing sticks out of the side of the head)"
        seed = np.unravel_index(int(np.argmax(np.where(bump, out, -np.inf))), out.shape)
        # The whole bump, down to where it meets the head (or EAR_BUMP_DEPTH).
        depth = EAR_DEPTH
        while depth < EAR_BUMP_DEPTH:
            part = _part_around(out, seed, (depth + EAR_GRID) * es0)
            if (_reaches_body(part) or part[-1, :].any() or part[:, -1].any()
                    or out[part].max() > out[seed]):
                break
            depth += EAR_GRID

        def cut(depth: float) -> np.ndarray:
            """Indices of the ear's hits: the bump's part within ``depth`` (ES0) of its top."""
            return np.flatnonzero(_part_around(out, seed, depth * es0).ravel())

        cuts = tuple(depth * np.linspace(0.5, 1.0, 5))
    outer = cut(cuts[2])
    p = hits[outer]
    # A face mask's open border can reach beside and behind the eyes too; an ear is surface.
    if on_rim[outer].mean() > 0.3:
        return "mesh has no ears (its surface ends at an open border beside the face)"
    if plain and p[:, 1].max() - p[:, 1].min() < 0.3 * es0:
        return "mesh has no ears (the side of the head is flat)"
    step = 1.5 * EAR_GRID * es0

    def extreme(points: np.ndarray, axis: int, sign: float) -> np.ndarray:
        value = sign * points[:, axis]
        return points[value > value.max() - step].mean(axis=0)

    def ear(depth: float) -> np.ndarray:
        """(top, back, bottom, lower, upper) of the part within ``depth`` of the outermost."""
        p = hits[cut(depth)]
        top, bottom, back = extreme(p, 1, 1.0), extreme(p, 1, -1.0), extreme(p, 2, -1.0)
        # Contact points: where the ear's front edge meets the head, at the top and the
        # bottom of its height: the most forward part of the ear in its upper and its lower
        # third. (The least lateral vertex at those heights jumped onto the cheek between a
        # mesh and its rotated copy.)
        height = top[1] - bottom[1]
        upper = extreme(p[p[:, 1] > top[1] - height / 3], 2, 1.0)
        lower = extreme(p[p[:, 1] < bottom[1] + height / 3], 2, 1.0)
        return np.stack([top, back, bottom, lower, upper])

    # Where the ear's outline is cut moves as the outermost hit moves: averaged over cuts
    # 0.08-0.16 ES0 deep, the points move smoothly.
    top, back, bottom, lower, upper = np.mean([ear(d) for d in cuts], axis=0)
    if side > 0:
        return {"10.1": top, "10.3": back, "10.5": bottom, "10.7": lower, "10.9": upper}
    return {"10.2": top, "10.4": back, "10.6": bottom, "10.8": lower, "10.10": upper}


def _beyond_head(point: np.ndarray, fdp: str, pupils: np.ndarray, es0: float) -> bool:
    """A skull point farther from the pupils' middle than the self-check allows (a whole
    body's back, not the head's: :data:`~autofdp.label.selfcheck.SKULL_REACH_LIMIT`)."""
    return bool(np.linalg.norm(point - pupils) > SKULL_REACH_LIMIT[fdp] * es0)


def _skull_on_head(cast: Cast, top: np.ndarray, back: np.ndarray, pupils: np.ndarray,
                   found: dict[str, FdpEstimate], missing: dict[str, str], v: np.ndarray,
                   es0: float) -> tuple[np.ndarray, np.ndarray]:
    """The top 11.4 and back 11.6 of the head (``(1, 3)`` each, face frame; nan where there is
    none, with the reason in ``missing``) where the rays down the middle of the head and
    forward at eye level met a whole body beyond the head (the Wuson bison: its back's hump,
    its body's back end). The head's back then joins the body: 11.6 is missing. Its top is
    straight above the ears (the crown above the ear canals) where the ears were found."""
    if _beyond_head(back[0], "11.6", pupils, es0):
        back = np.full((1, 3), np.nan)
        missing["11.6"] = "the back of the head joins a body (no back of the skull to see)"
    if _beyond_head(top[0], "11.4", pupils, es0):
        ears = [found[i].point for i in EAR_IDS if i in found]
        top = np.full((1, 3), np.nan)
        if ears:
            z = float(np.mean([p[2] for p in ears]))
            top, _ = cast(np.array([[0.0, v[:, 1].max() + es0, z]]), np.array([0.0, -1.0, 0.0]))
        if not np.isfinite(top).all() or _beyond_head(top[0], "11.4", pupils, es0):
            top = np.full((1, 3), np.nan)
            missing["11.4"] = "the top of the head is not found above the ears (a whole body)"
    return top, back


def head_points(
    face_vertices: np.ndarray,
    rim: np.ndarray,
    fdp: dict[str, np.ndarray],
    es0: float,
    cast: Cast,
) -> tuple[dict[str, FdpEstimate], dict[str, str]]:
    """Ears, skull and head pivot from the geometry.

    Parameters
    ----------
    face_vertices : (n, 3) float
        Vertices used by faces, in the face frame.
    rim : (n,) bool
        The vertices on an open border of the mesh (boundary loops).
    fdp : dict
        Points already labelled, face frame.
    es0 : float
        Eye separation.
    cast : callable
        Ray caster in the face frame (:data:`Cast`).

    Returns
    -------
    found : dict of FDP id to FdpEstimate (face frame)
    missing : dict of FDP id to reason
    """
    v = face_vertices
    pupils = 0.5 * (fdp["3.5"] + fdp["3.6"]) if {"3.5", "3.6"} <= set(fdp) else None
    found: dict[str, FdpEstimate] = {}
    missing: dict[str, str] = {}
    for side in (1.0, -1.0):
        ears = _ear_points(cast, side, fdp, es0)
        ids = ["10.1", "10.3", "10.5", "10.7", "10.9"] if side > 0 else [
            "10.2", "10.4", "10.6", "10.8", "10.10"]
        if isinstance(ears, str):
            missing.update({i: ears for i in ids})
        else:
            for i, p in ears.items():
                found[i] = FdpEstimate(p, GEOMETRY_CONFIDENCE, "geometry")

    midline = np.abs(v[:, 0]) < 0.08 * es0
    eye_z = fdp["3.7"][2] if "3.7" in fdp else 0.0
    behind = v[:, 2] < eye_z - 1.2 * es0
    has_skull = (midline & behind & (v[:, 1] > 0)).sum() >= 3
    top_index = np.flatnonzero(midline)[np.argmax(v[midline, 1])] if midline.any() else -1
    if has_skull and not rim[top_index]:
        # The crown is flat and the back of the head nearly upright, so their extreme vertices
        # slide about with the slightest turn of the frame: take the surface where a ray meets
        # them instead, straight down the middle of the head and straight forward at eye level.
        # The middle of the head (the midline above the nose), not of a whole body's midline.
        head = midline & (v[:, 1] > -0.6 * es0)
        middle_z = 0.5 * (v[head, 2].max() + v[head, 2].min())
        top, _ = cast(np.array([[0.0, v[:, 1].max() + es0, middle_z]]), np.array([0.0, -1.0, 0.0]))
        back, _ = cast(np.array([[0.0, 0.0, v[:, 2].min() - es0]]), np.array([0.0, 0.0, 1.0]))
        if pupils is not None:
            top, back = _skull_on_head(cast, top, back, pupils, found, missing, v, es0)
        for skull_id, point in (("11.4", top[0]), ("11.6", back[0])):
            if np.isfinite(point).all():
                found[skull_id] = FdpEstimate(point, GEOMETRY_CONFIDENCE, "geometry")
    else:
        missing["11.4"] = missing["11.6"] = "mesh has no back of the head (a face mask)"
    missing["11.5"] = "hair thickness needs a separate hair surface; none is labelled"

    # 7.1, top of the spine: inside the neck, below the ear lobes, about a third of the head's
    # depth in front of its back. Without ears or skull, use typical adult proportions
    # (the pivot ~1.3 ES0 behind the outer eye corners and ~1.5 ES0 below the eyes).
    lobes = [found[i].point for i in ("10.5", "10.6") if i in found]
    if lobes:
        y = float(np.mean([p[1] for p in lobes])) - 0.3 * es0
        z = float(np.mean([p[2] for p in lobes])) - 0.1 * es0
        how = "estimated inside the neck below the ear lobes"
    else:
        y = (fdp["3.5"][1] if "3.5" in fdp else 0.0) - 1.5 * es0
        z = eye_z - 1.3 * es0
        how = "estimated from typical head proportions (no ears on the mesh)"
    found["7.1"] = FdpEstimate(
        np.array([0.0, y, z]), GEOMETRY_CONFIDENCE, "estimated", note=how, interior=True
    )
    return found, missing
