"""The five hints from the shape alone, for a head the landmark detector does not see.

A stylized or animal head that the landmark model does not take for a face (Blender's Suzanne,
the corpus's goat) still shows a face's layout in its geometry: it is mirror symmetric, its
eyes are a symmetric pair of sockets (or eyeballs in rims) off the plane of symmetry, its mouth
is a slit or groove crossing that plane below them, and its nose is the point that sticks out
most along the way the face looks. :func:`geometric_hint_candidates` finds those and gives the
five hints of :mod:`autofdp.io.hints` (eye centres, nose tip, mouth corners), best first; the
labeller runs its hints path with them and keeps a labelling only when the self-check has no
doubt of it.

Everything here is a pure function over arrays (vertices, triangles, a per-vertex openness);
the surface queries it needs (rays, closest points) come in as a caster object
(:class:`autofdp.render.raycast.SurfaceCaster`).

1. :func:`symmetry_plane`: candidate planes through the centroid square to the principal axes
   and the file's axes, each refined by a mirrored-ICP (reflect the samples, match each to its
   nearest sample, re-fit the plane to the pairs) and kept by the smallest median mirror gap.
2. :func:`concave_clusters`: the vertices whose surroundings are most closed (an
   ambient-occlusion term: sockets, slits, nostrils), in connected clusters.
3. :func:`eye_pairs`, then the mouth: a cluster that crosses the plane (a slit), else
   :func:`pocket_pairs`, two clusters that mirror each other across it (a mouth open only at
   its corners: the goat's), its corners :func:`pocket_corners`.
4. :func:`hints_from_features`: the face frame from eyes and mouth, the nose tip the most
   protruding midline point, and the hints named by the face's own left and right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from autofdp.geometry.components import connected_parts


@dataclass(frozen=True)
class Plane:
    """A plane ``normal @ p == offset``; ``gap`` is the median mirror gap (bbox diagonals)."""

    normal: np.ndarray
    offset: float
    gap: float = np.inf

    def signed(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points (k, 3)`` to the plane, ``(k,)``."""
        return np.asarray(points, float) @ self.normal - self.offset

    def mirror(self, points: np.ndarray) -> np.ndarray:
        """``points (k, 3)`` reflected about the plane."""
        points = np.asarray(points, float)
        return points - 2.0 * self.signed(points)[:, None] * self.normal


