"""Inside the mouth: the tongue points 6.1-6.4 from the mesh's geometry.

No view sees behind closed lips, so the tongue comes from the shape alone, in the face frame
(x = the face's left, y up, z forward; lengths in ES0). A tongue is a separate part of the mesh
(not the skin), lying behind the lips, that spans both sides of the midline, and whose top (the
dorsum: surface facing up) runs back along the midline for a good part of an ES0 and rises to
about the lips' height. On ICT it shares a part with the gums, which hug the teeth: the dorsum
is what faces up and keeps clear of the teeth. Lee Perry-Smith's mouth is lined by a left and
a right half-shell, neither of which spans the midline: no tongue.

The points (``../shared/reference/fdp_tongue.png``): 6.1 the tip, the front-most point of the
tongue near the midline, a short way along the surface from where its top ends; 6.2 the
middle of the tongue body, on the top 0.4 ES0 (about 25 mm, half the oral tongue) behind the
tip; 6.3/6.4 its left/right borders, where the top ends sideways from 6.2. Rays cast down onto
the top's own triangles place them, so they move smoothly with the mesh.

Checked against the makers' own labels: on ICT the four points lie in its "gums and tongue"
vertices, on MakeHuman in its ``helper-tongue`` group (``tests/test_label.py``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from autofdp.fapu import FaceFrame
from autofdp.geometry.components import connected_parts
from autofdp.geometry.geodesic import mesh_edges
from autofdp.label.fdp_map import FdpEstimate
from autofdp.label.scene import LabelScene
from autofdp.render.raycast import SurfaceCaster

#: A tongue's dorsum runs at least this far back along the midline (ES0).
MIN_DORSUM_LENGTH = 0.35
#: ... and spans at least this far to each side of the midline (ES0).
MIN_HALF_WIDTH = 0.12
#: Dorsum vertices keep at least this far from any tooth (ES0): nearer is the gum.
TOOTH_CLEARANCE = 0.06
#: The tip is within this far, along the surface, of the front end of the tongue's top (ES0).
TIP_REACH = 0.4
#: 6.2 lies this far behind the tip (ES0).
BODY_BEHIND_TIP = 0.4


def tongue_points(
    face_vertices: np.ndarray,
    faces: np.ndarray,
    labels: np.ndarray,
    normals: np.ndarray,
    skin: int,
    lips: dict[str, np.ndarray],
    es0: float,
) -> dict[str, np.ndarray] | str:
    """The tongue points, or the reason there are none.

    Parameters
    ----------
    face_vertices : (n, 3) float
        All vertices in the face frame.
    faces : (m, 3) int
        Triangles.
    labels : (n,) int
        Connected part of each vertex.
    normals : (n, 3) float
        Unit vertex normals in the face frame (outward).
    skin : int
        The face's own part.
    lips : dict
        Labelled lip points (face frame); needs 2.2 or 8.1 and the mouth corners 8.3/8.4.
    es0 : float

    Returns
    -------
    dict of FDP id to (3,) float (face frame), or str
    """
    needed = [i for i in ("8.1", "8.3", "8.4") if i not in lips]
    if needed:
        return f"tongue not searched: lip points {', '.join(needed)} are not labelled"
    v = face_vertices / es0
    line_y = np.mean([lips[i][1] for i in ("2.2", "2.3", "8.3", "8.4") if i in lips]) / es0
    front = lips["8.1"][2] / es0
    half = 0.6 * (lips["8.3"][0] - lips["8.4"][0]) / es0
    inside = ((np.abs(v[:, 0]) < half) & (v[:, 1] < line_y + 0.3) & (v[:, 1] > line_y - 0.6)
              & (v[:, 2] < front - 0.05) & (v[:, 2] > front - 1.4) & (labels != skin))
    if not inside.any():
        return "the mesh has no tongue (nothing but the face's own surface behind the lips)"
    up = inside & (normals[:, 1] > 0.3)
    best, best_height, best_part = None, -np.inf, -1
    for part in np.unique(labels[up]):
        mine = up & (labels == part)
        x = v[mine, 0]
        if x.max() < MIN_HALF_WIDTH or x.min() > -MIN_HALF_WIDTH:
            continue  # one side only: a half of a mouth lining, a row of teeth
        # Clear of the teeth: every other inner part counts as teeth here.
        others = inside & (labels != part)
        if others.any():
            gap, _ = cKDTree(v[others]).query(v[mine])
            clear = np.flatnonzero(mine)[gap > TOOTH_CLEARANCE]
        else:
            clear = np.flatnonzero(mine)
        # Of the part's upward-facing patches, the tongue's top is the highest that runs back
        # along the midline (below it, ICT's part also has the floor of the mouth).
        for patch in _patches(clear, faces, len(v)):
            midline = patch[np.abs(v[patch, 0]) < 0.05]
            if len(midline) < 3 or np.ptp(v[midline, 2]) < MIN_DORSUM_LENGTH:
                continue
            if np.ptp(v[patch, 0]) < 2 * MIN_HALF_WIDTH:
                continue
            height = float(np.median(v[midline, 1]))
            if height > line_y - 0.25 and height > best_height:
                best, best_height, best_part = patch, height, part
    if best is None:
        return ("no tongue found: nothing behind the lips faces up along the midline, clear "
                "of the teeth, on both sides")
    dorsum = v[best]
    profile = _top_profile(dorsum[np.abs(dorsum[:, 0]) < 0.05])
    # The top's own triangles: rays past its edges then meet nothing (with the whole part
    # they ran on over ICT's gums).
    in_top = np.zeros(len(v), bool)
    in_top[best] = True
    top_faces = faces[in_top[faces].all(axis=1)]
    if len(top_faces) < 3:
        return "no tongue found: the top of the tongue has too few triangles"
    top = SurfaceCaster(v, top_faces)
    points = _on_the_dorsum(top, profile)
    # The top ends where the tip curls down; the tip itself is the front-most point of the
    # tongue near the midline within a short way (along the surface, clear of the teeth) of
    # the top's front end: MakeHuman's tongue ends 0.28 ES0 in front of its top.
    part = inside & (labels == best_part)
    others = inside & (labels != best_part)
    if others.any():
        part[part] &= cKDTree(v[others]).query(v[part])[0] > TOOTH_CLEARANCE
    start = best[np.argmin(np.linalg.norm(v[best] - points["6.1"], axis=1))]
    reach = _within(start, part, faces, v, TIP_REACH)
    near_mid = reach[np.abs(v[reach, 0]) < 0.05]
    if len(near_mid):
        front = v[near_mid][v[near_mid, 2] > v[near_mid, 2].max() - 0.02].mean(axis=0)
        if front[2] > points["6.1"][2]:
            tip, _, _ = SurfaceCaster(v, faces[part[faces].all(axis=1)]).closest(front[None])
            points["6.1"] = tip[0]
    points.update(_body_and_borders(top, profile, points["6.1"]))
    if len(points) < 4:
        return "no tongue found: the top of the tongue has no middle behind its tip"
    return {fdp: p * es0 for fdp, p in points.items()}


def _within(start: int, allowed: np.ndarray, faces: np.ndarray, v: np.ndarray,
            limit: float) -> np.ndarray:
    """Vertices of ``allowed (n,) bool`` within ``limit`` of ``start`` along its edges."""
    from scipy.sparse.csgraph import dijkstra

    edges, _ = mesh_edges(faces, len(v))
    edges = edges[allowed[edges[:, 0]] & allowed[edges[:, 1]]]
    length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    graph = sp.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(len(v),) * 2)
    d = dijkstra(graph, directed=False, indices=start, limit=limit)
    return np.flatnonzero(np.isfinite(d))


def _down(caster: SurfaceCaster, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Heights (ES0) where rays cast straight down from ``(x, y, z)`` meet the part; nan: none."""
    origins = np.stack([x, y, z], axis=1)
    hits = caster.cast(origins, np.tile([0.0, -1.0, 0.0], (len(origins), 1)))
    return np.where(hits.hit, hits.point[:, 1], np.nan)


