"""Where the lips meet: the lip slit of separate lips, the lip valley of joined ones.

On a mesh whose lips are separate surfaces, :func:`lip_contact` finds where they touch (the
slit) and :func:`lip_contact_points` puts the inner-lip points 2.2-2.9 on its front edge; on
lips joined by triangles, :func:`joined_lip_corners` puts the inner corners at the deepest
points of the lip valley. Face frame (x = the face's left, y up, z forward), lengths in ES0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from autofdp.fapu import FaceFrame
from autofdp.label.fdp_map import FdpEstimate
from autofdp.label.scene import LabelScene
from autofdp.render.raycast import SurfaceCaster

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


def lip_contact_points(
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


def joined_lip_corners(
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