def _even_subset(count: int, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` of ``count`` items, evenly spaced (deterministic)."""
    if count <= limit:
        return np.arange(count)
    return np.linspace(0, count - 1, limit).astype(np.int64)


def surface_samples(vertices: np.ndarray, faces: np.ndarray, limit: int = 6000) -> np.ndarray:
    """Points ``(k, 3)`` spread over the surface: the used vertices and triangle centroids.

    Centroids fill in where a low-poly mesh's vertices are sparse (Suzanne's 507), so the
    nearest sample to a mirror image is near the surface.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    points = np.vstack([vertices[np.unique(faces)], vertices[faces].mean(axis=1)])
    return points[_even_subset(len(points), limit)]


def refine_plane(samples: np.ndarray, plane: Plane, tree: cKDTree, iterations: int = 25
                 ) -> Plane:
    """A plane refined by mirrored ICP on ``samples (k, 3)`` (``tree`` over them).

    Each sample's mirror image is matched to its nearest sample; the pairs whose gap is within
    twice the median are kept; the normal becomes the mean of the pairs' differences (each
    along the normal on a symmetric shape, weighted by its length: pairs near the plane say
    little about its direction) and the offset the median of their midpoints' heights.
    """
    diagonal = float(np.linalg.norm(np.ptp(samples, axis=0)))
    normal, offset = plane.normal / np.linalg.norm(plane.normal), plane.offset
    for _ in range(iterations):
        current = Plane(normal, offset)
        gap, index = tree.query(current.mirror(samples))
        keep = gap <= 2.0 * np.median(gap) + 1e-12
        p, q = samples[keep], samples[index[keep]]
        diff = p - q
        sign = np.sign(diff @ normal)
        new_normal = (diff * sign[:, None]).sum(axis=0)
        length = float(np.linalg.norm(new_normal))
        if length <= 0:
            break
        new_normal /= length
        new_offset = float(np.median(0.5 * (p + q) @ new_normal))
        moved = np.linalg.norm(new_normal - normal) + abs(new_offset - offset) / diagonal
        normal, offset = new_normal, new_offset
        if moved < 1e-6:
            break
    gap, _ = tree.query(Plane(normal, offset).mirror(samples))
    return Plane(normal, offset, float(np.median(gap)) / diagonal)


def symmetry_plane(vertices: np.ndarray, faces: np.ndarray) -> Plane:
    """The head's plane of mirror symmetry.

    Candidates through the samples' centroid square to each principal axis and to each of the
    file's axes (heads are often modelled square to one), each refined by :func:`refine_plane`;
    the one with the smallest median mirror gap is returned.
    """
    samples = surface_samples(vertices, faces)
    tree = cKDTree(samples)
    centre = samples.mean(axis=0)
    _, _, principal = np.linalg.svd(samples - centre, full_matrices=False)
    best = None
    for normal in np.vstack([principal, np.eye(3)]):
        plane = refine_plane(samples, Plane(normal, float(normal @ centre)), tree)
        if best is None or plane.gap < best.gap:
            best = plane
    return best


# ----------------------------------------------------------------------------- features

#: Share of the vertices, the least open, that make up the concave clusters: Suzanne's eye
#: sockets, mouth slit and ears are in the lowest 15 % of its openness (both meshes, 507 and
#: 7,958 vertices), its cheeks and brow are not.
CONCAVE_SHARE = 0.15


@dataclass(frozen=True)
class Cluster:
    """A connected patch of the least open vertices.

    Attributes
    ----------
    vertices : (k,) int
        Its vertex ids.
    centroid : (3,) float
    darkness : float
        1 - the mean openness of its vertices (1 = fully closed).
    """

    vertices: np.ndarray
    centroid: np.ndarray
    darkness: float


def concave_clusters(vertices: np.ndarray, faces: np.ndarray, openness: np.ndarray,
                     share: float = CONCAVE_SHARE) -> list[Cluster]:
    """The connected clusters of the ``share`` least open used vertices (and not fully
    open), biggest first.

    ``openness (n,)`` in [0, 1] per vertex (1 = open: an ambient-occlusion term,
    :func:`autofdp.render.shading.ambient_occlusion`).
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    used = np.unique(faces)
    limit = np.quantile(openness[used], share)
    dark = np.zeros(len(vertices), bool)
    # Open vertices are never concave (on a convex head most are fully open: the quantile is 1).
    dark[used] = (openness[used] <= limit) & (openness[used] < 1.0)
    labels = connected_parts(faces, len(vertices), dark)
    ids = np.flatnonzero(dark)
    order = np.argsort(labels[ids], kind="stable")
    groups = np.split(ids[order], np.flatnonzero(np.diff(labels[ids][order])) + 1)
    clusters = [Cluster(g, vertices[g].mean(axis=0), float(1.0 - openness[g].mean()))
                for g in groups if len(g)]
    return sorted(clusters, key=lambda c: -len(c.vertices))


def eye_pairs(clusters: list[Cluster], plane: Plane, diagonal: float) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` of clusters that mirror each other off the plane, darkest first.

    Both centroids at least 3 % of the bounding-box diagonal off the plane, on opposite sides,
    and the one's mirror image within a quarter of their distance of the other's centroid.
    """
    if len(clusters) < 2:
        return []
    c = np.stack([k.centroid for k in clusters])
    side = plane.signed(c)
    gap = np.linalg.norm(plane.mirror(c)[:, None] - c[None], axis=-1)
    apart = np.linalg.norm(c[:, None] - c[None], axis=-1)
    ok = ((side[:, None] * side[None] < 0) & (np.abs(side)[:, None] > 0.03 * diagonal)
          & (np.abs(side)[None] > 0.03 * diagonal) & (gap < 0.25 * apart))
    i, j = np.nonzero(np.triu(ok))
    darkness = np.array([k.darkness for k in clusters])
    order = np.argsort(-(darkness[i] + darkness[j]), kind="stable")
    return [(int(i[k]), int(j[k])) for k in order]


def socket_centre(vertices: np.ndarray, clusters: list[Cluster], index: int, radius: float
                  ) -> np.ndarray:
    """The centre of the socket cluster ``index`` belongs to: the middle of the bounding box of
    every cluster within ``radius`` of its centroid (a socket's rim often splits into rings,
    with more vertices on one side than the other: the box's middle is the ring's)."""
    centre = clusters[index].centroid
    near = vertices[np.concatenate([k.vertices for k in clusters
                                    if np.linalg.norm(k.centroid - centre) < radius])]
    return 0.5 * (near.min(axis=0) + near.max(axis=0))


def mouth_corners(vertices: np.ndarray, cluster: Cluster, plane: Plane) -> np.ndarray:
    """The two ends ``(2, 3)`` of a mouth cluster crossing the plane, mirrored onto each other.

    On each side, the mean of the cluster's vertices farthest from the plane (within 85 % of
    the farthest: the slit's end, not its upper or lower rim alone); the two are then averaged
    with each other's mirror images (the corners of a symmetric head's mouth), the first on the
    plane's negative side.
    """
    p = vertices[cluster.vertices]
    side = plane.signed(p)
    negative = p[side <= 0.85 * side.min()].mean(axis=0)
    positive = p[side >= 0.85 * side.max()].mean(axis=0)
    negative = 0.5 * (negative + plane.mirror(positive[None])[0])
    return np.stack([negative, plane.mirror(negative[None])[0]])


#: A mouth's corner pocket is a patch, not a stray vertex: at least this many vertices (the
#: goat's two are 23 and 14; of the goat's other mirrored pairs, all but one have a side of
#: 1-2 vertices).
POCKET_MIN_VERTICES = 3

#: Two pockets mirror each other when one's mirrored vertices come within this many eye
#: distances of the other's: the sets overlap. Their centroids need not mirror: the occlusion
#: threshold cuts a symmetric pair unevenly (the goat's: 23 and 14 vertices, centroids 0.18
#: ES0 off each other's mirror images, the sets 0.036 apart; the nearest wrong pair the goat
#: has, a corner pocket against a dent by the nostril, 0.14).
POCKET_MIRROR_GAP = 0.1


def pocket_pairs(vertices: np.ndarray, clusters: list[Cluster], plane: Plane, es: float,
                 exclude: tuple[int, ...] = ()) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` (i on the plane's negative side) of clusters that mirror each other
    across the plane, each wholly on its side with :data:`POCKET_MIN_VERTICES` or more:
    the corners of a mouth open only at its ends (no cluster crosses the plane there).

    ``es`` is the eye distance (:data:`POCKET_MIRROR_GAP` is in it); ``exclude``: the eyes'.
    """
    side = [plane.signed(vertices[c.vertices]) for c in clusters]
    negative = [k for k, s in enumerate(side) if s.max() < 0 and k not in exclude
                and len(s) >= POCKET_MIN_VERTICES]
    positive = [k for k, s in enumerate(side) if s.min() > 0 and k not in exclude
                and len(s) >= POCKET_MIN_VERTICES]
    pairs = []
    for i in negative:
        mirrored = cKDTree(plane.mirror(vertices[clusters[i].vertices]))
        for j in positive:
            gap, _ = mirrored.query(vertices[clusters[j].vertices])
            if gap.min() < POCKET_MIRROR_GAP * es:
                pairs.append((i, j))
    return pairs