def _on_the_dorsum(caster: SurfaceCaster, profile: np.ndarray) -> dict:
    """The four points from rays cast down onto the tongue's top (face frame, ES0).

    The sampled profile says roughly where the top is; rays cast down from just above it on a
    fine grid find the surface itself, so the points move smoothly with the mesh (a vertex
    per point jumped by 4-5 % of ES0 between a mesh and its subdivided copy). "6.1" here is
    where, going forward along the midline, the top ends (the rays drop or meet nothing).
    """
    step = 0.005
    z = np.arange(profile[:, 2].min(), profile[:, 2].max() + 0.1, step)
    above = np.interp(z, profile[:, 2], profile[:, 1]) + 0.1
    y = _down(caster, np.zeros_like(z), above, z)
    on_top = np.isfinite(y) & (y > above - 0.2)
    end = int(np.argmin(np.abs(z - profile[np.argmax(profile[:, 1]), 2])))
    while end + 1 < len(z) and on_top[end + 1]:
        end += 1
    return {"6.1": np.array([0.0, y[end], z[end]])}


def _body_and_borders(caster: SurfaceCaster, profile: np.ndarray, tip: np.ndarray) -> dict:
    """6.2 on the top :data:`BODY_BEHIND_TIP` behind the tip; 6.3/6.4 where, going sideways
    from it, the top ends (face frame, ES0)."""
    step = 0.005
    body_z = max(tip[2] - BODY_BEHIND_TIP, profile[:, 2].min())
    body_y = _down(caster, np.zeros(1), np.interp([body_z], profile[:, 2], profile[:, 1]) + 0.1,
                   np.array([body_z]))[0]
    if not np.isfinite(body_y):
        return {}
    x = np.arange(0.0, 0.8, step)
    out = {"6.2": np.array([0.0, body_y, body_z])}
    for fdp, side in (("6.3", 1.0), ("6.4", -1.0)):
        h = _down(caster, side * x, np.full_like(x, body_y + 0.1), np.full_like(x, body_z))
        top = np.isfinite(h) & (h > body_y - 0.15)
        last = 0
        while last + 1 < len(x) and top[last + 1]:
            last += 1
        out[fdp] = np.array([side * x[last], h[last], body_z])
    return out


