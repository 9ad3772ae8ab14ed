"""The lips of a face the detector did not see, traced on the geometry between the corners.

When a head is labelled from five hints and the face template (:mod:`autofdp.label.template`),
the template's lips are a human mouth warped onto the corners: on a snout (the corpus's goat)
they bunch under its tip, far from the slit. :func:`trace_lip_line` finds the slit itself: a
curve from one mouth corner over the midline to the other, each of its samples moved to where
a probe across the mouth (rays along the surface's inward normal, side by side across the
curve) finds the surface deepest below its own upper hull: the mouth's opening, or the groove
of a closed mouth. The same probe gives each sample's inner lip edges (where the depth falls to
half) and its outer ones (where it has faded out, or the lip sticks out most).
:func:`lip_fdps` names the MPEG-4 lip points on the traced line.

Working frame of the labeller (+Y up the face, +Z out of it, the plane of symmetry x =
``midline_x``), lengths in the frame's units; ``es`` is the eye separation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autofdp.render.raycast import SurfaceCaster

#: Samples along each half of the line (corner to midline).
HALF_SAMPLES = 8

#: The probe across the mouth: half its width (ES0) and its rays' count. 0.2 ES0 covers a
#: snout's lips (the goat's open corner is 0.1 ES0 tall) and a human's (the upper lip 0.15 ES0)
#: without reaching the nose's tip from the slit.
PROBE_HALF_WIDTH, PROBE_RAYS = 0.1, 41

#: A probe whose deepest point is less than this below the hull (ES0) found no slit: its
#: sample stays where it was.
MIN_SLIT_DEPTH = 0.004

#: The outer lip edge is at most this far (ES0) beyond the inner one.
MAX_LIP_HEIGHT = 0.12

#: Moves of the whole line (probe, move, mirror, smooth).
ITERATIONS = 4


@dataclass(frozen=True)
class LipLine:
    """A traced mouth, ``(k, 3)`` each, right corner to left (k = 2 * HALF_SAMPLES + 1).

    Attributes
    ----------
    centre : the slit's middle (the line itself).
    inner_upper, inner_lower : the lips' inner edges above and below it.
    outer_upper, outer_lower : the lips' outer edges.
    depth : (k,) float
        How deep each sample's slit is below its hull (ES0); 0 where none was found.
    """

    centre: np.ndarray
    inner_upper: np.ndarray
    inner_lower: np.ndarray
    outer_upper: np.ndarray
    outer_lower: np.ndarray
    depth: np.ndarray


def upper_hull_gap(s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """How far each point ``(s[k], h[k])`` (s increasing) lies below the upper convex hull of
    them all, ``(k,)`` (0 on the hull)."""
    hull: list[int] = []
    for k in range(len(s)):  # Andrew's monotone chain, upper part (a few dozen points)
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            if (s[b] - s[a]) * (h[k] - h[a]) - (h[b] - h[a]) * (s[k] - s[a]) >= 0:
                hull.pop()
            else:
                break
        hull.append(k)
    return np.interp(s, s[hull], h[hull]) - h


@dataclass(frozen=True)
class Probe:
    """One probe's reading: positions along ``across`` (frame units) of the slit's middle, the
    inner and outer lip edges above (+) and below (-) it, and the slit's depth (ES0)."""

    centre: float
    inner: tuple[float, float]
    outer: tuple[float, float]
    depth: float


def read_probe(s: np.ndarray, gap: np.ndarray, es: float) -> Probe | None:
    """The slit in one probe: ``s (k,)`` positions across the mouth (increasing, 0 = the
    sample), ``gap (k,)`` depths below the hull (frame units). None when it is too shallow.

    The middle is the deepest point, favouring those near the sample (the depth times
    ``1 - |s| / (2 w)``); the inner edges are where the depth falls below half of it, the
    outer ones where it falls below a tenth (the lips' bulges), at most
    :data:`MAX_LIP_HEIGHT` beyond.
    """
    width = float(np.max(np.abs(s)))
    k = int(np.argmax(gap * (1.0 - np.abs(s) / (2.0 * width))))
    deepest = float(gap[k])
    if deepest < MIN_SLIT_DEPTH * es:
        return None

    def edge(step: int, level: float, start: int) -> int:
        j = start
        while 0 <= j + step < len(s) and gap[j + step] >= level * deepest:
            j += step
        return j

    up_in, low_in = edge(1, 0.5, k), edge(-1, 0.5, k)
    up_out, low_out = edge(1, 0.1, up_in), edge(-1, 0.1, low_in)
    cap = MAX_LIP_HEIGHT * es
    return Probe(float(s[k]), (float(s[up_in]), float(s[low_in])),
                 (min(float(s[up_out]), s[up_in] + cap), max(float(s[low_out]), s[low_in] - cap)),
                 deepest / es)