def pocket_corners(vertices: np.ndarray, pockets: tuple[Cluster, Cluster], plane: Plane,
                   layout: FaceLayout) -> np.ndarray:
    """The mouth corners ``(2, 3)`` of a pair of corner pockets, mirrored onto each other (the
    first on the plane's negative side).

    A corner pocket is the hollow where the lips part toward the mouth's end: the slit runs
    back along its bottom (the upper lip overhangs it) and ends at its back. Each corner is its
    pocket's vertex farthest down and back, along ``-(up + forward)`` of ``layout`` (the
    goat's: 0.08 and 0.09 ES0 from the corners picked by eye; the pockets' lowest vertices
    0.19, their centroids 0.15-0.16 above the corners); the two are then averaged with each
    other's mirror images.
    """
    toward = -(layout.up + layout.forward)
    ends = [vertices[c.vertices][np.argmax(vertices[c.vertices] @ toward)] for c in pockets]
    negative, positive = (ends[0], ends[1]) if plane.signed(ends[0][None])[0] < 0 else \
        (ends[1], ends[0])
    negative = 0.5 * (negative + plane.mirror(positive[None])[0])
    return np.stack([negative, plane.mirror(negative[None])[0]])


# ----------------------------------------------------------------------------- the hints

#: The hints' names (:data:`autofdp.io.hints.HINT_NAMES`), in their order.
HINT_ORDER = ("right_eye", "left_eye", "nose_tip", "right_mouth_corner", "left_mouth_corner")