def _top_profile(midline: np.ndarray, step: float = 0.03, drop: float = 0.08) -> np.ndarray:
    """The tongue's top along the midline, back to front, ending at its tip: ``(k, 3)`` ES0.

    Per slice of depth, the highest point facing up; from the highest of them forward while
    the top does not drop by more than ``drop`` from one slice to the next: in front of the
    tip the highest surface is the floor of the mouth, well below.
    """
    bins = np.floor((midline[:, 2] - midline[:, 2].min()) / step).astype(np.int64)
    top = np.full(bins.max() + 1, -1)
    for k in np.argsort(midline[:, 1]):  # ascending: the highest point of a slice wins
        top[bins[k]] = k
    slices = [int(k) for k in top if k >= 0]
    ys = midline[slices, 1]
    i = int(np.argmax(ys))
    out = list(range(i + 1))
    while i + 1 < len(slices) and ys[i + 1] > ys[i] - drop:
        i += 1
        out.append(i)
    return midline[[slices[j] for j in out]]


def _patches(ids: np.ndarray, faces: np.ndarray, n: int) -> list[np.ndarray]:
    """The edge-connected subsets of vertices ``ids``, largest first."""
    if len(ids) == 0:
        return []
    mask = np.zeros(n, bool)
    mask[ids] = True
    part = connected_parts(faces, n, within=mask)
    sizes = np.bincount(part[ids])
    return [ids[part[ids] == k] for k in np.argsort(-sizes) if sizes[k] > 0]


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
