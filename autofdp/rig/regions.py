"""Influence regions: the vertices each feature point drags, and how much.

Jiang, Pu and Zhang (2005, section 2.2 steps 3-4) select by hand, for each FDP, the vertices it
drags and weight vertex i by ``W_i = 1 - D_i / D_max`` (``D_i`` its distance to the FDP, ``D_max``
the largest distance in the set). Here the set is grown automatically: every vertex within a
geodesic radius of the FDP (:mod:`autofdp.geometry.geodesic`), the radius in FAPU from the face's
own proportions (``autofdp/data/region_radii.csv``). ``D_max`` is, as in the paper, the largest
distance in the set; the vertex at ``D_max`` has weight 0 and is dropped.

Falloffs (``falloff=``):

* ``"linear"``: the paper's ``W = 1 - D / D_max``.
* ``"cosine"``: the raised cosine ``W = (1 + cos(pi D / D_max)) / 2`` (as Xface), whose slope is 0
  at the border, so the displaced surface has no crease where the region ends.

The default is ``"cosine"``: measured on the ICT head (``benchmarks/bench_regions.py``, seven
regions: lips, corner, brows, nose, lid), the jump of the displacement gradient across the region
border, as a fraction of the mean gradient inside the region, is 0.36 for the linear falloff and
0.04 for the cosine (9x smaller); at the FDP itself the linear cone's kink is 1.47 against 0.32.

Barriers. Lips and eyelids part: an upper-lip FDP must never move the lower lip, even where the
mesh joins the lips with triangles. For each barrier the surface is cut along a line through the
labelled points (the mouth line ``8.4 -> 2.5 -> 2.7 -> 2.2 -> 2.6 -> 2.4 -> 8.3`` along the inner
upper-lip contour; each eye ``outer corner -> upper lid midpoint -> inner corner``), found as a
shortest edge path that prefers boundary edges (so on a mesh with a lip slit the cut follows the
slit). Graph edges from the path to its lower side are removed (sides told apart by the order of
the neighbours around each path vertex), so distances go around the ends of the cut. Then a
two-source race decides, smoothly, which side every nearby vertex belongs to: with ``d_A`` the
distance (in the cut graph) to the upper side (the path and the upper FDPs) and ``d_B`` to the
lower side (the path's lower neighbours, the lower contour -- on a mesh with a slit, the slit's
other edge -- and the lower FDPs), an upper FDP's weights are multiplied
by ``smoothstep((d_B - d_A) / band)``: exactly 0 on the lower side (``d_B = 0``), 1 on the upper
side, a smooth fade beyond the mouth corners. Between the corners a guard in the face frame
backs the race up: an upper FDP's weight is 0 a little below the lower line and a lower FDP's a
little above the upper line, because where the line is the mouth of a socket (ICT's eye and mouth
sockets, MakeHuman's eye sockets) the socket lining under the lower lid can be geodesically nearer
the upper lid's margin. Left-side FDPs are multiplied by a fade from the
midline plane (face-frame ``x = 0``) to ``x = -band`` and the right-side ones likewise.

Real labelled rigs put some lid points on parts that only touch the skin (ICT's eye-occlusion
rings share the lid rim's positions, MakeHuman's eyelash helpers hover over the lids, a glTF
file's UV islands): such a point is stood for on the skin by its nearest skin vertex
(:meth:`RegionBuilder.skin_vertex`) for the cut, the race and its region, which then covers both
the part and the skin under it. A barrier that still cannot be made is logged as a warning and
kept in ``RegionBuilder.notes``, which :func:`animation_data` copies into the rig's
``animation_notes``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from autofdp.errors import RigError
from autofdp.fapu import FaceFrame
from autofdp.geometry.geodesic import GeodesicSolver
from autofdp.geometry.normals import vertex_normals
from autofdp.geometry.seams import sewn_seams
from autofdp.io.mesh import check_surface
from autofdp.resources import fdp_points, read_table
from autofdp.rig.cuts import BOUNDARY_PREFERENCE, extend_path, lower_side_edges, trace_path
from autofdp.rig.falloff import DEFAULT_FALLOFF, FALLOFFS, falloff_weights, smoothstep

logger = logging.getLogger(__name__)

#: Width of the midline band a one-sided FDP fades out over, in ES0.
MIDLINE_BAND = 0.1
#: Width of the fade between the sides of a barrier, in the barrier's unit (see BARRIERS).
BARRIER_BAND = 0.12
#: Times the side factors are averaged over their neighbours (:meth:`RegionBuilder._smoothed_side`),
#: by the barrier's unit: the lips (a vertex held still beside each of ICT's mouth corners) and
#: the lids (17 still vertices on the bundled face's closed lids when a lid FAP moves alone).
SIDE_SMOOTHING = {"MW0": 2, "ES0": 2}
#: Side factors below this are 0 after the averaging.
SIDE_TRACE = 0.05

#: The barriers: name; the cut's waypoints (face-right to face-left along the upper contour, so
#: the upper side is on the path's left); the lower contour's waypoints (not cut: on a mesh with a
#: slit it is the slit's other edge and seeds the lower side of the race); the FDPs restricted to
#: the upper side and to the lower side; the FAPU that sets the band. The chin points go with the
#: lower lip so the open_jaw region never lifts the upper lip; the brows go with the upper lids
#: so raising a brow never drags the lower lid, the cheekbone points with the lower lids so
#: lifting a cheek never drags the upper lid.
BARRIERS: tuple[tuple[str, tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[str, ...],
                      str], ...] = (
    ("lips", ("8.4", "2.5", "2.7", "2.2", "2.6", "2.4", "8.3"),
     ("8.4", "2.5", "2.9", "2.3", "2.8", "2.4", "8.3"),
     ("2.2", "2.6", "2.7", "8.1", "8.5", "8.6"),
     ("2.3", "2.8", "2.9", "8.2", "8.7", "8.8", "2.1", "2.10", "2.11", "2.12"), "MW0"),
    ("right eyelids", ("3.12", "3.2", "3.8"), ("3.12", "3.4", "3.8"),
     ("3.2", "3.14", "4.2", "4.4", "4.6"), ("3.4", "3.10", "5.4"), "ES0"),
    ("left eyelids", ("3.11", "3.1", "3.7"), ("3.11", "3.3", "3.7"),
     ("3.1", "3.13", "4.1", "4.3", "4.5"), ("3.3", "3.9", "5.3"), "ES0"),
)

def cut_waypoints() -> tuple[str, ...]:
    """The FDPs the barrier cuts run through: moving one of them moves a cut."""
    return tuple(sorted({w for b in BARRIERS for w in (*b[1], *b[2])}))


#: A neighbour on the cut's lower side is cut off only if it lies within this distance (in the
#: barrier's unit) of the lower contour, not counting paths through the cut line: where the
#: lips (lids) are joined by triangles that holds at once; where they are already apart (a slit
#: whose edge is inside the mouth) the neighbour is the upper lip's own rolled-in underside and
#: keeps its edge.
JOIN_REACH = {"MW0": 0.04, "ES0": 0.02}

#: The cut goes on straight past the corners by this length (in the barrier's unit), so the
#: vertices just beside a lip or eye corner are still told apart; the skin further out is shared.
CORNER_EXTENSION = {"MW0": 0.06, "ES0": 0.05}

#: A brow's region fades to 0 at the eyelid cut over this distance (ES0): about the lid's
#: height from its margin to its fold, 8-10 mm over an ES0 of 63 mm.
BROW_MARGIN_FADE = 0.15

#: A cheekbone point's region fades to :data:`CHEEK_LID_SHARE` at the bottom lid's margin over
#: this distance (ES0): about the bottom lid's height from its margin to where it meets the cheek.
CHEEK_MARGIN_FADE = 0.15

#: The share of a cheek's lift the bottom lid's margin keeps: ICT's artists raise the margin by
#: 0.11-0.13 of the cheekbone point's rise in the sneer and the smile (docs/notes/motion.md).
CHEEK_LID_SHARE = 0.12

#: Between the corners, an upper FDP's weight fades to 0 over this distance (in the barrier's
#: unit) below the lower lip (lid) line, and a lower FDP's above the upper line (see
#: ``RegionBuilder._guard``).
GUARD_MARGIN = 0.015

#: The eyelids' guard holds for vertices up to this far (ES0) in front of the lid lines, and
#: fades out over as much again. The lips' holds at any depth: on a mesh whose lips are joined
#: (MediaPipe's face) the race alone hands a vertex of the upper lip's front to the lower lip.
GUARD_DEPTH = {"ES0": 0.1}

#: Behind the lip line, the lips' guard gives way where the race is clear: one side at least
#: this many times nearer than the other. MakeHuman's lower lip, pressed to the upper, curls up
#: behind it past the upper lip's line; the guard held those vertices of the lower lip still.
GUARD_CLEAR_RACE = {"MW0": 2.0}

#: A lip, lid or brow FDP whose vertex is not on the face's own surface (the labeller snapped it
#: to an eyelash strip, an eye-occlusion ring or a UV island that only touches the skin) is
#: stood for on the skin by the nearest skin vertex within this distance (ES0); MakeHuman's
#: eyelash helpers float up to 0.08 ES0 off the lid.
SKIN_REACH = 0.1


@dataclass
class Region:
    """The vertices an FDP drags and their weights.

    Attributes
    ----------
    fdp : str
        Feature point id ("2.1").
    vertex : int
        The FDP's file-order vertex.
    radius : float
        Geodesic radius the region was grown to, mesh units (times :func:`reach_factors`
        straight above and below the FDP).
    falloff : str
        ``"linear"`` or ``"cosine"``.
    vertices : (k,) int64
        File-order vertex ids, the FDP vertex first, then by distance.
    distances : (k,) float64
        Geodesic distance to the FDP vertex (barriers respected), mesh units.
    weights : (k,) float64
        In (0, 1]; 1 for the FDP vertex.
    """

    fdp: str
    vertex: int
    radius: float
    falloff: str
    vertices: np.ndarray
    distances: np.ndarray
    weights: np.ndarray


@dataclass
class Barrier:
    """A cut between two sides of a feature (upper and lower lip, upper and lower eyelid).

    Attributes
    ----------
    name : str
        "lips", "right eyelids", ...
    path : (p,) int64
        Vertex ids of the cut line, in order.
    cut_edges : (c, 2) int64
        Graph edges removed (a path vertex and a neighbour on the lower side).
    upper, lower : tuple of str
        FDPs restricted to each side.
    upper_factor, lower_factor : (n,) float64
        Multipliers in [0, 1] of the weights of the upper (lower) FDPs' regions.
    upper_distance, lower_distance : (n,) float64
        The race's distances to each side (cut graph, mesh units, inf beyond its reach).
    lower_path : (q,) int64
        Vertex ids of the lower contour (the other lip's or lid's edge), in order; empty when
        it could not be traced.
    """

    name: str
    path: np.ndarray
    cut_edges: np.ndarray
    upper: tuple[str, ...]
    lower: tuple[str, ...]
    upper_factor: np.ndarray = field(repr=False)
    lower_factor: np.ndarray = field(repr=False)
    upper_distance: np.ndarray = field(repr=False)
    lower_distance: np.ndarray = field(repr=False)
    lower_path: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)


@cache
def _radii_table() -> dict[str, tuple[float, str, float, float]]:
    rows = read_table("region_radii.csv")
    return {row["key"]: (float(row["radius"]), row["unit"], float(row.get("up") or 1.0),
                         float(row.get("down") or 1.0)) for row in rows}


def _radius_row(fdp_id: str) -> tuple[float, str, float, float]:
    table = _radii_table()
    key = fdp_id if fdp_id in table else fdp_id.split(".")[0]
    if key not in table:
        raise KeyError(f"no region radius for feature point {fdp_id} in region_radii.csv")
    return table[key]


def reach_factors(fdp_id: str) -> tuple[float, float]:
    """How much farther than its radius a region reaches straight up and straight down.

    Muscles pull skin over a sheet, not a disc: the lower lip's depressor drags the chin skin
    below the lip, hardly the upper lip. ``region_radii.csv``'s ``up`` and ``down`` columns
    scale the radius for a vertex straight above (below) the FDP in the face frame; in between
    the scale blends with the sine of the direction's elevation (1 sideways).

    Returns
    -------
    (up, down) : tuple of float
        Multipliers of the radius, 1 when the table gives none.
    """
    _, _, up, down = _radius_row(fdp_id)
    return up, down


def default_radius(fdp_id: str, fapu: Mapping[str, float]) -> float:
    """The region radius of a feature point, mesh units, from the face's FAPU.

    Parameters
    ----------
    fdp_id : str
        Feature point id ("2.1").
    fapu : mapping
        The rig's FAPU reference distances (``"ES0"``, ``"MW0"``, ... in mesh units).

    Raises
    ------
    KeyError
        If neither the point nor its group has a radius in ``region_radii.csv``.
    """
    radius, unit, _, _ = _radius_row(fdp_id)
    return radius * float(fapu[unit])


def has_default_radius(fdp_id: str) -> bool:
    """Whether :func:`default_radius` knows the point (the points that drive a FAP)."""
    table = _radii_table()
    return fdp_id in table or fdp_id.split(".")[0] in table


def clear_race(d_up: np.ndarray, d_low: np.ndarray, ratio: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(k,) bool`` twice: the upper side is ``ratio`` times nearer than the lower, and the
    reverse (the race's distances, inf beyond its reach)."""
    with np.errstate(invalid="ignore"):
        return d_up * ratio < d_low, d_low * ratio < d_up