#: The mouth's cluster must face the way the face looks: its mean normal's part along the
#: forward direction at least this. Suzanne's mouth hole 0.57-0.71 (the two meshes); the
#: goat's creases under its jaw -0.5 to -0.1. Its deeper crease at the neck faces 0.39 and is
#: turned away by the nose rule (:func:`geometric_hint_candidates`): taken for the mouth, it
#: gave a labelling with every point off its feature that the self-check, seeing a symmetric
#: face in order, did not doubt (exit 0): such gates must be here.
MOUTH_FACING = 0.2


#: Mouths tried per eye pair (the labeller's self-check decides between them).
MOUTHS_PER_PAIR = 2

#: A mouth is at most this many eye distances from the eyes' middle: the self-check's widest
#: proportions (ENS0/ES0 2.5 plus MNS0/ES0 0.9, :mod:`autofdp.label.selfcheck`) put it no
#: farther, so a crease beyond is not tried (a whole body's tail: the Wuson bison's 7.3 and
#: 9.6, tried first as the farthest and doubted, ENS0/ES0 5.5). Suzanne's and the goat's
#: mouths are 1.1-1.5 away.
MOUTH_REACH = 3.4

#: A snout's gape: a mouth behind the nose tip at most this many eye distances below it (the
#: tip along the face's up). An open mouth on a long snout runs back from the tip to its
#: corners, which are then farther from the tip than from the eyes (the Wuson bison's: 1.03
#: eye distances behind the tip, 0.29 below it, 1.18 times as far from it as from the eyes);
#: a crease under the jaw is far below the tip (the goat's neck: 1.10-1.38, which the rule
#: "nearer the nose than the eyes" alone keeps out, 1.31-1.35 as far).
GAPE_DROP = 0.5


@dataclass(frozen=True)
class FaceLayout:
    """Where a face looks and which way is up, from its eyes and mouth.

    ``up`` runs from the mouth corners' midpoint to the eyes' (in the plane of symmetry),
    ``forward`` is square to it in the plane, the way the eye sockets open; ``left`` =
    ``up x forward`` (the face's own left). All unit ``(3,)``.
    """

    up: np.ndarray
    forward: np.ndarray
    left: np.ndarray