def _smooth(values: np.ndarray) -> np.ndarray:
    """Values along a line ``(k, ...)`` averaged with their neighbours' (1-2-1)."""
    padded = np.concatenate([values[:1], values, values[-1:]])
    return 0.25 * (padded[:-2] + 2.0 * padded[1:-1] + padded[2:])


def sweep_directions(right: np.ndarray, forward: np.ndarray, count: int) -> np.ndarray:
    """``count`` unit directions ``(count, 3)`` in the mouth's plane from ``right`` (toward
    the right corner) round ``forward`` to ``-right``, evenly by angle."""
    angle = np.linspace(0.0, np.pi, count)[:, None]
    return np.cos(angle) * right + np.sin(angle) * forward


def column_starts(right_corner: np.ndarray, left_corner: np.ndarray, front: np.ndarray,
                  count: int, es: float) -> np.ndarray:
    """Starts ``(count, 3)`` of rays along ``-front`` (unit ``(3,)``), three eye distances
    ``es`` in front of the segment from ``right_corner`` to ``left_corner`` (``(3,)`` each),
    at the fractions ``(1 - cos a) / 2`` of it for ``count`` angles ``a`` evenly from 0 to pi
    (closer together by the corners, where the slit turns back, as the sweep's are)."""
    fraction = 0.5 * (1.0 - np.cos(np.linspace(0.0, np.pi, count)))[:, None]
    return right_corner + fraction * (left_corner - right_corner) + front * (3.0 * es)


def probe(caster: SurfaceCaster, starts: np.ndarray, directions: np.ndarray,
          across: np.ndarray, offsets: np.ndarray, es: float) -> tuple[list[Probe | None],
                                                                      np.ndarray]:
    """Probe across the mouth along each direction ``(k, 3)``: rays from ``starts (k, 3)``
    outside the mouth, moved ``offsets (k,)`` along ``across`` (up the face) plus the probe's
    spread. Returns the probes (positions relative to each offset) and the rays' depths
    ``(k, r)`` from their starts."""
    s = np.linspace(-PROBE_HALF_WIDTH, PROBE_HALF_WIDTH, PROBE_RAYS) * es
    origins = starts[:, None] + across * (offsets[:, None, None] + s[None, :, None])
    rays = np.repeat(-directions[:, None], PROBE_RAYS, axis=1)
    hits = caster.cast(origins.reshape(-1, 3), np.ascontiguousarray(rays.reshape(-1, 3)))
    depth = np.where(hits.hit, hits.distance, np.inf).reshape(len(directions), PROBE_RAYS)
    # A ray that meets nothing went through an opening: deeper than the deepest seen.
    finite = np.isfinite(depth)
    deepest = np.where(finite, depth, -np.inf).max(axis=1, initial=0.0)
    depth = np.where(finite, depth, deepest[:, None] + 0.1 * es)
    return [read_probe(s, upper_hull_gap(s, -d), es) for d in depth], depth


def _cast_at(caster: SurfaceCaster, starts: np.ndarray, directions: np.ndarray,
             across: np.ndarray, offsets: np.ndarray, es: float) -> np.ndarray:
    """Where the rays from ``starts (k, 3)`` moved ``offsets (k,)`` along ``across`` meet
    the surface ``(k, 3)`` (a ray that meets nothing: its point three eye distances ``es``
    in, by the mouth)."""
    origins = starts + np.outer(offsets, across)
    hits = caster.cast(origins, np.ascontiguousarray(-directions))
    return np.where(hits.hit[:, None], hits.point, origins - directions * (3.0 * es))


