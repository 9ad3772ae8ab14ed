"""FaceDefTables: per translational FAP, the motion factor of every vertex it moves.

Jiang, Pu and Zhang (2005, section 2.2 step 4): the motion factor of vertex i for a FAP is the
FAP's direction (MPEG-4 Table C-1, ``autofdp/data/fap_table.csv``) times the vertex's weight in
the region of the FAP's feature point. The direction is given in the face frame (x the face's left,
y up, z forward) and stored here in mesh coordinates. A FAP of value v displaces vertex i by
``v * rig["fapu"][table.unit + "0"] / 1024 * motion_i`` (docs/design.md).

The paper's text computes open_jaw's (FAP 3) displacement with MW0; Table C-1 gives open_jaw in
MNS, and we follow the table.
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from autofdp.fapu import FaceFrame
from autofdp.resources import fap_table, read_table

logger = logging.getLogger(__name__)


@dataclass
class FaceDefTable:
    """The sparse motion factors of one translational FAP.

    Attributes
    ----------
    fap : int
        FAP number (3-68).
    unit : str
        Table C-1's unit of the FAP (``"MNS"``, ``"MW"``, ``"ES"``, ``"ENS"``, ``"IRISD"``): a
        value v moves by ``v * rig["fapu"][unit + "0"] / 1024`` times the motion.
    fdp : str
        The feature point the FAP moves.
    vertices : (k,) int64
        File-order vertex ids, the FDP's vertex first.
    motion : (k, 3) float64
        Motion factor per vertex, mesh coordinates: unit direction times weight (the FDP's row is
        the unit direction itself).
    motion_negative : (k, 3) float64 or None
        The motion factors for negative values, where they differ (MPEG-4's FaceDefTable with
        one interval border, at 0): a value v < 0 moves by ``v * FAPU / 1024`` times these. A
        lowered lower lip slides down round the teeth, a raised one does not; None: ``motion``.
    motion_above : (k, 3) float64 or None
        The motion factors above a positive interval border ``border``: a value v > border
        moves by ``border`` times ``motion`` plus ``v - border`` times these (FAP units; a
        brow raised past what its own tissue takes drags the forehead to the hairline). None:
        ``motion`` for every positive value.
    border : float
        That interval border, in FAP units (> 0 with ``motion_above``).
    """

    fap: int
    unit: str
    fdp: str
    vertices: np.ndarray
    motion: np.ndarray
    motion_negative: np.ndarray | None = None
    motion_above: np.ndarray | None = None
    border: float = 0.0


@cache
def translation_faps() -> dict[int, tuple[str, str, tuple[float, float, float]]]:
    """Translational FAPs of Table C-1: ``{fap: (fdp, unit, face-frame direction)}``."""
    out = {}
    for fap, row in fap_table().items():
        if row["kind"] != "translation":
            continue
        direction = (float(row["dx"]), float(row["dy"]), float(row["dz"]))
        out[fap] = (row["fdp"], row["unit"], direction)
    return out


def faps_of(fdp_id: str) -> list[int]:
    """The translational FAPs that move feature point ``fdp_id``, ascending."""
    return sorted(f for f, (fdp, _, _) in translation_faps().items() if fdp == fdp_id)


@cache
def motion_fields() -> dict[int, str]:
    """``{fap: "tangent" | "normal"}`` from ``autofdp/data/motion_fields.csv``."""
    return {int(row["fap"]): row["field"] for row in read_table("motion_fields.csv")
            if row["field"]}


@cache
def forward_shares() -> dict[int, float]:
    """``{fap: share}``: the face's z added to a FAP's direction (``motion_fields.csv``'s
    ``forward`` column; a cheek lifted or an inner brow raised comes forward as it rises, and
    a brow lowered follows Table C-1's direction alone: :func:`build_table`'s
    ``motion_negative``)."""
    return {int(row["fap"]): float(row["forward"]) for row in read_table("motion_fields.csv")
            if row["forward"].strip()}


@cache
def carried_points() -> dict[int, tuple[str, ...]]:
    """``{fap: (fdp, ...)}``: the other feature points a FAP moves with its own, as one sheet.

    From the ``carries`` column of ``autofdp/data/motion_fields.csv`` (the corrugator that
    squeezes a brow draws the whole brow, not only the inner point Table C-1 names).
    """
    return {int(row["fap"]): tuple(row["carries"].split()) for row in
            read_table("motion_fields.csv") if row["carries"].strip()}


#: A surface that would turn the FAP's motion by more than this (degrees) out of Table C-1's
#: direction is too steep to follow: the direction stays the table's.
MAX_TURN = 60.0


def field_directions(axis: np.ndarray, normals: np.ndarray, field: str,
                     depth: np.ndarray) -> np.ndarray:
    """Motion directions of a FAP that follow the surface, scaled to move ``axis`` by exactly 1.

    Parameters
    ----------
    axis : (3,) float
        The FAP's unit direction, mesh coordinates.
    normals : (k, 3) float
        Unit surface normals (zero where unknown).
    field : str
        ``"tangent"`` (along the surface) or ``"normal"`` (along the normal).
    depth : (3,) float
        The face's z (out of the face), unit, mesh coordinates. The direction only gains a
        component along it: the FAP's own axis stays exact and the face's third axis is left
        alone (a corner stretched out also goes back around the teeth, not up or down).

    Returns
    -------
    (k, 3) float64
        ``axis + c_i * depth``: tangent to the surface (``tangent``) or within the axis-depth
        plane along the normal (``normal``); ``axis`` itself where that would turn it by more
        than :data:`MAX_TURN`, or when ``axis`` is the depth.
    """
    if field not in ("tangent", "normal"):
        raise ValueError(f"field must be 'tangent' or 'normal', got {field!r}")
    normals = np.asarray(normals, float)
    depth = np.asarray(depth, float)
    out = np.tile(axis, (len(normals), 1))
    if abs(float(axis @ depth)) >= 0.5:
        return out
    n_axis, n_depth = normals @ axis, normals @ depth
    with np.errstate(divide="ignore", invalid="ignore"):
        # tangent: (axis + c depth) . n = 0; normal: n projected into the axis-depth plane.
        c = -n_axis / n_depth if field == "tangent" else n_depth / n_axis
    ok = np.isfinite(c) & (np.abs(c) <= np.tan(np.radians(MAX_TURN)))
    out[ok] = axis + c[ok, None] * depth
    return out


def build_table(fap: int, region_vertices: np.ndarray, weights: np.ndarray,
                frame: FaceFrame, normals: np.ndarray | None = None) -> FaceDefTable:
    """The FaceDefTable of one FAP from its FDP's region.

    Parameters
    ----------
    fap : int
        A translational FAP number.
    region_vertices : (k,) int
        The region's vertex ids, FDP first.
    weights : (k,) float
        The region's weights in (0, 1].
    frame : FaceFrame
        The rig's face frame.
    """
    fdp, unit, direction = translation_faps()[fap]
    axis = frame.to_mesh_direction(np.array(direction))
    axis = axis / np.linalg.norm(axis)
    ids = np.asarray(region_vertices, np.int64)
    field = motion_fields().get(fap)
    if field is not None and normals is not None and len(ids):
        # One direction for the whole region, the surface's at the FDP: per-vertex normals
        # turn sharply at lip edges and creases, and a field that follows them folds the skin.
        depth = frame.to_mesh_direction(np.array([0.0, 0.0, 1.0]))
        directions = np.tile(field_directions(axis, np.asarray(normals)[ids[:1]], field,
                                              depth / np.linalg.norm(depth))[0], (len(ids), 1))
    else:
        directions = np.tile(axis, (len(ids), 1))
    weights = np.asarray(weights, float)[:, None]
    negative = None
    if fap in forward_shares():
        # The face's z is at right angles to Table C-1's y: the FDP's own component stays exact.
        # Only a raise rides forward over the bone; lowered, the tissue follows the table.
        depth = frame.to_mesh_direction(np.array([0.0, 0.0, 1.0]))
        negative = weights * directions
        directions = directions + forward_shares()[fap] * depth / np.linalg.norm(depth)
    return FaceDefTable(fap=fap, unit=unit, fdp=fdp,
                        vertices=np.asarray(region_vertices, np.int64),
                        motion=weights * directions, motion_negative=negative)


def build_tables(regions: Mapping, rig: Mapping, *, exclude: Collection[int] = (),
                 normals: np.ndarray | None = None) -> dict[int, FaceDefTable]:
    """FaceDefTables of every translational FAP whose feature point has a region.

    Parameters
    ----------
    regions : mapping of str to Region
        :class:`autofdp.rig.regions.Region` per FDP id.
    rig : dict
        The rig (``"frame"``, ``"fdp"``).
    exclude : collection of int
        FAPs not to tabulate (those played as rotations, :mod:`autofdp.rig.rotations`).
    normals : (n, 3) float, optional
        Unit vertex normals, for the FAPs of ``autofdp/data/motion_fields.csv``; without them
        every FAP moves along Table C-1's direction.

    Returns
    -------
    dict of int to FaceDefTable
        FAPs whose FDP is missing from the rig (or has no region) are absent.
    """
    frame = FaceFrame.from_dict(rig["frame"])
    labelled = rig.get("fdp", {})
    faps = [fap for fap, (fdp, _, _) in translation_faps().items()
            if fap not in exclude and fdp in regions and fdp in labelled]
    out = {}
    for group in groups_of(faps):
        group_regions = [regions[translation_faps()[fap][0]] for fap in group]
        for fap, region, weights in zip(group, group_regions, blend_group(group_regions),
                                        strict=True):
            out[fap] = build_table(fap, region.vertices, weights, frame, normals)
    # A FAP that carries other points moves its sheet whole, in place of its share of the group
    # (the brows' squeezes share theirs only with the other side's cheek puff, whose region
    # never reaches a brow).
    for fap, carried in carried_points().items():
        if fap in out:
            sheet = [regions[translation_faps()[fap][0]]] + [regions[c] for c in carried
                                                              if c in regions]
            out[fap] = build_table(fap, *carried_weights(sheet), frame, normals)
    logger.debug("%d FaceDefTables", len(out))
    return out


def carried_weights(regions: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """One sheet's weights from the regions of the points a FAP carries together.

    ``E(x) = 1 - prod_m (1 - phi_m(x))``, the regions' envelope: 1 at every carried point (each
    moves by the FAP's full value, as one sheet), each region's own fall-off at its edge, and
    never above 1 where the regions overlap.

    Parameters
    ----------
    regions : sequence of Region
        The FAP's own FDP's region first, then the carried points' regions.

    Returns
    -------
    vertices : (k,) int64
        The union of the regions' vertices, the first region's FDP vertex first.
    weights : (k,) float64
        ``E`` at those vertices, in (0, 1].
    """
    ids = np.unique(np.concatenate([np.asarray(r.vertices, np.int64) for r in regions]))
    phi = np.zeros((len(regions), len(ids)))
    for k, region in enumerate(regions):
        phi[k, np.searchsorted(ids, region.vertices)] = region.weights
    envelope = 1.0 - np.prod(1.0 - np.clip(phi, 0.0, 1.0), axis=0)
    first = int(regions[0].vertex)
    order = np.concatenate([[first], ids[ids != first]])
    return order, envelope[np.searchsorted(ids, order)]


#: Exponent of the inverse-distance (Shepard) share between the FDPs of one group. Around
#: another point of the group a share falls as the distance to that point to this power: the
#: higher, the narrower its valley against the mesh's edges beside the point (squared, a vertex
#: on a short edge beside MakeHuman's outer brow point stood still while those beyond moved);
#: the lower, the steeper the cusp at the point itself (0.5: points an edge apart pinned).
SHEPARD_POWER = 1.5
#: The least share of its own weight a FAP keeps in its group's valleys, at and around the
#: group's other points: the lips' inner and outer points are a millimetre apart, one edge on a
#: coarse mesh, and a point left wholly to its own FAP stood still beside its moving neighbours
#: when the other FAP moved alone. The cost: FAPs of one group set alike move those points up to
#: this much beyond their value.
SHEPARD_FLOOR = 0.1


def blend_group(regions: Sequence) -> list[np.ndarray]:
    """Smooth weights for the regions of FDPs moved the same way (one unit, one direction).

    Played as they are, two such regions add up where they overlap (lips joined by triangles:
    2.4 and 8.3 a millimetre apart move the corner twice as far as either FAP says). Zeroing
    each FDP's vertex in the others' regions stops that but leaves dimples, a vertex still while
    its neighbours move. Here each region's weight is shared out instead (Shepard's inverse
    distance weighting, inside the regions' envelope):

    ``W_k(x) = E(x) * s_k(x) / sum_m s_m(x)``, ``s_m = phi_m / d_m ** SHEPARD_POWER``,
    ``E = 1 - prod_m (1 - phi_m)``,

    with ``phi_m`` a region's own weight (its fall-off, barriers and side fade) and ``d_m`` the
    geodesic distance to its FDP. So ``W_k`` is exactly 1 at FDP k (any combination of the
    group's FAPs moves each point by its own value but for the floor below), the group's
    weights never sum above ``E <= 1`` but for the floor, and each weight is a smooth function
    of the distances: around another point of the group it has a valley as wide as the points
    are apart, not a single vertex held still. Where that valley is one edge wide (the lips'
    inner and outer points on a coarse mesh), a FAP keeps :data:`SHEPARD_FLOOR` of its own
    weight in its partner's valley (:func:`partner_floor`): equal values then move those
    points at most that share beyond their value.

    Parameters
    ----------
    regions : sequence of Region
        The group's regions (``vertices``, ``distances``, ``weights``, FDP ``vertex`` first).

    Returns
    -------
    list of (k_i,) float64
        The new weight of each region's vertices, in its own order.
    """
    if len(regions) == 1:
        return [np.asarray(regions[0].weights, float)]
    ids = np.unique(np.concatenate([np.asarray(r.vertices, np.int64) for r in regions]))
    n = len(ids)
    phi = np.zeros((len(regions), n))
    dist = np.full((len(regions), n), np.inf)
    for k, region in enumerate(regions):
        at = np.searchsorted(ids, region.vertices)
        phi[k, at] = region.weights
        dist[k, at] = region.distances
    at_fdp = dist <= 0.0  # an FDP's own vertex (and its welded copies)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = phi / np.where(at_fdp, 1.0, dist) ** SHEPARD_POWER
    owned = at_fdp.any(axis=0)
    share[:, owned] = at_fdp[:, owned].astype(float)
    total = share.sum(axis=0)
    share = np.divide(share, total, out=np.zeros_like(share), where=total > 0)
    envelope = 1.0 - np.prod(1.0 - np.clip(phi, 0.0, 1.0), axis=0)
    blended = share * envelope
    # Two of the group's points on one vertex are one point: each FAP moves it fully.
    blended[:, owned] = at_fdp[:, owned].astype(float)
    floor = partner_floor(phi, dist, at_fdp)
    blended = np.where(floor > blended, floor, blended)
    return [blended[k, np.searchsorted(ids, r.vertices)] for k, r in enumerate(regions)]


def partner_floor(phi: np.ndarray, dist: np.ndarray, at_fdp: np.ndarray) -> np.ndarray:
    """The least weight of each FAP in its partner's valley (:func:`blend_group`), ``(g, n)``.

    A FAP's partner is the group's point nearest its own (the inner lip point's outer twin).
    Where a vertex is nearer the partner than the FAP's own point, the FAP keeps
    :data:`SHEPARD_FLOOR` of its own weight ``phi``; the floors at a vertex are scaled to sum to
    at most :data:`SHEPARD_FLOOR`.

    Parameters
    ----------
    phi : (g, n) float
        Each region's own weight on the group's vertices.
    dist : (g, n) float
        Geodesic distance to each region's FDP (inf outside it), mesh units.
    at_fdp : (g, n) bool
        Each region's FDP vertex (and its welded copies).

    Returns
    -------
    (g, n) float64
    """
    g = len(phi)
    floor = np.zeros_like(phi, dtype=float)
    for k in range(g):
        apart = [dist[k, at_fdp[m]].min() if m != k and at_fdp[m].any() else np.inf
                 for m in range(g)]
        partner = int(np.argmin(apart))
        if not np.isfinite(apart[partner]):
            continue
        valley = dist[partner] < dist[k]
        floor[k, valley] = SHEPARD_FLOOR * np.clip(phi[k, valley], 0.0, 1.0)
    total = floor.sum(axis=0)
    return floor * np.minimum(1.0, SHEPARD_FLOOR / np.maximum(total, 1e-30))


def groups_of(faps: Collection[int]) -> list[list[int]]:
    """The FAPs that move their points the same way: one unit and one Table C-1 direction."""
    groups: dict[tuple, list[int]] = {}
    for fap in sorted(faps):
        _, unit, direction = translation_faps()[fap]
        groups.setdefault((unit, direction), []).append(fap)
    return list(groups.values())


def blend_weights(tables: Mapping, fdp_vertex: Mapping[str, int], n_vertices: int,
                  vertices: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per-table scale factors that make overlapping regions blend instead of adding up.

    The paper's motion factors (direction x weight) are kept in the rig; played as they are,
    two regions that move the same way add up where they overlap. On lips joined by triangles
    the inner and outer lip points (2.4 and 8.3, 2.2 and 8.1...) sit a millimetre apart, and a
    joy frame, which sets both FAPs of each pair alike, moves the mouth corner twice as far as
    either FAP says. So, for the tables that share a unit and a direction (a "group"):

    * each FAP-driven FDP's own vertex is moved by its own FAPs only (factor 0 in every other
      table), so every driven FDP moves exactly ``value x FAPU / 1024`` along its directions,
      as the paper has it;
    * elsewhere, where the group's weights sum to more than 1, each is divided by the sum, so
      equal values move the overlap by that value, not by its multiple.

    Parameters
    ----------
    tables : mapping of str to dict
        The rig's ``"facedeftables"`` (``"unit"``, ``"fdp"``, ``"vertices"``, ``"motion"``).
    fdp_vertex : mapping of str to int
        Each labelled FDP's vertex.
    n_vertices : int
    vertices : (n, 3) float, optional
        Neutral positions. When given, a vertex at exactly an FDP vertex's position (a copy of
        it in a welded triangle soup, :func:`autofdp.io.mesh.check_surface`) counts as that
        FDP's vertex, so that the copies move as one.

    Returns
    -------
    dict of str to (k,) float
        For each table key, the factor of each of its rows, in (0, 1].
    """
    directions = {fap: direction for fap, (_, _, direction) in translation_faps().items()}
    groups: dict[tuple, list[str]] = {}
    for key, table in tables.items():
        group = (table.get("unit"), directions.get(int(key), (0.0, 0.0, 0.0)))
        groups.setdefault(group, []).append(key)
    owners = {fdp_vertex[t["fdp"]]: t["fdp"] for t in tables.values() if t.get("fdp") in fdp_vertex}
    owner_ids = np.fromiter(owners, np.int64, len(owners))
    # own[i]: the FDP vertex standing for vertex i (itself, or the FDP vertex it is a copy of)
    own_of = np.arange(n_vertices)
    if vertices is not None and len(owner_ids) and tables:
        ids = np.unique(np.concatenate([np.asarray(t["vertices"], np.int64)
                                        for t in tables.values()] + [owner_ids]))
        _, group = np.unique(np.asarray(vertices, float)[ids], axis=0, return_inverse=True)
        group = group.ravel()
        head = np.full(group.max() + 1, -1, np.int64)
        is_owner = np.isin(ids, owner_ids)
        head[group[is_owner]] = ids[is_owner]
        copy = head[group] >= 0
        own_of[ids[copy]] = head[group[copy]]
    factors: dict[str, np.ndarray] = {}
    for keys in groups.values():
        total = np.zeros(n_vertices)
        weights = {}
        for key in keys:
            ids = np.asarray(tables[key]["vertices"], np.int64)
            w = np.linalg.norm(np.asarray(tables[key]["motion"], float), axis=1)
            weights[key] = (ids, w)
            np.add.at(total, ids, w)
        for key in keys:
            ids, w = weights[key]
            factor = 1.0 / np.maximum(1.0, total[ids])
            own = fdp_vertex.get(tables[key].get("fdp"), -1)
            anchored = np.isin(own_of[ids], owner_ids)
            factor[anchored] = 0.0
            mine = own_of[ids] == own
            factor[mine] = 1.0 / np.maximum(w[mine], 1e-12)  # the FDP row moves by exactly 1
            factors[key] = factor
    return factors