def face_layout(plane: Plane, eyes: np.ndarray, mouth: np.ndarray, eye_normal: np.ndarray
                ) -> FaceLayout | None:
    """The layout of eyes ``(2, 3)`` and mouth corners ``(2, 3)`` on a plane's head.

    ``eye_normal (3,)``: the mean outward normal of the eye sockets; the face looks the way of
    its part in the plane. None when that part is too small to tell (a socket open only
    sideways: nothing says which way the face looks).
    """
    n = plane.normal
    up = eyes.mean(axis=0) - mouth.mean(axis=0)
    up -= (up @ n) * n
    length = float(np.linalg.norm(up))
    if length <= 0:
        return None
    up /= length
    forward = np.cross(n, up)
    facing = float(eye_normal @ forward)
    if abs(facing) < 0.2 * max(float(np.linalg.norm(eye_normal)), 1e-300):
        return None
    forward *= np.sign(facing)
    return FaceLayout(up, forward, np.cross(up, forward))


def nose_tip(vertices: np.ndarray, plane: Plane, layout: FaceLayout, eyes: np.ndarray,
             mouth: np.ndarray) -> np.ndarray | None:
    """The vertex ``(3,)`` that sticks out most along the face's forward direction, on the
    midline (within 0.1 eye distances of the plane) and between the mouth's height (less a
    fifth of the mouth-to-eyes height: a snout's tip may hang over its lips) and the eyes'.
    None when no vertex is there."""
    es = float(np.linalg.norm(eyes[1] - eyes[0]))
    low, high = mouth.mean(axis=0) @ layout.up, eyes.mean(axis=0) @ layout.up
    height = vertices @ layout.up
    near = ((np.abs(plane.signed(vertices)) < 0.1 * es) & (height >= low - 0.2 * (high - low))
            & (height <= high))
    if not near.any():
        return None
    candidates = vertices[near]
    return candidates[np.argmax(candidates @ layout.forward)]


def _in_front(caster, points: np.ndarray, forward: np.ndarray, es: float) -> np.ndarray:
    """``points (k, 3)`` moved onto the surface seen from in front (a ray along -forward from
    two eye distances out), or to the closest surface point when that ray meets the surface
    farther than half an eye distance away."""
    origins = points + forward * (2.0 * es)
    hits = caster.cast(origins, np.ascontiguousarray(np.broadcast_to(-forward, points.shape)))
    closest = caster.closest(points)[0]
    point = np.where(hits.hit[:, None], hits.point, closest)
    near = hits.hit & (np.linalg.norm(point - points, axis=1) < 0.5 * es)
    return np.where(near[:, None], point, closest)


@dataclass(frozen=True)
class ShapeHints:
    """Five hints the shape gives.

    Attributes
    ----------
    points : dict of str to (3,) float
        The hints by :data:`HINT_ORDER` name, mesh coordinates.
    mouth : str
        What the mouth was: ``"slit"`` (a cluster crossing the plane) or ``"pockets"`` (a
        mirrored pair of corner pockets: the labeller keeps such a labelling only when it
        traces a slit between them, :mod:`autofdp.label.lip_line`).
    """

    points: dict[str, np.ndarray]
    mouth: str


def _slit_mouths(vertices: np.ndarray, clusters: list[Cluster], plane: Plane,
                 order: np.ndarray, eyes_at: tuple[int, int]):
    """``(cluster id, corners (2, 3))`` of the clusters crossing the plane, in ``order``."""
    for k in order:
        if k in eyes_at:
            continue
        side = plane.signed(vertices[clusters[k].vertices])
        if side.min() < 0 < side.max():  # a mouth crosses the plane of symmetry
            yield k, mouth_corners(vertices, clusters[k], plane)