def trace_lip_line(caster: SurfaceCaster, right_corner: np.ndarray, left_corner: np.ndarray,
                   middle: np.ndarray, es: float, front: np.ndarray | None = None) -> LipLine:
    """The mouth's slit from ``right_corner`` round the front to ``left_corner``, all
    ``(3,)``; ``middle`` is a first guess at its midline point (on the surface).

    The mouth's plane holds the two corners and the middle; rays from outside toward the
    corners' midpoint sweep it (:func:`sweep_directions`), and each ray's height across the
    plane is moved to its probe's slit middle (the moves smoothed along the line and made
    symmetric), :data:`ITERATIONS` times; the last probes give the lips' edges, and the line
    runs half way between the inner ones. The corners stay where they are given.

    With ``front (3,)`` (unit, the way the face looks) the rays are not a sweep but parallel
    columns along ``-front``, spaced across the mouth from corner to corner as the sweep's
    angles are (:func:`column_starts`): a gape set back under a snout's cheeks, which rays
    from the side meet before the slit, seen from in front.
    """
    right_corner, left_corner = np.asarray(right_corner, float), np.asarray(left_corner, float)
    centre = 0.5 * (right_corner + left_corner)
    right = right_corner - centre
    right /= max(float(np.linalg.norm(right)), 1e-300)
    forward = np.asarray(middle, float) - centre
    forward -= (forward @ right) * right
    forward /= max(float(np.linalg.norm(forward)), 1e-300)
    across = np.cross(right, forward)
    across *= 1.0 if across[1] >= 0 else -1.0
    count = 2 * HALF_SAMPLES + 1
    if front is None:
        directions = sweep_directions(right, forward, count)
        starts = centre + directions * (3.0 * es)
    else:
        directions = np.repeat(np.asarray(front, float)[None], count, axis=0)
        starts = column_starts(right_corner, left_corner, directions[0], count, es)
        across = np.cross(right, directions[0])  # up the face, square to the columns
        across /= max(float(np.linalg.norm(across)), 1e-300)
        across *= 1.0 if across[1] >= 0 else -1.0
    offsets = np.zeros(count)
    for _ in range(ITERATIONS):
        probes, _ = probe(caster, starts, directions, across, offsets, es)
        shift = np.array([0.0 if p is None else p.centre for p in probes])
        offsets += _smooth(0.5 * (shift + shift[::-1]))  # a symmetric mouth
        offsets[[0, -1]] = 0.0
    probes, _ = probe(caster, starts, directions, across, offsets, es)
    found = np.array([p is not None for p in probes])
    depth = np.array([0.0 if p is None else p.depth for p in probes])

    def edge(pick) -> np.ndarray:
        values = np.array([0.0 if p is None else pick(p) for p in probes])
        values = 0.5 * (values + values[::-1])
        points = _cast_at(caster, starts, directions, across, offsets + values, es)
        points[0], points[-1] = right_corner, left_corner
        return points

    # Seen from in front, a gape's lips are edges over the dark mouth: the inner edge's ray
    # (the last as deep as half the slit) goes in past the lip; the next one out meets it.
    step = 0.0 if front is None else 2.0 * PROBE_HALF_WIDTH * es / (PROBE_RAYS - 1)
    edges = {name: edge(pick) for name, pick in (
        ("iu", lambda p: p.inner[0] + step), ("il", lambda p: p.inner[1] - step),
        ("ou", lambda p: max(p.outer[0], p.inner[0] + step)),
        ("ol", lambda p: min(p.outer[1], p.inner[1] - step)))}
    line = 0.5 * (edges["iu"] + edges["il"])
    outline = _cast_at(caster, starts, directions, across, offsets, es)[~found]
    for name in edges:  # where no slit was found, the lips meet on the sweep's outline
        edges[name][~found] = outline
    line[~found] = edges["iu"][~found]
    return LipLine(line, edges["iu"], edges["il"], edges["ou"], edges["ol"], depth)


def _at(curve: np.ndarray, fraction: float) -> np.ndarray:
    """The point a ``fraction`` of the way along the polyline ``curve (k, 3)`` by length."""
    step = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    where = np.concatenate([[0.0], np.cumsum(step)])
    target = fraction * where[-1]
    return np.array([np.interp(target, where, curve[:, c]) for c in range(3)])


#: Where along each half (corner 0 -> middle 1, by length) the lip points sit: the inner
#: corners just inside the outer ones, the midpoints half way, the Cupid's bow peaks at 0.75
#: (the bundled face's landmarks 37/267 are 0.74-0.78 of the way from its corners).
INNER_CORNER_AT, MIDPOINT_AT, BOW_AT = 0.08, 0.5, 0.75


def lip_fdps(line: LipLine) -> dict[str, np.ndarray]:
    """The MPEG-4 lip points ``{fdp: (3,)}`` on a traced line (corners excluded: 8.3/8.4 are
    the line's ends, kept by the caller)."""
    n = len(line.centre)
    half = n // 2
    right = slice(0, half + 1)
    left = slice(n - 1, half - 1, -1)  # left corner to the middle
    out: dict[str, np.ndarray] = {
        "8.1": line.outer_upper[half], "8.2": line.outer_lower[half],
        "2.2": line.inner_upper[half], "2.3": line.inner_lower[half],
    }
    for half_slice, ids in (
            (right, {"2.5": "c", "2.7": "iu", "2.9": "il", "8.6": "ou", "8.8": "ol",
                          "8.9": "bow"}),
            (left, {"2.4": "c", "2.6": "iu", "2.8": "il", "8.5": "ou", "8.7": "ol",
                         "8.10": "bow"})):
        curves = {"c": line.centre[half_slice], "iu": line.inner_upper[half_slice],
                  "il": line.inner_lower[half_slice], "ou": line.outer_upper[half_slice],
                  "ol": line.outer_lower[half_slice]}
        for fdp, key in ids.items():
            if key == "c":
                out[fdp] = _at(curves["c"], INNER_CORNER_AT)
            elif key == "bow":
                out[fdp] = _at(curves["ou"], BOW_AT)
            else:
                out[fdp] = _at(curves[key], MIDPOINT_AT)
    return out