def guard_factors(below: np.ndarray, above: np.ndarray, margin: float, behind: np.ndarray | float,
                  clear_up: np.ndarray, clear_low: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The guard's multipliers of the upper and the lower side's factors, ``(k,)`` each.

    Parameters
    ----------
    below, above : (k,) float
        How far each vertex is below the lower line and above the upper line (the face's y).
    margin : float
        The fade's length (:data:`GUARD_MARGIN`, mesh units).
    behind : (k,) float or float
        How much of the guard holds at each vertex (1 behind the lines, fading to 0 in front
        of an eye's lids: :data:`GUARD_DEPTH`).
    clear_up, clear_low : (k,) bool
        Where the race clearly gives the vertex to the upper (lower) side: that side's factor
        is left to it (:data:`GUARD_CLEAR_RACE`).
    """
    up = 1.0 - behind * (1.0 - smoothstep((margin - below) / margin))
    low = 1.0 - behind * (1.0 - smoothstep((margin - above) / margin))
    return np.where(clear_up, 1.0, up), np.where(clear_low, 1.0, low)


class RegionBuilder:
    """Grows the influence region of any FDP of a rig; precomputes once.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates, file order.
    faces : (m, 3) int
        Triangles.
    rig : dict
        The rig (``"fdp"``, ``"frame"``, ``"fapu"``; see docs/design.md).
    falloff : str
        ``"cosine"`` (default, see the module docstring) or ``"linear"`` (the paper's).
    barriers : bool
        Cut the lips and eyelids and keep one-sided FDPs off the other side (True); False grows
        plain geodesic discs (for tests and measurements).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, rig: Mapping, *,
                 falloff: str = DEFAULT_FALLOFF, barriers: bool = True) -> None:
        if falloff not in FALLOFFS:
            raise ValueError(f"falloff must be one of {FALLOFFS}, got {falloff!r}")
        for key in ("fdp", "frame", "fapu"):
            if key not in rig:
                raise RigError(f"the rig has no {key!r} entry; label the mesh first")
        self.falloff = falloff
        self.rig = rig
        # A triangle soup is welded and duplicate triangles dropped, as for labelling: every
        # copy of a welded vertex gets the same distance, weight and motion, so it moves as one.
        # A textured mesh's UV islands are sewn back together (geometry/seams.py): a region
        # must not stop at a texture seam.
        surface = check_surface(vertices, faces, name="the mesh")
        kept = np.asarray(faces)[surface.kept] if surface else np.asarray(faces)
        rep = sewn_seams(vertices, kept, surface.rep if surface else None)
        welded = bool((rep != np.arange(len(rep))).any())
        self.solver = GeodesicSolver(vertices, kept, weld=rep if welded else False)
        self.vertices = self.solver.vertices
        self.frame = FaceFrame.from_dict(rig["frame"])
        self.fapu = {k: float(v) for k, v in rig["fapu"].items()}
        self.face_coords = self.frame.to_face(self.vertices)
        self.barriers: list[Barrier] = []
        self._margin_fades: dict[tuple[str, bool, bytes], np.ndarray] = {}
        # neighbour_average's step, with the cut graph it was made from
        self._mean_step: tuple[sp.csr_matrix, sp.csr_matrix] | None = None
        #: Barriers that could not be made, by name: why (``animation_data`` copies them into
        #: the rig's ``animation_notes``).
        self.notes: dict[str, str] = {}
        self.cut_solver = self.solver
        self.use_barriers = barriers
        _, self.labels = csgraph.connected_components(self.solver.graph, directed=False)
        self.labels = self.labels[self.solver.rep]
        self.skin = self._skin_component()
        self._skin_tree = None
        if barriers:
            self._build_barriers()

    # -- set-up -----------------------------------------------------------------------------

    @property
    def normals(self) -> np.ndarray:
        """``(n, 3)`` unit vertex normals of the welded surface, per file vertex (computed once)."""
        if getattr(self, "_normals", None) is None:
            welded = vertex_normals(self.vertices, self.solver.welded_faces)
            self._normals = welded[self.solver.rep]
        return self._normals

    def fdp_vertex(self, fdp_id: str) -> int:
        """File-order vertex of a labelled FDP (``rig["fdp"][fdp_id]["vertex"]``)."""
        try:
            vertex = int(self.rig["fdp"][fdp_id]["vertex"])
        except KeyError:
            raise RigError(f"feature point {fdp_id} is not labelled in the rig") from None
        if not 0 <= vertex < self.solver.n:
            raise RigError(f"feature point {fdp_id} has vertex {vertex}, outside the mesh's "
                           f"{self.solver.n} vertices")
        return vertex

    def _labelled(self, ids: tuple[str, ...]) -> list[str]:
        return [i for i in ids if i in self.rig["fdp"]]

    def _skin_component(self) -> int:
        """The connected component that carries most labelled surface FDPs: the face's skin."""
        ids = [self.fdp_vertex(i) for i, e in self.rig["fdp"].items()
               if not e.get("interior") and 0 <= int(e.get("vertex", -1)) < self.solver.n]
        if not ids:
            return -1
        return int(np.bincount(self.labels[ids]).argmax())

    def _nearest_skin(self, vertex_ids: np.ndarray, reach: float) -> np.ndarray:
        """Nearest skin vertex of each of ``vertex_ids`` within ``reach`` (mesh units), else -1."""
        from scipy.spatial import cKDTree

        if self._skin_tree is None:
            skin = np.flatnonzero((self.labels == self.skin) & self.solver.referenced)
            self._skin_ids = skin
            self._skin_tree = cKDTree(self.vertices[skin]) if len(skin) else None
        out = np.full(len(vertex_ids), -1, np.int64)
        if self._skin_tree is None or len(vertex_ids) == 0:
            return out
        d, j = self._skin_tree.query(self.vertices[vertex_ids], distance_upper_bound=reach)
        ok = np.isfinite(d)
        out[ok] = self._skin_ids[j[ok]]
        return out

    @property
    def _barrier_fdps(self) -> set[str]:
        out: set[str] = set()
        for _, waypoints, lower_waypoints, upper, lower, _ in BARRIERS:
            out.update(waypoints, lower_waypoints, upper, lower)
        return out

    def skin_vertex(self, fdp_id: str) -> int:
        """The vertex that stands for a lip, lid or brow FDP on the face's skin.

        The FDP's own vertex when it is on the skin (the component with most FDPs); for a lip,
        lid or brow point the labeller put on a separate part that touches or hovers over the
        skin (ICT's eye-occlusion rings, MakeHuman's eyelash helpers, a UV island of a glTF
        file), the nearest skin vertex within :data:`SKIN_REACH` ES0: the barriers are cut on the
        skin and the FDP's region must move the skin too. Any other FDP (pupils on the eyeballs,
        teeth, tongue) keeps its own vertex.
        """
        vertex = self.fdp_vertex(fdp_id)
        if self.labels[vertex] == self.skin or fdp_id not in self._barrier_fdps:
            return vertex
        twin = int(self._nearest_skin(np.array([vertex]), SKIN_REACH * self.fapu["ES0"])[0])
        return vertex if twin < 0 else twin

    def _build_barriers(self) -> None:
        solver = self.solver
        normals = self.normals
        # The FDPs are on the front of the face, so their winding normals point along the face's
        # z on a counter-clockwise wound mesh; a file wound inside out swaps the sides.
        fdp_ids = [self.fdp_vertex(i) for i in self.rig["fdp"]]
        flip = bool(fdp_ids) and (normals[solver.rep[fdp_ids]] @ self.frame.axes[2]).sum() < 0
        all_cuts = []
        pending = []
        reach = 2.0 * self.fapu["ES0"]
        trace_graph = solver.edge_graph(np.where(solver.edge_count == 1, BOUNDARY_PREFERENCE, 1.0))
        self._plain_graph = solver.edge_graph()
        for name, waypoints, lower_waypoints, upper, lower, unit in BARRIERS:
            points = self._labelled(waypoints)
            if len(points) < 3:
                self._cannot(name, f"only {points} of {list(waypoints)} are labelled")
                continue
            path = trace_path(solver, [int(solver.rep[self.skin_vertex(p)]) for p in points],
                              max_distance=reach, graph=trace_graph)
            if len(path) < 2:
                off = [p for p in points if self.labels[self.skin_vertex(p)] != self.skin]
                why = f"the points {points} are not connected on the face's surface" + (
                    f" ({off} are on separate parts with no skin vertex within "
                    f"{SKIN_REACH} ES0)" if off else "")
                self._cannot(name, why)
                continue
            lower_points = self._labelled(lower_waypoints)
            lower_path = trace_path(
                solver, [int(solver.rep[self.skin_vertex(p)]) for p in lower_points],
                max_distance=reach, graph=trace_graph) if len(lower_points) >= 3 \
                else np.zeros(0, np.int64)
            extended, head, tail = extend_path(self.vertices, solver.edges, path,
                                               CORNER_EXTENSION[unit] * self.fapu[unit])
            cuts = lower_side_edges(self.vertices, solver.welded_faces, extended, flip=flip)
            # Past the corners the skin is one surface: cut it there unconditionally.
            beyond = np.isin(cuts[:, 0], np.r_[extended[:head], extended[len(extended) - tail:]])
            cuts = np.concatenate([cuts[beyond], self._joined(cuts[~beyond], extended,
                                                              lower_path, lower, unit)])
            all_cuts.append(cuts)
            pending.append((name, path, lower_path, cuts, upper, lower, unit))
        if not pending:
            return
        cut_edges = np.concatenate(all_cuts)
        self.cut_solver = solver.with_cuts(cut_edges)
        for name, path, lower_path, cuts, upper, lower, unit in pending:
            self.barriers.append(self._side_factors(name, path, lower_path, cuts, upper, lower,
                                                    unit))
            logger.debug("%s barrier: path of %d vertices, %d edges cut", name, len(path),
                         len(cuts))

    def _cannot(self, name: str, why: str) -> None:
        """Say, in the log and in the rig's notes, that a barrier could not be made."""
        logger.warning("no %s barrier: %s", name, why)
        self.notes[f"barrier {name}"] = f"no {name} barrier: {why}; the two sides are not " \
            "kept apart"

    def _joined(self, cuts: np.ndarray, path: np.ndarray, lower_path: np.ndarray,
                lower: tuple[str, ...], unit: str) -> np.ndarray:
        """Keep the cut edges whose lower end is near the lower contour (see JOIN_REACH)."""
        seeds = np.concatenate([lower_path, [self.skin_vertex(i) for i in self._labelled(lower)]])
        seeds = np.setdiff1d(self.solver.rep[seeds.astype(np.int64)], path)
        if len(cuts) == 0 or len(seeds) == 0:
            return cuts
        # The plain edge graph with the path's vertices taken out (rows and columns zeroed).
        keep = np.ones(self.solver.n)
        keep[path] = 0.0
        mask = sp.diags(keep)
        graph = (mask @ self._plain_graph @ mask).tocsr()
        graph.eliminate_zeros()
        reach = JOIN_REACH[unit] * self.fapu[unit]
        d = csgraph.dijkstra(graph, directed=False, indices=seeds, min_only=True, limit=reach)
        return cuts[np.isfinite(d[cuts[:, 1]])]

    def _side_factors(self, name: str, path: np.ndarray, lower_path: np.ndarray,
                      cuts: np.ndarray, upper: tuple[str, ...], lower: tuple[str, ...],
                      unit: str) -> Barrier:
        """The two-source race of the module docstring."""
        up_fdps = self._labelled(upper)
        low_fdps = self._labelled(lower)
        # Where the two contours run together (from a lip corner FDP to the slit's real corner)
        # the vertices belong to neither side.
        shared = np.intersect1d(path, lower_path)
        up_src = np.unique(np.concatenate([np.setdiff1d(path, shared),
                                           [self.skin_vertex(i) for i in up_fdps]]))
        low_src = np.concatenate([cuts[:, 1], np.setdiff1d(lower_path, shared),
                                  [self.skin_vertex(i) for i in low_fdps]])
        low_src = np.setdiff1d(self.solver.rep[low_src.astype(np.int64)], self.solver.rep[up_src])
        band = BARRIER_BAND * self.fapu[unit]
        radii = [default_radius(i, self.fapu) for i in up_fdps + low_fdps if has_default_radius(i)]
        reach = 2.0 * max(radii + [band])
        d_up = self.cut_solver.distance(up_src, max_distance=reach)
        if len(low_src) == 0:
            self._cannot(name, "no lower side found (no lower FDPs, no cut edges)")
            d_low = np.full_like(d_up, np.inf)
        else:
            d_low = self.cut_solver.distance(low_src, max_distance=reach)
        with np.errstate(invalid="ignore"):
            # inf - inf (far from both) is nan: far from the feature, no restriction.
            up_factor = np.nan_to_num(smoothstep((d_low - d_up) / band), nan=1.0)
            low_factor = np.nan_to_num(smoothstep((d_up - d_low) / band), nan=1.0)
            # Not on the sides' own lines: the cut's two edges and the FDPs keep the race's
            # factors, so the lips (lids) stay exactly apart across the cut.
            plain = (d_up == 0.0) | (d_low == 0.0)
            if SIDE_SMOOTHING[unit]:
                up_factor = np.where(plain, up_factor, self._smoothed_side(up_factor, unit))
                low_factor = np.where(plain, low_factor, self._smoothed_side(low_factor, unit))
        waypoints = next(b for b in BARRIERS if b[0] == name)[1:3]
        self._guard(up_factor, low_factor, path, lower_path, unit, waypoints, d_up, d_low)
        return Barrier(name, path, cuts, tuple(up_fdps), tuple(low_fdps), up_factor, low_factor,
                       d_up, d_low, np.asarray(lower_path, np.int64))

    def _smoothed_side(self, factor: np.ndarray, unit: str) -> np.ndarray:
        """``factor`` (n,) averaged :data:`SIDE_SMOOTHING` times (:meth:`neighbour_average`).

        Near a corner both sides are far and nearly as far, and their difference can turn
        from one side's to the other's within one edge of a coarse or sharply curved lip: a
        vertex held at 0 between moving neighbours.
        """
        out = self.neighbour_average(factor, SIDE_SMOOTHING[unit])
        # The average's last few per cent would leak a trace of one lip's motion onto the
        # other near a corner; the sides stay exactly apart.
        return np.where(out < SIDE_TRACE, 0.0, out)

    def neighbour_average(self, field: np.ndarray, times: int) -> np.ndarray:
        """A per-vertex ``field`` (n,) averaged over each vertex and its neighbours ``times`` times.

        The neighbours are those of the cut graph (never across a lip or lid cut); duplicates
        of one welded vertex share the largest of their values. A fade that fits in one edge
        of a coarse mesh spreads over ``times`` edges either way; on a fine mesh it hardly
        changes.

        Returns
        -------
        (n,) float64
            File order.
        """
        graph = self.cut_solver.graph
        n = graph.shape[0]
        if self._mean_step is None or self._mean_step[0] is not graph:
            joined = ((graph + sp.identity(n)) > 0).astype(np.float64)
            self._mean_step = (graph, (sp.diags(1.0 / np.asarray(joined.sum(axis=1)).ravel())
                                       @ joined).tocsr())
        mean = self._mean_step[1]
        rep = self.solver.rep
        welded = np.full(n, -np.inf)
        np.maximum.at(welded, rep, np.asarray(field, np.float64))
        welded[~np.isfinite(welded)] = 0.0
        for _ in range(times):
            welded = mean @ welded
        return welded[rep]

    def _guard(self, up_factor: np.ndarray, low_factor: np.ndarray, path: np.ndarray,
               lower_path: np.ndarray, unit: str,
               waypoints: tuple[tuple[str, ...], tuple[str, ...]] = ((), ()),
               d_up: np.ndarray | None = None, d_low: np.ndarray | None = None) -> None:
        """Between the corners, no upper weight below the lower line, no lower one above the upper.

        The race is geodesic: where the lid (lip) line is the mouth of a socket (ICT's eye and
        mouth sockets, MakeHuman's closed eye sockets), the socket's lining under the lower lid
        can be nearer, through the socket, to the upper lid's margin than to the lower lid's front,
        so the race would hand it to the upper side. In the face frame it is plainly below the
        lower line, so the upper side's factor fades to 0 over :data:`GUARD_MARGIN` below the
        lower line (and the reverse above the upper line), in place. An eye socket's lining is
        behind the lid lines: the eyelids' guard holds up to :data:`GUARD_DEPTH` in front of them
        and is gone at twice that, so the skin in front of a sunken eye (a scan's cheek beside a
        shut eye's corner) keeps the race's factor. Behind the lip line, where the race is clear
        (:data:`GUARD_CLEAR_RACE`), the lips' guard gives way to it: a lower lip pressed to the
        upper one curls up behind it past the upper line (:func:`guard_factors`).
        """
        lower_line = lower_path if len(lower_path) >= 2 else path
        xy = self.face_coords[:, :2]
        xu, yu = xy[path, 0], xy[path, 1]
        xl, yl = xy[lower_line, 0], xy[lower_line, 1]
        lo, hi = max(xu.min(), xl.min()), min(xu.max(), xl.max())
        inside = np.flatnonzero((xy[:, 0] > lo) & (xy[:, 0] < hi))
        if len(inside) == 0:
            return
        x, y = xy[inside, 0], xy[inside, 1]
        margin = GUARD_MARGIN * self.fapu[unit]
        ou, ol = np.argsort(xu, kind="stable"), np.argsort(xl, kind="stable")
        upper_y = np.interp(x, xu[ou], yu[ou])
        lower_y = np.interp(x, xl[ol], yl[ol])
        # The traced paths run on mesh vertices and can zigzag above (below) the line through
        # the labelled contour points themselves; guard against whichever lies nearer the
        # other side, so a vertex above either upper line is never moved by the lower side.
        for names, line, pick in ((waypoints[0], "upper", np.minimum),
                                  (waypoints[1], "lower", np.maximum)):
            ids = [int(self.rig["fdp"][i]["vertex"]) for i in self._labelled(names)]
            if len(ids) >= 2:
                px, py = xy[ids, 0], xy[ids, 1]
                order = np.argsort(px, kind="stable")
                contour = np.interp(x, px[order], py[order])
                if line == "upper":
                    upper_y = pick(upper_y, contour)
                else:
                    lower_y = pick(lower_y, contour)
        below = lower_y - y
        above = y - upper_y
        # The lines' depth at each vertex's x, for the guard's depth rules below.
        z = self.face_coords[inside, 2]
        z_upper = np.interp(x, xu[ou], self.face_coords[path, 2][ou])
        z_lower = np.interp(x, xl[ol], self.face_coords[lower_line, 2][ol])
        behind = 1.0
        if unit in GUARD_DEPTH:
            depth = GUARD_DEPTH[unit] * self.fapu[unit]
            behind = smoothstep((2.0 * depth - (z - np.maximum(z_upper, z_lower))) / depth)
        clear_up = clear_low = np.zeros(len(inside), bool)
        if unit in GUARD_CLEAR_RACE and d_up is not None and d_low is not None:
            back = z < np.minimum(z_upper, z_lower)
            clear_up, clear_low = clear_race(d_up[inside], d_low[inside], GUARD_CLEAR_RACE[unit])
            clear_up, clear_low = clear_up & back, clear_low & back
        guard_up, guard_low = guard_factors(below, above, margin, behind, clear_up, clear_low)
        up_factor[inside] *= guard_up
        low_factor[inside] *= guard_low

    # -- regions ----------------------------------------------------------------------------

    def side_factor(self, fdp_id: str, vertex_ids: np.ndarray) -> np.ndarray:
        """Multiplier in [0, 1] of the FDP's weights at ``vertex_ids`` from barriers and sides.

        Parameters
        ----------
        fdp_id : str
            Feature point id.
        vertex_ids : (k,) int
            File-order vertex ids.

        Returns
        -------
        (k,) float64
        """
        factor = np.ones(len(vertex_ids))
        if not self.use_barriers:
            return factor
        mine = [b for b in self.barriers if fdp_id in b.upper or fdp_id in b.lower]
        if mine:
            # A part off the skin (eyelash strip, eye-occlusion ring) takes the side of the skin
            # it lies on: the race runs on the skin only.
            at = np.asarray(vertex_ids, np.int64)
            off = np.flatnonzero(self.labels[at] != self.skin)
            if len(off):
                at = at.copy()
                twin = self._nearest_skin(at[off], SKIN_REACH * self.fapu["ES0"])
                at[off[twin >= 0]] = twin[twin >= 0]
            for barrier in mine:
                if fdp_id in barrier.upper:
                    factor *= barrier.upper_factor[at]
                else:
                    factor *= barrier.lower_factor[at]
                if barrier.name.endswith("eyelids") and fdp_id.startswith("4."):
                    factor *= self._margin_fade(barrier)[at]
                elif barrier.name.endswith("eyelids") and fdp_id.startswith("5."):
                    fade = self._margin_fade(barrier, lower=True)[at]
                    factor *= CHEEK_LID_SHARE + (1.0 - CHEEK_LID_SHARE) * fade
        side = fdp_points().get(fdp_id, {}).get("side", "C")
        if side in ("L", "R"):
            x = self.face_coords[vertex_ids, 0] * (1.0 if side == "L" else -1.0)
            band = MIDLINE_BAND * self.fapu["ES0"]
            factor *= smoothstep((x + band) / band)
        return factor

    def _margin_fade(self, barrier: Barrier, lower: bool = False) -> np.ndarray:
        """``(n,)`` 0 on a lid's margin, rising smoothly to 1 away from it.

        The top lid's margin (the eyelid cut line) for a brow, over :data:`BROW_MARGIN_FADE`:
        a brow drags the skin of the lid's fold with it, not the lid's margin, which is the
        levator's (FAPs 19-22); a brow raised through it would open the eye. With ``lower``,
        the bottom lid's (the lower contour; the cut line where the eye is shut and there is
        none) for a cheekbone point, over :data:`CHEEK_MARGIN_FADE`: a lifted cheek pushes
        the skin below the lid and hardly the margin, which FAPs 21/22 raise.
        """
        edge = barrier.lower_path if lower and len(barrier.lower_path) >= 2 else barrier.path
        path = np.asarray(edge, np.int64)
        key = (barrier.name, lower, path.tobytes())  # a cut traced again is a new cut
        if key not in self._margin_fades:
            fade = (CHEEK_MARGIN_FADE if lower else BROW_MARGIN_FADE) * self.fapu["ES0"]
            d = self.solver.distance(path, max_distance=fade)
            self._margin_fades[key] = smoothstep(np.nan_to_num(d, posinf=fade) / fade)
        return self._margin_fades[key]

    def build(self, fdp_id: str, radius: float | None = None, *, up: float | None = None
              ) -> Region:
        """Grow one FDP's region.

        Parameters
        ----------
        fdp_id : str
            Feature point id, labelled in the rig.
        radius : float, optional
            Geodesic radius, mesh units; default :func:`default_radius`.
        up : float, optional
            The reach straight up, as a multiple of the radius; default :func:`reach_factors`'.

        Returns
        -------
        Region
        """
        vertex = self.fdp_vertex(fdp_id)
        if radius is None:
            radius = default_radius(fdp_id, self.fapu)
        if not radius > 0:
            raise ValueError(f"radius must be positive, got {radius} for {fdp_id}")
        table_up, down = reach_factors(fdp_id) if has_default_radius(fdp_id) else (1.0, 1.0)
        up = table_up if up is None else float(up)
        reach = radius * max(1.0, up, down)
        # An FDP snapped to a part off the skin drags the skin under it too (see skin_vertex).
        dist = self.cut_solver.distance(np.unique([vertex, self.skin_vertex(fdp_id)]),
                                        max_distance=reach)
        ids = np.flatnonzero(dist <= reach)
        d = dist[ids]
        if up == down == 1.0:
            d_max = float(d.max()) if len(d) else 0.0
            weights = falloff_weights(d, d_max, self.falloff)
        else:
            weights = falloff_weights(d / self._directional_radius(vertex, ids, d, radius,
                                                                   up, down), 1.0, self.falloff)
        weights = weights * self.side_factor(fdp_id, ids)
        # The FDP itself moves by exactly the FAP's amount.
        weights[ids == vertex] = 1.0
        keep = weights > 0
        ids, d, weights = ids[keep], d[keep], weights[keep]
        order = np.lexsort((ids != vertex, d))
        return Region(fdp=fdp_id, vertex=vertex, radius=float(radius), falloff=self.falloff,
                      vertices=ids[order].astype(np.int64), distances=d[order].astype(np.float64),
                      weights=weights[order].astype(np.float64))

    def _directional_radius(self, vertex: int, ids: np.ndarray, distances: np.ndarray,
                            radius: float, up: float, down: float) -> np.ndarray:
        """``(k,)`` radius toward each of ``ids``: ``radius`` scaled by :func:`reach_factors`."""
        rise = self.face_coords[ids, 1] - self.face_coords[vertex, 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            sine = np.clip(np.nan_to_num(rise / distances), -1.0, 1.0)
        scale = 1.0 + (up - 1.0) * np.maximum(sine, 0.0) + (down - 1.0) * np.maximum(-sine, 0.0)
        return radius * scale

    def region_fdps(self) -> list[str]:
        """The labelled FDPs that get a region: those with a radius (the FAP-driving points)."""
        return [i for i in self.rig["fdp"] if has_default_radius(i)]

    def build_all(self, progress: Callable[[int, int], None] | None = None) -> dict[str, Region]:
        """Regions of every labelled FDP with a default radius.

        Parameters
        ----------
        progress : callable, optional
            Called with ``(done, total)`` after each region.
        """
        ids = self.region_fdps()
        out = {}
        for k, fdp_id in enumerate(ids):
            out[fdp_id] = self.build(fdp_id)
            if progress is not None:
                progress(k + 1, len(ids))
        return out