def shape_hint_sets(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                    openness: np.ndarray, caster, limit: int = 4) -> list[ShapeHints]:
    """Five-hint sets found from the shape, most likely first (at most ``limit``; empty when
    the shape shows no face layout).

    Per eye pair (:func:`eye_pairs`), the mouth is first a cluster crossing the plane, the
    farthest from the eyes first; where none passes the gates, a pair of corner pockets
    (:func:`pocket_pairs`), farthest first. The gates: at least 0.6 eye distances from the
    eyes; a slit's cluster faces the way the face looks (:data:`MOUTH_FACING`: not a crease
    under the jaw; a pocket's walls face sideways and down, the goat's 0.02 along it, so the
    pockets must show a slit between them instead, which the labeller traces); the nose tip in
    front of the eyes, and nearer the mouth than the eyes are.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        The surface's triangles.
    normals : (n, 3) float
        Outward unit vertex normals.
    openness : (n,) float
        Per-vertex openness in [0, 1] (:func:`autofdp.render.shading.ambient_occlusion`).
    caster : SurfaceCaster
        On ``vertices, faces`` (rays and closest points).
    """
    vertices = np.asarray(vertices, float)
    used = np.unique(faces)
    diagonal = float(np.linalg.norm(np.ptp(vertices[used], axis=0)))
    plane = symmetry_plane(vertices, faces)
    clusters = concave_clusters(vertices, faces, openness)
    found: list[ShapeHints] = []
    # An eye socket lies wholly on its side of the plane: a cluster reaching across it is a
    # crease over the skull or the brow (the goat's darkest, between its horns, pairs with a
    # socket behind its eye and gave the face a mouth on its eyes), not an eye.
    one_sided = [not (lambda s: s.min() < 0 < s.max())(plane.signed(vertices[c.vertices]))
                 for c in clusters]
    sockets = [(i, j) for i, j in eye_pairs(clusters, plane, diagonal)
               if one_sided[i] and one_sided[j]]
    pockets_taken: set[tuple[int, int]] = set()
    for i, j in sockets[:limit]:
        apart = float(np.linalg.norm(clusters[i].centroid - clusters[j].centroid))
        eyes = np.stack([socket_centre(vertices, clusters, k, 0.3 * apart) for k in (i, j)])
        eyes[0] = 0.5 * (eyes[0] + plane.mirror(eyes[1:])[0])  # a symmetric head's eyes
        eyes[1] = plane.mirror(eyes[:1])[0]
        es = float(np.linalg.norm(eyes[1] - eyes[0]))
        middle = eyes.mean(axis=0)
        eye_normal = normals[np.concatenate([clusters[i].vertices, clusters[j].vertices])
                             ].mean(axis=0)
        # The mouth farthest from the eyes first (the creases under a nose are nearer); the
        # gates below turn away what is not a mouth on the face.
        away = np.argsort([-np.linalg.norm(c.centroid - middle) for c in clusters],
                          kind="stable")
        mouths = 0
        for k, mouth in _slit_mouths(vertices, clusters, plane, away, (i, j)):
            if mouths >= MOUTHS_PER_PAIR:
                break
            points = _hints_for(vertices, normals, plane, caster, eyes, eye_normal, mouth,
                                clusters[k].centroid, clusters[k].vertices)
            if points is not None:
                mouths += _add(found, ShapeHints(points, "slit"), es)
        pockets = sorted(pocket_pairs(vertices, clusters, plane, es, (i, j)),
                         key=lambda ab: -np.linalg.norm(clusters[ab[0]].centroid
                                                        + clusters[ab[1]].centroid
                                                        - 2.0 * middle))
        for a, b in pockets if mouths == 0 else ():
            if mouths >= MOUTHS_PER_PAIR:
                break
            if (a, b) in pockets_taken:
                # A pair of pockets is a weaker sign than a slit: it gets the darkest eyes
                # that make a face with it, not every eye pair in turn (on the goat the later
                # ones ring its eyes, one on its brow, and the self-check does not doubt a
                # face whose eyes are on the brow).
                continue
            centres = np.stack([clusters[a].centroid, clusters[b].centroid])
            layout = face_layout(plane, eyes, centres, eye_normal)
            if layout is None:
                continue
            mouth = pocket_corners(vertices, (clusters[a], clusters[b]), plane, layout)
            points = _hints_for(vertices, normals, plane, caster, eyes, eye_normal, mouth,
                                centres.mean(axis=0), None)
            if points is not None:
                mouths += _add(found, ShapeHints(points, "pockets"), es)
                pockets_taken.add((a, b))
        if len(found) >= limit:
            break
    return found[:limit]


