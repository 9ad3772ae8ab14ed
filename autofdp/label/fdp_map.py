"""From face-mesh landmarks to MPEG-4 feature points, sharpened on the geometry.

``autofdp/data/fdp_landmarks.csv`` says which MediaPipe landmarks give each feature point. The
detector is trained on photographs; where the mesh's shape is sharper than it, the geometry wins:

* eye and mouth corners: the ends of the eyelid and lip openings (boundary loops of the mesh);
* eyelid and inner-lip midpoints: the opening's edge above/below the landmark;
* the nose tip: the most protruding point near the landmark;
* the chin: where the midline profile turns from the viewer (the frontal silhouette).

Meshes with closed openings (lips joined by triangles, eyes triangulated over) keep the
landmark. All work is in the face frame (x = face's left, y up, z forward) so that nothing
depends on the file's orientation or units; lengths are in units of ES0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from autofdp.render.raycast import SurfaceCaster
from autofdp.resources import read_table

logger = logging.getLogger(__name__)


@dataclass
class FdpEstimate:
    """One feature point being labelled.

    Attributes
    ----------
    point : (3,) float
        Surface point in the working (canonical) frame.
    confidence : float
        0-1.
    method : str
        How it was found, e.g. ``"landmark"``, ``"landmark+eye_corner"``, ``"estimated"``.
    note : str
        Anything a reviewer should know ("eyes closed: ...").
    interior : bool
        The point is inside the head (7.1), not on the surface.
    vertex : int, optional
        The vertex the point must own, when the nearest one may be on the wrong side of a
        slit (a lower-lip point where the lips touch).
    """

    point: np.ndarray
    confidence: float
    method: str
    note: str = ""
    interior: bool = False
    vertex: int | None = None


@dataclass(frozen=True)
class LandmarkRule:
    """One row of ``fdp_landmarks.csv``."""

    fdp: str
    landmarks: tuple[int, ...]
    refine: str


def landmark_rules() -> list[LandmarkRule]:
    """The landmark-to-FDP table."""
    return [
        LandmarkRule(row["fdp"], tuple(int(i) for i in row["landmarks"].split()), row["refine"])
        for row in read_table("fdp_landmarks.csv")
    ]


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of boundary edges (edges used by exactly one triangle).

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    loops : list of (k,) int64
        Vertex ids in order around each loop. Non-manifold junctions end a loop early.
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.reshape(-1)] == 1]
    if len(boundary) == 0:
        return []
    successor: dict[int, int] = {}
    for a, b in boundary.tolist():
        successor.setdefault(int(a), int(b))
    loops: list[np.ndarray] = []
    seen: set[int] = set()
    for start in successor:
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = successor[start]
        while v != start and v in successor and v not in seen:
            loop.append(v)
            seen.add(v)
            v = successor[v]
        if len(loop) >= 3:
            loops.append(np.asarray(loop, np.int64))
    return loops


@dataclass
class Openings:
    """Boundary loops that are the eyelid and lip openings, in face-frame coordinates."""

    left_eye: np.ndarray | None = None
    right_eye: np.ndarray | None = None
    mouth: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def find_openings(
    face_vertices: np.ndarray,
    loops: list[np.ndarray],
    fdp: dict[str, np.ndarray],
    es0: float,
    skin_distance: list[float] | None = None,
) -> Openings:
    """Pick the boundary loops that are the eye and mouth openings.

    A loop is an opening of a feature when its two extreme points along x match the feature's
    corners from the landmarks within 0.25 ES0, and its height is small (a slit, not the
    whole face's border). Of several such loops (ICT has the lid margin of an eye-blend strip,
    an eye-occlusion film and eyelashes around each eye) the one nearest the skin wins, then
    the best match: by the match alone, the strip's and the film's loops, 0.016 ES0 apart,
    took turns from one labelling of a moved copy to the next.

    Parameters
    ----------
    face_vertices : (n, 3) float
        Vertices in the face frame.
    loops : list of (k,) int
        :func:`boundary_loops`.
    fdp : dict
        Landmark-based FDP points in the face frame (needs the eye and lip corners).
    es0 : float
        Eye separation, for tolerances.
    skin_distance : list of float, optional
        Per loop, the mean distance of its vertices from the skin (the face's own surface).
    """
    openings = Openings()
    targets = {
        "left_eye": ("3.11", "3.7"),
        "right_eye": ("3.12", "3.8"),
        "mouth": ("2.5", "2.4"),
    }
    for name, (a, b) in targets.items():
        if a not in fdp or b not in fdp:
            continue
        best, best_key = None, (np.inf, 0.25 * es0)
        corner_a, corner_b = fdp[a], fdp[b]
        width = abs(corner_b[0] - corner_a[0])
        for k, loop in enumerate(loops):
            p = face_vertices[loop]
            lo, hi = p[np.argmin(p[:, 0])], p[np.argmax(p[:, 0])]
            height = p[:, 1].max() - p[:, 1].min()
            if height > 0.8 * width or len(loop) > 4000:
                continue
            err = max(np.linalg.norm(lo - corner_a), np.linalg.norm(hi - corner_b))
            if err >= 0.25 * es0:
                continue
            key = (skin_distance[k] if skin_distance is not None else 0.0, err)
            if key < best_key:
                best, best_key = loop, key
        setattr(openings, name, best)
        if best is None:
            openings.notes.append(f"no {name.replace('_', ' ')} opening in the mesh")
    return openings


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


#: The front edge of the lip slit: where the lips come within this gap (ES0; 1.3 mm on a
#: 63 mm eye separation). It puts 2.2/2.3 within 0.8/0.2 % of ES0 of ICT's iBUG 62/66; with
#: 0.04 (the gap that finds the slit at all) the edge sat 3 % in front of them.
SLIT_FRONT_GAP = 0.02


@dataclass
class LipSlit:
    """Where separate lips touch (face frame), from :func:`lip_contact`.

    Attributes
    ----------
    upper : (k,) int
        Upper-lip vertices on the front of the slit.
    lower_point : (k, 3) float
        The facing point of each on the lower lip's surface.
    lower : (k,) int
        The lower-lip vertex nearest each of those.
    face_vertices : (n, 3) float
        The mesh's vertices in the face frame.
    upper_faces : (m, 3) int
        The upper lip's triangles.
    lower_caster : SurfaceCaster
        Closest points on the lower lip's triangles.
    lower_vertices : (l,) int
        The lower lip's vertices.
    touch : float
        Gap (mesh units) within which the lips count as touching at the slit's front edge.
    """

    upper: np.ndarray
    lower_point: np.ndarray
    lower: np.ndarray
    face_vertices: np.ndarray
    upper_faces: np.ndarray
    lower_caster: SurfaceCaster
    lower_vertices: np.ndarray
    touch: float

    def front_at(self, x: float) -> tuple[np.ndarray, np.ndarray, int] | None:
        """The slit's front edge in the plane ``x``: (upper point, lower point, lower vertex).

        The plane cuts the upper lip's surface; the cut is sampled finely, and the front edge
        is its front-most sample within touching distance of the lower lip's surface. Samples
        of the surface, not its vertices, so a coarser copy of the mesh finds the same edge
        (its front-most touching vertex lay 4-5 % of ES0 farther back). None when the plane
        misses the slit.
        """
        v = self.face_vertices[self.upper_faces]  # (f, 3, 3)
        d = v[:, :, 0] - x
        a, b = v, np.roll(v, -1, axis=1)  # the triangles' edges (0-1, 1-2, 2-0)
        da, db = d, np.roll(d, -1, axis=1)
        crosses = da * db < 0  # (f, 3)
        two = crosses.sum(axis=1) == 2
        if not two.any():
            return None
        t = np.where(crosses, da / np.where(crosses, da - db, 1.0), 0.0)
        point = a + t[..., None] * (b - a)  # (f, 3, 3): the crossing on each edge
        order = np.argsort(~crosses[two], axis=1, kind="stable")[:, :2]
        ends = np.take_along_axis(point[two], order[..., None], axis=1)  # (s, 2, 3)
        u = np.linspace(0.0, 1.0, 9)[None, :, None]
        samples = (ends[:, :1] + u * (ends[:, 1:] - ends[:, :1])).reshape(-1, 3)
        lower, _, _ = self.lower_caster.closest(samples)
        touching = np.linalg.norm(lower - samples, axis=1) < self.touch
        if not touching.any():
            return None
        k = np.flatnonzero(touching)[np.argmax(samples[touching, 2])]
        _, j = cKDTree(self.face_vertices[self.lower_vertices]).query(lower[k])
        return samples[k], lower[k], int(self.lower_vertices[j])


def lip_contact(
    face_vertices: np.ndarray,
    faces: np.ndarray,
    upper_seed: int,
    lower_seed: int,
    es0: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the upper and lower lips touch, on a mesh whose lips are separate surfaces.

    Each mesh vertex near the mouth goes to the lip whose seed (a vertex on the outer upper or
    lower lip) is nearer along the surface. Contact points are upper-lip vertices within
    0.04 ES0 of the lower lip's surface: the two sides of the lip slit. Meshes whose lips are
    joined by triangles at the front have no slit.

    Returns
    -------
    LipSlit or None
        None when the lips are joined.
    """
    import scipy.sparse
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    length = np.linalg.norm(face_vertices[edges[:, 0]] - face_vertices[edges[:, 1]], axis=1)
    n = len(face_vertices)
    graph = scipy.sparse.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    d = dijkstra(graph, directed=False, indices=[upper_seed, lower_seed], limit=0.8 * es0)
    upper = np.isfinite(d[0]) & (d[0] < d[1])
    lower = np.isfinite(d[1]) & (d[1] < d[0])
    if upper.sum() < 3 or lower.sum() < 3:
        return None
    # Joined lips: some edge runs from one lip to the other at the front of the mouth (deep
    # inside a modelled mouth socket the two regions also meet, which does not count).
    # The lips always meet at the corners, so only the middle of the mouth counts. Measured
    # below the outer lower lip: joined lips (MediaPipe's face, the photo fixture) meet
    # within 0.04 ES0 of its depth; in ICT's mouth socket, half-decimated, the regions meet
    # 0.22-0.29 ES0 behind it.
    crossing = upper[edges[:, 0]] & lower[edges[:, 1]]
    ends = face_vertices[edges[crossing, 0]]
    front_z = min(face_vertices[upper_seed, 2], face_vertices[lower_seed, 2]) - 0.12 * es0
    middle = np.abs(ends[:, 0] - face_vertices[upper_seed, 0]) < 0.25 * es0
    if ((ends[:, 2] > front_z) & middle).any():
        return None
    # The gap from each upper-lip vertex to the lower lip's surface (not to its nearest
    # vertex, which on a coarser copy of the mesh lies farther off for the same contact).
    up_idx, low_idx = np.flatnonzero(upper), np.flatnonzero(lower)
    low_faces = faces[lower[faces].all(axis=1)]
    if len(low_faces) == 0:
        return None
    lower_caster = SurfaceCaster(face_vertices, low_faces)
    surface, _, _ = lower_caster.closest(face_vertices[up_idx])
    gap = np.linalg.norm(surface - face_vertices[up_idx], axis=1)
    touching = gap < 0.04 * es0
    # ... and far from it along the surface: across a slit the way round is by the corner;
    # beyond the corners, where the two regions simply meet on the skin, it is the gap.
    around = dijkstra(graph, directed=False, indices=low_idx, min_only=True, limit=0.3 * es0)
    touching &= around[up_idx] > 1.5 * gap + 0.01 * es0
    if touching.sum() < 3:
        return None
    u_idx = up_idx[touching]
    low = surface[touching]
    _, nearest = cKDTree(face_vertices[low_idx]).query(low)
    # Keep the front of the slit: the lips' contact seen from the front, not the mouth's
    # inside. Column by column (0.02 ES0 wide): toward the corners the slit runs back by
    # 0.15 ES0, so a cut behind the middle's front edge cut the corners off at a varying place.
    z = face_vertices[u_idx, 2]
    column = np.floor(face_vertices[u_idx, 0] / (0.02 * es0)).astype(np.int64)
    column -= column.min()
    front_z = np.full(column.max() + 1, -np.inf)
    np.maximum.at(front_z, column, z)
    front = z > front_z[column] - 0.1 * es0
    upper_faces = faces[upper[faces].all(axis=1)]
    return LipSlit(u_idx[front], low[front], low_idx[nearest[front]], face_vertices,
                   upper_faces, lower_caster, low_idx, SLIT_FRONT_GAP * es0)


def refine_deepest_near(
    face_vertices: np.ndarray, point: np.ndarray, radius: float
) -> np.ndarray:
    """The deepest vertex (smallest z) within ``radius`` of ``point`` across the face (x, y).

    Where the lips are joined by triangles the lip line is a valley: its corners and its
    middle are the deepest points of the mouth near the landmarks.
    """
    near = np.linalg.norm(face_vertices[:, :2] - point[:2], axis=1) < radius
    near &= face_vertices[:, 2] > point[2] - 0.5 * radius * 4  # not the back of the head
    if not near.any():
        return point
    p = face_vertices[near]
    return p[np.argmin(p[:, 2])]