#: The lower lip's columns under an overhanging upper lip: how far down (ES0) they reach
#: below the upper lip, and the height between their rays (ES0). The Wuson bison's lower
#: jaw's front ends 0.26 ES0 below its muzzle's lower edge.
JAW_REACH, JAW_STEP = 0.6, 0.02

#: The jaw's front: the hits within this many ES0 of its frontmost one (the bison's jaw front
#: leans forward 0.08 ES0 from its top edge to its frontmost point).
JAW_FRONT_DEPTH = 0.1

#: The lower lip's points under an overhanging upper lip, each with the upper lip's point
#: whose height its column starts from: (inner lower, outer lower, upper).
JAW_COLUMNS = (("2.3", "8.2", "2.2"), ("2.8", "8.7", "2.6"), ("2.9", "8.8", "2.7"))


def first_break(depths: np.ndarray, step_back: float) -> int | None:
    """Index of the first ray of a profile ``depths (k,)`` (out of the face, top to bottom,
    -inf where a ray missed) that lies more than ``step_back`` behind the ray above it (the
    rays left one surface for another behind it, or met nothing); None without one."""
    z = np.asarray(depths, float)
    with np.errstate(invalid="ignore"):
        breaks = np.flatnonzero(np.nan_to_num(z[:-1] - z[1:], nan=0.0) > step_back)
    return int(breaks[0]) + 1 if len(breaks) else None


def jaw_front(depths: np.ndarray, step_back: float) -> tuple[int, int] | None:
    """The lower jaw's front in a profile seen from in front, going down from the upper lip.

    Parameters
    ----------
    depths : (k,) float
        Depth (out of the face) of the first hit of each ray, top to bottom, in ES0; -inf
        where a ray missed.
    step_back : float
        A step back between successive rays larger than this (ES0) is a break: the rays
        leave the upper lip for what lies behind it.

    Returns
    -------
    (int, int) or None
        Indices of the top and the bottom ray of the jaw's front below the first break: the
        rays within :data:`JAW_FRONT_DEPTH` of the frontmost hit after it, contiguous with
        it; None without a break or a hit after it.
    """
    z = np.asarray(depths, float)
    start = first_break(z, step_back)
    if start is None or not np.isfinite(z[start:]).any():
        return None
    below = np.where(np.isfinite(z[start:]), z[start:], -np.inf)
    frontmost = int(np.argmax(below))
    on_front = below >= below[frontmost] - JAW_FRONT_DEPTH
    top, bottom = frontmost, frontmost
    while top > 0 and on_front[top - 1]:
        top -= 1
    while bottom + 1 < len(below) and on_front[bottom + 1]:
        bottom += 1
    return start + top, start + bottom


def lower_lip_on_jaw(caster: SurfaceCaster, points: dict[str, np.ndarray], front: np.ndarray,
                     up: np.ndarray, es: float, step_back: float) -> dict[str, np.ndarray]:
    """The lower lip's points put on the lower jaw's front where the upper lip overhangs it.

    Each of :data:`JAW_COLUMNS` is a column of rays along ``-front``, at its lower lip
    point's place across the face, from its upper lip point's height down
    :data:`JAW_REACH` ES0 every :data:`JAW_STEP`: past the step back where they leave the
    upper lip, the inner lower point goes on the top of the jaw's front, the outer one on its
    bottom (:func:`jaw_front`). A column without such a jaw keeps its points.

    Parameters
    ----------
    caster : SurfaceCaster
        The surface, working frame.
    points : dict of FDP id to (3,) float
        The traced lip points (:func:`lip_fdps`), working frame.
    front, up : (3,) float
        Unit directions: the way the face looks and up the face, square to it.
    es : float
        The eye separation, frame units.
    step_back : float
        A break in a column (ES0).

    Returns
    -------
    dict of FDP id to (3,) float
        ``points`` with the columns' lower lip points moved (a new dict).
    """
    out = dict(points)
    drops = np.arange(0.0, JAW_REACH, JAW_STEP) * es
    for inner, outer, upper in JAW_COLUMNS:
        if not {inner, outer, upper} <= set(points):
            continue
        top = points[outer] + up * float((points[upper] - points[outer]) @ up)
        origins = top + 3.0 * es * front - drops[:, None] * up
        hits = caster.cast(origins, np.tile(-front, (len(drops), 1)))
        depths = np.where(hits.hit, (3.0 * es - hits.distance) / es, -np.inf)
        found = jaw_front(depths, step_back)
        if found is not None:
            out[inner], out[outer] = hits.point[found[0]], hits.point[found[1]]
    return out