def _add(found: list[ShapeHints], hints: ShapeHints, es: float) -> int:
    """Append ``hints`` to ``found`` unless a set there is the same points (another eye pair
    in the same sockets); 1 either way (a mouth tried)."""
    points = np.stack(list(hints.points.values()))
    if not any(np.linalg.norm(np.stack(list(f.points.values())) - points, axis=1).max()
               < 0.1 * es for f in found):
        found.append(hints)
    return 1


def _snout_gape(tip: np.ndarray, lips: np.ndarray, layout: FaceLayout, es: float) -> bool:
    """Whether mouth corners whose middle is ``lips (3,)`` are those of a snout's gape: behind
    the nose tip ``tip (3,)`` and at most :data:`GAPE_DROP` eye distances ``es`` below it."""
    behind = float((tip - lips) @ layout.forward)
    drop = float((tip - lips) @ layout.up)
    return behind > 0 and drop <= GAPE_DROP * es


def _hints_for(vertices: np.ndarray, normals: np.ndarray, plane: Plane, caster,
               eyes: np.ndarray, eye_normal: np.ndarray, mouth: np.ndarray,
               centre: np.ndarray, facing_ids: np.ndarray | None
               ) -> dict[str, np.ndarray] | None:
    """The five hints of eyes ``(2, 3)`` and mouth corners ``(2, 3)``, or None where a gate
    turns the mouth away. ``centre (3,)``: the mouth's clusters' middle, at least 0.6 eye
    distances from the eyes'; ``facing_ids``: the vertices whose mean normal must face the
    way the face looks (:data:`MOUTH_FACING`; None: no such gate)."""
    es = float(np.linalg.norm(eyes[1] - eyes[0]))
    middle = eyes.mean(axis=0)
    lips = mouth.mean(axis=0)
    if np.linalg.norm(centre - middle) < 0.6 * es:
        return None  # the brow or the nose between or just below the eyes
    if np.linalg.norm(centre - middle) > MOUTH_REACH * es:
        return None  # too far for a face's mouth (a tail, a foot)
    layout = face_layout(plane, eyes, mouth, eye_normal)
    if layout is None:
        return None
    if facing_ids is not None and normals[facing_ids].mean(axis=0) @ layout.forward \
            < MOUTH_FACING:
        return None  # a crease under the jaw or behind it, not a mouth on the face
    tip = nose_tip(vertices, plane, layout, eyes, mouth)
    if tip is None or (tip - middle) @ layout.forward <= 0:
        return None  # the nose sticks out in front of the eyes
    if np.linalg.norm(tip - lips) >= np.linalg.norm(middle - lips) \
            and not _snout_gape(tip, lips, layout, es):
        return None  # the mouth is nearer the nose than the eyes (below it, or under a
        # snout's tip), or a snout's gape runs back from the tip to it; a crease far behind
        # and below the snout is not the mouth
    # On the plane (a flat nose's most protruding vertex may be beside it), then on the
    # surface seen from in front, like the eyes.
    on = _in_front(caster, np.vstack([eyes, plane.mirror(tip[None])[0] * 0.5 + tip * 0.5]),
                   layout.forward, es)
    tip = on[2]
    right, left = (on[0], on[1]) if on[0] @ layout.left < on[1] @ layout.left \
        else (on[1], on[0])
    m_right, m_left = (mouth[0], mouth[1]) if mouth[0] @ layout.left < \
        mouth[1] @ layout.left else (mouth[1], mouth[0])
    return dict(zip(HINT_ORDER, np.stack([right, left, tip, m_right, m_left]), strict=True))


def geometric_hint_candidates(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                              openness: np.ndarray, caster, limit: int = 4
                              ) -> list[dict[str, np.ndarray]]:
    """The points of :func:`shape_hint_sets` (``{name: (3,)}`` each), most likely first."""
    return [s.points for s in shape_hint_sets(vertices, faces, normals, openness, caster,
                                              limit)]
