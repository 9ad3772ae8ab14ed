"""The rig's animation entries: regions, FaceDefTables and rotations, built and serialised.

:func:`animation_data` makes every entry of a labelled rig; :func:`rebuild_fdp` remakes one FDP's
(the review window), leaving the others the rig's own objects so they serialise byte-identically.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Collection, Mapping

import numpy as np
import scipy.sparse as sp

from autofdp.geometry.components import neighbour_mean
from autofdp.rig import facedeftable, rotations
from autofdp.rig.falloff import DEFAULT_FALLOFF
from autofdp.rig.regions import Barrier, Region, RegionBuilder

# -- rig serialisation --------------------------------------------------------------------------

def round_sig(values: np.ndarray, scale: float, digits: int = 6) -> list:
    """Round to ``digits`` significant digits of ``scale`` (fixed decimals), as nested lists."""
    scale = abs(scale) or 1.0
    decimals = max(0, digits - 1 - int(np.floor(np.log10(scale))))
    return np.round(np.asarray(values, float), decimals).tolist()


#: What the rig's tables hold. 1 (no ``motion_model`` key: rigs made before it): the paper's
#: motion factors, blended when played (:func:`autofdp.rig.facedeftable.blend_weights`). 2: the
#: blended fields themselves (:func:`autofdp.rig.facedeftable.blend_group`), played as stored.
MOTION_MODEL = 2


#: A separate part rides on the skin when some vertex of it is within this distance of the
#: skin (ES0): lashes and eye films along the lids (MakeHuman's eyelash helpers float up to
#: 0.08 ES0 off the lid), brows made as their own meshes.
ATTACH_REACH = 0.1


def attached_parts(builder: RegionBuilder, rots: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of the separate parts that ride on the skin, and the skin vertex each follows.

    The skin is the part holding most FDP vertices. A part rides on it when it comes within
    :data:`ATTACH_REACH` of it and is neither an eyeball (its own rotations) nor inside the
    mouth (teeth, gums and tongue: the skull's, or the jaw's when the jaw carries them). Each of
    its vertices then moves as the nearest skin vertex does, in every table and rotation (a
    vertex farther than the reach, as the skin where the part is rooted).

    Returns
    -------
    part_vertices : (a,) int64
    skin_vertices : (a,) int64
        The skin vertex each follows.
    """
    from scipy.spatial import cKDTree

    labels = rotations.components(builder)
    used = np.zeros(len(builder.vertices), bool)
    used[np.asarray(builder.solver.faces).ravel()] = True
    fdp = builder.rig["fdp"]
    owned = [builder.fdp_vertex(i) for i in fdp if not fdp[i].get("interior")]
    skin = np.bincount(labels[owned]).argmax()
    skin_ids = np.flatnonzero((labels == skin) & used)
    reach = ATTACH_REACH * builder.fapu["ES0"]
    tree = cKDTree(builder.vertices[skin_ids])
    candidates = np.flatnonzero((labels != skin) & used)
    if len(candidates) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dist, nearest = tree.query(builder.vertices[candidates])
    # Parts already moved as wholes: eyeballs (23-26) and what the jaw carries (3).
    taken = np.zeros(len(builder.vertices), bool)
    for key, entry in rots.items():
        if key != "notes" and entry.get("kind") in ("eyeball", "jaw"):
            ids = np.asarray(entry["vertices"], np.int64)
            taken[ids[labels[ids] != skin]] = True
    part_of = labels[candidates]
    close = np.zeros(labels.max() + 1, bool)
    close[np.unique(part_of[dist <= reach])] = True
    blocked = np.zeros(labels.max() + 1, bool)
    blocked[np.unique(labels[taken])] = True
    blocked[rotations.mouth_parts(builder, labels, skin)] = True
    keep = close[part_of] & ~blocked[part_of]
    # A part's vertex far from the skin (a lash's tip) follows the skin where the part is
    # rooted, the skin vertex of the nearest of the part's own vertices that touch the skin: the
    # tip's own nearest skin vertex can be on the other lid, and the lash would be torn in two.
    anchor = skin_ids[nearest]
    rooted = dist <= reach
    for part in np.unique(part_of[keep]):
        members = np.flatnonzero(keep & (part_of == part))
        roots = members[rooted[members]]
        loose = members[~rooted[members]]
        if len(roots) and len(loose):
            _, j = cKDTree(builder.vertices[candidates[roots]]).query(
                builder.vertices[candidates[loose]])
            anchor[loose] = anchor[roots[j]]
    return candidates[keep].astype(np.int64), anchor[keep].astype(np.int64)


#: Rounds of averaging over each attached part's own edges (:func:`part_follow_matrix`).
PART_SMOOTHING = 8


def part_follow_matrix(parts: np.ndarray, skin: np.ndarray, faces: np.ndarray,
                       n_vertices: int) -> sp.csr_matrix:
    """How each attached part vertex follows the skin: ``(a, n)``, rows summing to 1.

    Each vertex starts on its own skin vertex (:func:`attached_parts`), then takes the mean
    of its and its neighbours' shares, over the part's own edges, :data:`PART_SMOOTHING`
    times. The skin under a part is not smooth where two features meet: at an eye's corners
    the nearest skin vertex of one lash is on the closing top lid, that of the next on the
    still bottom lid, and copied one to one the lash strip folded into spikes at every blink.
    Averaged along the part, the strip bends as one piece from the lid to the corner.

    Parameters
    ----------
    parts : (a,) int
        Part vertex ids, file order.
    skin : (a,) int
        The skin vertex each starts on.
    faces : (m, 3) int
        Triangles, file order (the part's edges are read from them).
    n_vertices : int

    Returns
    -------
    csr_matrix, (a, n) float64
    """
    a = len(parts)
    start = sp.csr_matrix((np.ones(a), (np.arange(a), skin)), shape=(a, n_vertices))
    if a == 0:
        return start
    step = neighbour_mean(faces, parts, n_vertices)
    follow = start
    for _ in range(PART_SMOOTHING):
        follow = (step @ follow).tocsr()
    return follow


def _followed(follow: sp.csr_matrix, vertices: np.ndarray, factors: np.ndarray, n: int
              ) -> np.ndarray:
    """``(a, 3)``: each part vertex's mean of the rows ``factors`` (k, 3) of ``vertices``."""
    rows = np.repeat(vertices, 3)
    columns = np.tile(np.arange(3), len(vertices))
    full = sp.csr_matrix((np.asarray(factors, float).ravel(), (rows, columns)), shape=(n, 3))
    return np.asarray((follow @ full).todense())


def carry_attached_parts(tables: Mapping[int, facedeftable.FaceDefTable], rots: dict,
                         parts: np.ndarray, follow: sp.csr_matrix) -> None:
    """Give each attached part vertex the skin's rows it follows, averaged (in place).

    ``follow`` is :func:`part_follow_matrix`'s: a part vertex's motion factors (tables) and
    lid weights (rotations) are the mean of its skin vertices' by those shares.

    Parameters
    ----------
    tables : mapping of int to FaceDefTable
        Changed in place: each gains the rows of the part vertices its skin rows reach.
    rots : dict
        The rotations; the lids' entries gain the part vertices' weights.
    parts : (a,) int
        Part vertex ids, file order.
    follow : csr_matrix, (a, n)
        :func:`part_follow_matrix`.
    """
    if len(parts) == 0:
        return
    n = follow.shape[1]
    for table in tables.values():
        # A part vertex the skin's region already reached (an FDP placed on the part) follows
        # the skin like the rest of its part, in one row: two rows would move it twice.
        own = ~np.isin(table.vertices, parts)
        table.vertices, table.motion = table.vertices[own], table.motion[own]
        if table.motion_negative is not None:
            table.motion_negative = table.motion_negative[own]
        if table.motion_above is not None:
            table.motion_above = table.motion_above[own]
        motion = _followed(follow, table.vertices, table.motion, n)
        take = np.abs(motion).sum(axis=1) > 0
        if table.motion_negative is not None:
            negative = _followed(follow, table.vertices, table.motion_negative, n)
            take |= np.abs(negative).sum(axis=1) > 0
            table.motion_negative = np.concatenate([table.motion_negative, negative[take]])
        if table.motion_above is not None:
            above = _followed(follow, table.vertices, table.motion_above, n)
            take |= np.abs(above).sum(axis=1) > 0
            table.motion_above = np.concatenate([table.motion_above, above[take]])
        table.vertices = np.concatenate([table.vertices, parts[take]])
        table.motion = np.concatenate([table.motion, motion[take]])
    for key, entry in rots.items():
        if key == "notes" or entry.get("kind") not in ("lid",):
            continue
        ids = np.asarray(entry["vertices"], np.int64)
        kept = np.asarray(entry["weights"], float)
        own = ~np.isin(ids, parts)
        ids, kept = ids[own], kept[own]
        full = np.zeros(n)
        full[ids] = kept
        weights = follow @ full
        take = weights > 0
        entry["vertices"] = np.concatenate([ids, parts[take]])
        entry["weights"] = np.concatenate([kept, weights[take]])


#: The FAPs that move the whole lower jaw, when it turns about a hinge: thrust and shift.
JAW_TRANSLATIONS = (14, 15)


def jaw_carries(tables: dict, rots: Mapping, frame) -> None:
    """Thrust (14) and shift (15) move what the jaw rotation carries (in place).

    A jaw pushed forward or to the side moves as one bone: the chin, the lower lip, the jaw
    line and the lower teeth together, weighted as the hinge rotation weights them, not a round
    region about the chin.
    """
    jaw = rots.get("3")
    if jaw is None:
        return
    ids = np.asarray(jaw["vertices"], np.int64)
    weights = np.round(np.asarray(jaw["weights"], float), 6)  # as the rig stores them
    for fap in JAW_TRANSLATIONS:
        if fap not in tables:
            continue
        _, _, direction = facedeftable.translation_faps()[fap]
        axis = frame.to_mesh_direction(np.array(direction, float))
        axis = axis / np.linalg.norm(axis)
        table = tables[fap]
        table.vertices = ids.copy()
        table.motion = weights[:, None] * axis[None, :]


#: Eyeball-moving FAPs: thrust (27, 28) and pupil (29, 30) -> the gaze rotation whose eyeball
#: they move.
EYEBALL_FAPS = {27: "23", 28: "24", 29: "23", 30: "24"}
#: A pupil's radius at rest and the iris's, in IRISD0 (an adult's 4 mm and 12 mm over the
#: ~12 mm the lids open).
PUPIL_RADIUS = 1.0 / 6.0
IRIS_RADIUS = 0.5


def eyeball_tables(tables: dict, rots: Mapping, rig: Mapping, vertices: np.ndarray) -> None:
    """Thrust (27, 28) moves the whole eyeball; dilate (29, 30) scales its pupil (in place).

    Where the rig found the eyeball (its gaze rotation's vertices, both shells), thrust moves
    all of it along Table C-1's z as one body instead of a fall-off region about the pupil,
    and dilate_pupil, which Table C-1 gives no direction, widens the pupil about its centre:
    the vertices within :data:`IRIS_RADIUS` of the pupil's axis move away from it, those within
    :data:`PUPIL_RADIUS` in proportion to their distance (the pupil scales; its rim moves by
    half the value, in IRISD, so its diameter grows by the value), fading linearly to the
    iris's rim, which stays. Without an eyeball, thrust keeps its region's table and dilate has
    none.
    """
    frame_axes = np.array([rig["frame"][k] for k in ("x", "y", "z")], float)
    irisd0 = float(rig["fapu"]["IRISD0"])
    for fap, gaze in EYEBALL_FAPS.items():
        eye = rots.get(gaze)
        pupil = "3.5" if fap % 2 else "3.6"
        if eye is None or pupil not in rig["fdp"]:
            continue
        ids = np.asarray(eye["vertices"], np.int64)
        if fap in (27, 28):
            if fap not in tables:
                continue
            _, _, direction = facedeftable.translation_faps()[fap]
            axis = np.asarray(direction, float) @ frame_axes
            tables[fap].vertices = ids.copy()
            tables[fap].motion = np.tile(axis / np.linalg.norm(axis), (len(ids), 1))
            continue
        center = np.asarray(eye["center"], float)
        look = vertices[int(rig["fdp"][pupil]["vertex"])] - center
        look = look / max(float(np.linalg.norm(look)), 1e-30)
        rel = vertices[ids] - center
        ahead = rel @ look
        radial = rel - ahead[:, None] * look
        rho = np.linalg.norm(radial, axis=1)
        rho_p, rho_i = PUPIL_RADIUS * irisd0, IRIS_RADIUS * irisd0
        share = np.where(rho < rho_p, rho / rho_p, (rho_i - rho) / (rho_i - rho_p))
        # share > 1e-6: a vertex on the iris's rim (MediaPipe's iris is its rim and centre)
        # moves nothing, whichever way the rounding of a stored centre puts it
        keep = (ahead > 0) & (rho > 0) & (rho < rho_i) & (share > 1e-6)
        if not keep.any():
            continue
        motion = 0.5 * share[keep, None] * radial[keep] / rho[keep, None]
        tables[fap] = facedeftable.FaceDefTable(fap=fap, unit="IRISD", fdp=pupil,
                                                vertices=ids[keep].copy(), motion=motion)


def stored_region(fdp: str, entry: Mapping) -> Region:
    """A :class:`Region` back from the rig's ``"regions"`` entry (rounded as stored)."""
    return Region(fdp=fdp, vertex=int(entry["vertex"]), radius=float(entry["radius"]),
                  falloff=str(entry["falloff"]),
                  vertices=np.asarray(entry["vertices"], np.int64),
                  distances=np.asarray(entry["distances"], float),
                  weights=np.asarray(entry["weights"], float))


def region_entry(region: Region, scale: float) -> dict:
    """The rig's ``"regions"`` entry of one region (JSON-ready; distances to 6 digits of scale)."""
    return {
        "vertex": int(region.vertex),
        "radius": round_sig(np.array(region.radius), scale),
        "falloff": region.falloff,
        "vertices": region.vertices.tolist(),
        "distances": round_sig(region.distances, scale),
        "weights": np.round(region.weights, 6).tolist(),
    }


def table_entry(table: facedeftable.FaceDefTable) -> dict:
    """The rig's ``"facedeftables"`` entry of one table (motion rounded to 1e-6)."""
    entry = {
        "unit": table.unit,
        "fdp": table.fdp,
        "vertices": table.vertices.tolist(),
        "motion": (np.round(table.motion, 6) + 0.0).tolist(),
    }
    if table.motion_negative is not None:
        entry["motion_negative"] = (np.round(table.motion_negative, 6) + 0.0).tolist()
    if table.motion_above is not None:
        entry["interval_border"] = float(table.border)
        entry["motion_above"] = (np.round(table.motion_above, 6) + 0.0).tolist()
    return entry


def animation_data(vertices: np.ndarray, faces: np.ndarray, rig: Mapping, *,
                   falloff: str = DEFAULT_FALLOFF, barriers: bool = True,
                   jaw: str = rotations.DEFAULT_JAW,
                   progress: Callable[[int, int], None] | None = None,
                   builder: RegionBuilder | None = None) -> dict:
    """The rig's ``"regions"``, ``"facedeftables"`` and ``"rotations"`` entries.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh coordinates, file order.
    faces : (m, 3) int
        Triangles.
    rig : dict
        A labelled rig (``"fdp"``, ``"frame"``, ``"fapu"``).
    falloff, barriers : see :class:`RegionBuilder`.
    jaw : str
        ``"rotation"`` (FAP 3 rotates the jaw about its hinge) or ``"translation"`` (the paper:
        FAP 3 is a FaceDefTable of the chin region); see :mod:`autofdp.rig.rotations`.
    progress : callable, optional
        ``(done, total)`` per region.
    builder : RegionBuilder, optional
        Reuse a builder (the review GUI keeps one for :func:`rebuild_fdp`).

    Returns
    -------
    dict
        ``{"regions": {fdp: ...}, "facedeftables": {"3": ...}, "rotations": {"23": ...},
        "animation_notes": {"eyeballs": str, "head": str, "jaw": str}}``, lists and floats only.
    """
    if builder is None:
        builder = RegionBuilder(vertices, faces, rig, falloff=falloff, barriers=barriers)
    regions = builder.build_all(progress)
    rots = rotations.build_rotations(builder.vertices, builder.solver.faces, rig, regions,
                                     jaw=jaw, builder=builder)
    scale = float(rig["fapu"]["ES0"])
    entries = {k: region_entry(r, scale) for k, r in regions.items()}
    # The tables are made from the regions as the rig stores them (rounded), as rebuild_fdp
    # makes them again: a table nothing changed comes out byte-identical.
    stored = {k: stored_region(k, e) for k, e in entries.items()}
    carried = carry_parts(builder, rots)
    carried(None, rots)
    tables = make_tables(builder, rig, stored, rots, carried)
    notes = rots.pop("notes", {})
    notes.update(builder.notes)
    return {
        "motion_model": MOTION_MODEL,
        "regions": entries,
        "facedeftables": {str(k): table_entry(t) for k, t in sorted(tables.items())},
        "rotations": rotations_entry(rots, scale),
        "animation_notes": dict(notes),
    }


def carry_parts(builder: RegionBuilder, rots: Mapping):
    """``carry(tables, rotations)``: gives the parts riding on the skin their skin's motion.

    The attached parts are found once (:func:`attached_parts`, from the eyeball and jaw
    rotations); the function it returns applies them to freshly built tables or rotations.
    """
    parts, skin = attached_parts(builder, rots)
    follow = part_follow_matrix(parts, skin, np.asarray(builder.solver.faces, np.int64),
                                len(builder.vertices))

    def carry(tables: Mapping | None, fresh_rotations: Mapping | None) -> None:
        carry_attached_parts(tables or {}, fresh_rotations or {}, parts, follow)

    return carry


#: The FAPs that slide one lip along the other: the jaw's thrust and shift, the lips' pushes.
SLIDING_FAPS = (14, 15, 16, 17)
#: The share of the driven lip's slide that the other lip's edge takes where the two touch.
LIP_DRAG = 0.3


def sticky_lips(tables: Mapping[int, facedeftable.FaceDefTable], lips: Barrier,
                rep: np.ndarray | None = None) -> None:
    """Where the lips are joined by triangles, a sliding lip drags the other's edge (in place).

    A mesh with a closed mouth (the MediaPipe face, the bundled face) joins the lips' edges by
    the triangles the cut separates (``lips.cut_edges``: an upper-lip vertex and the lower-lip
    vertex it touches). A closed mouth's lips are in contact: when the jaw thrusts or shifts or
    one lip is pushed forward, the other's edge goes :data:`LIP_DRAG` of the way with it, not
    none (a still row beside a moving one), while the driven lip moves as its table says. Lips
    that part (opening, raising, lowering) pull apart and drag nothing.

    Parameters
    ----------
    tables : mapping of int to FaceDefTable
        The rig's tables, changed in place (:data:`SLIDING_FAPS` only).
    lips : Barrier
        The lips' barrier (its ``cut_edges``: an upper-lip vertex and the lower-lip vertex it
        is joined to, file order).
    rep : (n,) int, optional
        Each file vertex's welded representative (``GeodesicSolver.rep``): the cut joins
        representatives, and every copy of a dragged vertex goes with it (a triangle soup).
    """
    if len(lips.cut_edges) == 0:
        return
    upper, lower = lips.cut_edges[:, 0], lips.cut_edges[:, 1]
    n = int(max(upper.max(), lower.max())) + 1
    for fap in SLIDING_FAPS:
        table = tables.get(fap)
        if table is None:
            continue
        size = max(n, int(table.vertices.max()) + 1)
        motion = np.zeros((size, 3))
        motion[table.vertices] = table.motion
        drag = np.zeros((size, 3))
        count = np.zeros(size)
        for mine, other in ((upper, lower), (lower, upper)):
            np.add.at(drag, mine, motion[other])
            np.add.at(count, mine, 1.0)
        touched = np.flatnonzero(count > 0)
        drag = LIP_DRAG * drag[touched] / count[touched, None]
        larger = np.linalg.norm(drag, axis=1) > np.linalg.norm(motion[touched], axis=1)
        moved = touched[larger]
        if len(moved) == 0:
            continue
        motion[moved] = drag[larger]
        if rep is not None:
            copies = np.flatnonzero(np.isin(rep, moved) & (np.arange(len(rep)) != rep))
            if len(copies):
                size = max(size, int(copies.max()) + 1)
                motion = np.concatenate([motion, np.zeros((size - len(motion), 3))])
                motion[copies] = motion[rep[copies]]
                moved = np.concatenate([moved, copies])
        new = np.setdiff1d(moved, table.vertices)
        table.vertices = np.concatenate([table.vertices, new])
        table.motion = motion[table.vertices]


def make_tables(builder: RegionBuilder, rig: Mapping, regions: Mapping, rots: Mapping,
                carry) -> dict[int, facedeftable.FaceDefTable]:
    """Every FaceDefTable from the (stored) regions: blended, the jaw's bone, carried parts.

    A FAP played as a rotation (the jaw, the lids) has no table.
    """
    exclude = {int(k) for k in rots if k != "notes"}
    tables = facedeftable.build_tables(regions, rig, exclude=exclude, normals=builder.normals)
    jaw_carries(tables, rots, builder.frame)
    for barrier in builder.barriers:
        if barrier.name == "lips":
            sticky_lips(tables, barrier, builder.solver.rep)
    lowered_lip_slides(tables, builder.face_coords, builder.frame, builder.fapu)
    lips_roll_in(tables, builder.face_coords, builder.normals @ builder.frame.axes[2],
                 builder.frame,
                 {f: builder.fdp_vertex(f) for f in LIP_ROLL_POINTS if f in rig["fdp"]})
    eyeball_tables(tables, rots, rig, builder.vertices)
    brows_spread_above(tables, builder, rig)
    blink_draws_lower_lid(tables, rots, builder.frame, builder.fapu,
                          builder.labels == builder.skin, shut_eyes(rig))
    lids_open_wider(tables, rots, builder, rig, regions, shut_eyes(rig))
    carry(tables, None)
    return tables


#: The brows' raises (31-36), and the value (ENS0/1024) past which a raise drags the forehead
#: skin to the hairline: the brow's own soft tissue takes a small raise, a larger one pulls the
#: frontalis' whole sheet. Beyond it the raise's region reaches :data:`BROW_SHEET_UP` times its
#: radius up. (Chosen on VREng's surprise on MakeHuman's head, where the region alone bunched
#: the skin into one ridge, and ARKit's browInnerUp, which a lower border spreads past the
#: artists' raise: docs/notes/motion.md.)
BROW_RAISES, BROW_SHEET_BORDER, BROW_SHEET_UP = (31, 32, 33, 34, 35, 36), 200.0, 3.0


def brows_spread_above(tables: dict, builder: RegionBuilder, rig: Mapping) -> None:
    """The brows' raises get an interval above :data:`BROW_SHEET_BORDER` (in place).

    Above the border each raise moves the forehead as its region grown
    :data:`BROW_SHEET_UP` times its radius up would, blended over the raises as the tables are
    (:func:`autofdp.rig.facedeftable.build_tables`): a large raise's fade spans the forehead
    instead of bunching the skin where the brow's region ends.
    """
    raises = [fap for fap in BROW_RAISES if fap in tables]
    fdps = {fap: tables[fap].fdp for fap in raises}
    if not raises or not all(f in rig["fdp"] for f in fdps.values()):
        return
    regions = {fdp: builder.build(fdp, up=BROW_SHEET_UP) for fdp in fdps.values()}
    exclude = set(facedeftable.translation_faps()) - set(raises)
    wide = facedeftable.build_tables(regions, rig, exclude=exclude, normals=builder.normals)
    for fap in raises:
        if fap not in wide:
            continue
        table, sheet = tables[fap], wide[fap]
        ids = np.concatenate([table.vertices, np.setdiff1d(sheet.vertices, table.vertices)])
        motion = np.zeros((len(ids), 3))
        motion[:len(table.vertices)] = table.motion
        above = np.zeros((len(ids), 3))
        above[_positions(ids, sheet.vertices)] = sheet.motion
        negative = None
        if table.motion_negative is not None:
            negative = np.zeros((len(ids), 3))
            negative[:len(table.vertices)] = table.motion_negative
        tables[fap] = facedeftable.FaceDefTable(
            fap=fap, unit=table.unit, fdp=table.fdp, vertices=ids, motion=motion,
            motion_negative=negative, motion_above=above, border=BROW_SHEET_BORDER)


def _positions(ids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Index in ``ids`` of each of ``wanted`` (all present, ``ids`` without repeats)."""
    order = np.argsort(ids)
    return order[np.searchsorted(ids, wanted, sorter=order)]


#: The lower lip's FAPs (raise_b_*: up is positive), whose negative values lower the lip.
LOWER_LIP_FAPS = (5, 10, 11, 52, 57, 58)
#: A lowered lower lip slides back, round the lower teeth's curved front, by this share of its
#: drop, and outward, along the depressor's fibres (down and out to the jaw), by this one; a
#: raised lip is pushed up by the mentalis and does neither (the tables' second interval).
LOWER_LIP_BACK, LOWER_LIP_OUT = 0.5, 0.2
#: Beyond this distance from the midline (MW0) the outward slide is whole; nearer, a ramp.
LOWER_LIP_OUT_RAMP = 0.25


def lowered_lip_slides(tables: Mapping[int, facedeftable.FaceDefTable], face: np.ndarray,
                       frame, fapu: Mapping[str, float]) -> None:
    """The lower lip's tables get a second interval: lowered, the lip also slides back and out.

    Parameters
    ----------
    tables : mapping of int to FaceDefTable
        Changed in place (:data:`LOWER_LIP_FAPS`).
    face : (n, 3) float
        Vertex positions in the face frame (x: to the face's left).
    frame : FaceFrame
        Its ``axes`` (rows x, y, z, mesh coordinates).
    fapu : mapping
        The face's FAPU (``MW0``).
    """
    x_axis, y_axis, z_axis = (np.asarray(a, float) for a in frame.axes)
    ramp = LOWER_LIP_OUT_RAMP * fapu["MW0"]
    for fap in LOWER_LIP_FAPS:
        table = tables.get(fap)
        if table is None:
            continue
        drop = np.abs(table.motion @ y_axis)[:, None]
        out = np.clip(face[table.vertices, 0] / ramp, -1.0, 1.0)[:, None] * x_axis
        # motion_negative times a negative value: the drop (the table's own direction) plus
        # these two, back (-z) and out, each in proportion to the drop.
        table.motion_negative = table.motion + drop * (LOWER_LIP_BACK * z_axis
                                                       - LOWER_LIP_OUT * out)


#: The lip push (Table C-1: +z, forward) whose negative values pull the lip back against the
#: teeth and roll it in, with the lip's inner (contact line) and outer (vermilion border)
#: midpoints: the lower lip only (the upper lip's push 17 keeps one interval: docs/notes/motion.md).
LIP_ROLLS = ((16, "2.3", "8.2"),)
LIP_ROLL_POINTS = ("2.3", "8.2")


def lips_roll_in(tables: Mapping[int, facedeftable.FaceDefTable], face: np.ndarray,
                 facing: np.ndarray, frame, fdp_vertex: Mapping[str, int]) -> None:
    """The pushes of :data:`LIP_ROLLS` get a second interval: pulled back, the lip rolls in.

    A lip cannot go straight back through the teeth behind it: its body turns about a line
    along the lip one vermilion height beyond its vermilion border (the lip's root), so the
    contact line goes back over the teeth's edge, the vermilion turns inward, and the skin
    beyond the border comes forward. The roll's lever is the height above (below) that line in
    units of the contact line's, clipped to [-1, 1] and faded to 0 another height beyond it,
    times the push's own weight, so the FDP's row keeps Table C-1's direction exactly. The
    turn's other component (up or down, by depth against the contact line's, clipped to [-1,
    1]) fades to 0 over the same height beyond the line; the lip's lining (facing back) goes
    straight back with the contact line.

    Parameters
    ----------
    tables : mapping of int to FaceDefTable
        Changed in place (:data:`LIP_ROLLS`).
    face : (n, 3) float
        Vertex positions in the face frame.
    facing : (n,) float
        Each vertex normal's component along the face's z (forward): the lining faces back.
    frame : FaceFrame
        Its ``axes`` (rows x, y, z, mesh coordinates).
    fdp_vertex : mapping of str to int
        Vertex of each of :data:`LIP_ROLL_POINTS` that is labelled.
    """
    y_axis, z_axis = (np.asarray(a, float) for a in frame.axes[1:])
    for fap, inner, outer in LIP_ROLLS:
        table = tables.get(fap)
        if table is None or inner not in fdp_vertex or outer not in fdp_vertex:
            continue
        p_in, p_out = face[fdp_vertex[inner]], face[fdp_vertex[outer]]
        height = p_in[1] - p_out[1]  # > 0 on the lower lip, < 0 on the upper
        if abs(height) < 1e-9:
            continue
        root = p_out[1] - height
        weight = table.motion @ z_axis
        p = face[table.vertices]
        t = (p[:, 1] - root) / (p_in[1] - root)
        lever = np.where(t >= -1.0, np.minimum(t, 1.0), np.minimum(-(2.0 + t), 0.0))
        # The lip's inside (the mouth's lining, facing back) goes back with the contact line.
        behind = facing[table.vertices] < 0.0
        lever = np.where(behind, 1.0, lever)
        # The turn's other component fades with the lever below the line: the chin stays.
        lift = np.where(behind, 0.0, np.clip(-(p[:, 2] - p_in[2]) / (p_in[1] - root), -1.0, 1.0)
                        * np.clip(2.0 + t, 0.0, 1.0))
        table.motion_negative = weight[:, None] * (lever[:, None] * z_axis
                                                   + lift[:, None] * y_axis)


#: How far a blink draws the bottom lid toward the nose, in ES0 at full closure (FAP 19/20 =
#: 1024): the pretarsal orbicularis closing the top lid pulls the bottom one nasally by about a
#: millimetre or two. Opening the eye wider does not push it out (the second interval: 0).
BLINK_NASAL_DRIFT = 0.02


def shut_eyes(rig: Mapping) -> set[str]:
    """The pupils (3.5, 3.6) of eyes the labeller found shut or surfaced over (its note says so,
    as :func:`autofdp.label.to_rig.assemble_rig` reads it for the FAPU)."""
    return {p for p in ("3.5", "3.6") if "shut" in rig["fdp"].get(p, {}).get("note", "")}


def blink_draws_lower_lid(tables: dict, rots: Mapping, frame, fapu: Mapping[str, float],
                          skin: np.ndarray, shut: Collection[str] = ()) -> None:
    """Tables for FAP 19 and 20 on top of their lid rotations: the bottom lid drawn nasally.

    The bottom lid's field is its own lid rotation's (FAP 21/22: the margin, fading toward the
    cheek and past the corners) on the skin (``skin``, (n,) bool: the lashes and films on it
    are carried afterwards, as in every table); the top lid's FAP adds the drift for positive
    values only. An eye shut or surfaced over at rest (its pupil in ``shut``, see
    :func:`shut_eyes`) has nothing to close, and its bottom lid drawn alone sheared the seam
    where the lids meet: it gets no table.
    """
    x_axis = np.asarray(frame.axes[0], float)
    scale = BLINK_NASAL_DRIFT * fapu["ES0"] / fapu["IRISD0"]  # IRISD per unit of motion
    for fap, lower, side, pupil in ((19, "21", 1.0, "3.5"), (20, "22", -1.0, "3.6")):
        entry = rots.get(lower)
        if entry is None or str(fap) not in rots or pupil in shut:
            continue
        ids = np.asarray(entry["vertices"], np.int64)
        # as the rig stores them (rotations_entry), so that rebuild_fdp makes the same table
        weights = np.round(np.asarray(entry["weights"], float), 6)
        on_skin = skin[ids] & (weights > 0)
        ids, weights = ids[on_skin], weights[on_skin]
        motion = -side * scale * weights[:, None] * x_axis  # toward the midline
        tables[fap] = facedeftable.FaceDefTable(
            fap=fap, unit="IRISD", fdp=str(rots[str(fap)].get("fdp", "")), vertices=ids.copy(),
            motion=motion, motion_negative=np.zeros_like(motion))


#: The top lids' FAPs, their eye (:data:`autofdp.rig.rotations.LIDS`) and pupil.
TOP_LIDS = ((19, "left", "3.5"), (20, "right", "3.6"))


def lids_open_wider(tables: dict, rots: Mapping, builder: RegionBuilder, rig: Mapping,
                    regions: Mapping, shut: Collection[str] = ()) -> None:
    """FAP 19/20's tables get a second interval: opened wider, the top lid's fold goes up too.

    The lid's rotation has the closing lid's weights (:func:`rotations.top_lid_weights`: its
    reach and its lining); below 0 the table adds what the weights of
    :data:`rotations.LID_OPEN_REACH`, without the lining, turn on top of them (the lining's
    share taken back), linearised (``angle x weight x (axis x (p - centre))``: a widening
    turns the lid a few tenths of a radian, where the difference from the exact turn is a few
    hundredths of the lever). Positive values (closing) are unchanged; an eye shut at rest
    (``shut``) gets none.

    Parameters
    ----------
    tables : dict of int to FaceDefTable
        Changed in place: 19 and 20 gain (or get) the interval below 0.
    rots : mapping
        The rotations (the lids' centres, axes and rates).
    builder : RegionBuilder
        The mesh's builder.
    rig : dict
        The labelled rig.
    regions : mapping of str to Region
        The regions (the lid points' keep the weights to their barriers).
    shut : collection of str
        Pupils of eyes shut at rest (:func:`shut_eyes`).
    """
    skin = builder.labels == builder.skin
    irisd0 = builder.fapu["IRISD0"]
    for fap, side, pupil in TOP_LIDS:
        if str(fap) not in rots or pupil in shut or not rotations.lids_turn(builder, rig, side):
            continue
        # The rotation as the rig stores it (rounded), so that rebuild_fdp makes the same table.
        entry = rotations_entry({"lid": rots[str(fap)]}, float(rig["fapu"]["ES0"]))["lid"]
        closing = rotations.top_lid_weights(builder, rig, side, np.asarray(entry["center"], float),
                                            regions)
        opening = rotations.lid_weights(builder, rig, side, "upper", rotations.LID_OPEN_REACH,
                                        regions)
        # Where the closing lid's lining turns (more than the opening weights), the difference
        # is negative: the widened lid leaves its lining where it is.
        extra = np.where(skin, opening - closing, 0.0)
        ids = np.flatnonzero(np.abs(extra) > 1e-6)
        axis = np.asarray(entry["axis"], float)
        lever = np.cross(axis, builder.vertices[ids] - np.asarray(entry["center"], float))
        # Per unit of the FAP (IRISD0 / 1024), as the table's motion factors are.
        negative = (float(entry["radians_per_unit"]) * 1024.0 / irisd0) * extra[ids, None] * lever
        old = tables.get(fap)
        if old is None:
            tables[fap] = facedeftable.FaceDefTable(
                fap=fap, unit="IRISD", fdp=str(entry.get("fdp", "")), vertices=ids,
                motion=np.zeros_like(negative), motion_negative=negative)
            continue
        merged = np.concatenate([old.vertices, np.setdiff1d(ids, old.vertices)])
        motion = np.zeros((len(merged), 3))
        motion[:len(old.vertices)] = old.motion
        below = np.zeros((len(merged), 3))
        if old.motion_negative is not None:
            below[:len(old.vertices)] = old.motion_negative
        below[_positions(merged, ids)] += negative
        tables[fap] = facedeftable.FaceDefTable(
            fap=fap, unit=old.unit, fdp=old.fdp, vertices=merged, motion=motion,
            motion_negative=below)


def rebuild_fdp(builder: RegionBuilder, rig: Mapping, fdp_id: str,
                radius: float | None = None) -> dict:
    """Rebuild one FDP's region, the rotations it drives and the tables around it.

    The FDP's vertex is read from ``rig["fdp"]`` (it may have moved since the builder was made);
    the builder's barriers (cut lines) are kept. Every table is made again from the stored
    regions: those of the FDP's own FAPs, of the FAPs sharing its group and of the fields that
    clear it change; the rest come out byte-identical and are kept as the rig's own objects.

    Parameters
    ----------
    builder : RegionBuilder
        The builder of the rig's mesh.
    rig : dict
        The rig, with ``"regions"``, ``"facedeftables"`` and ``"rotations"`` entries.
    fdp_id : str
        Feature point to rebuild.
    radius : float, optional
        New radius, mesh units; default the one stored in the rig's region, else
        :func:`default_radius`.

    Returns
    -------
    dict
        New ``{"regions", "facedeftables", "rotations"}``: the unchanged entries are the rig's own
        objects, so they serialise byte-identically.
    """
    builder.rig = rig
    regions = dict(rig.get("regions", {}))
    tables = dict(rig.get("facedeftables", {}))
    rots = dict(rig.get("rotations", {}))
    if radius is None and fdp_id in regions:
        radius = float(regions[fdp_id]["radius"])
    if fdp_id not in rig["fdp"]:
        regions.pop(fdp_id, None)
        for fap in facedeftable.faps_of(fdp_id):
            tables.pop(str(fap), None)
        return {"regions": regions, "facedeftables": tables, "rotations": rots}
    region = builder.build(fdp_id, radius)
    scale = float(rig["fapu"]["ES0"])
    regions[fdp_id] = region_entry(region, scale)
    # FAP 3 is a rotation entry when the rig was built with the jaw hinge; so are the lids.
    jaw = "rotation" if "3" in rots else "translation"
    # Every table again, from the rig's other regions as stored: the FAPs that move the same
    # way share their weights out, and a field clears the points moved along its axis, so an
    # FDP that moves changes the tables around it; the others come out byte-identical.
    stored = {fdp: stored_region(fdp, entry) for fdp, entry in regions.items() if fdp != fdp_id}
    stored[fdp_id] = stored_region(fdp_id, regions[fdp_id])
    carry = carry_parts(builder, rots)
    # The rotations the FDP drives first: some tables are made from them (the jaw's thrust and
    # shift, the blink's pull on the bottom lid).
    driven = [str(f) for f in rotations.rotation_faps_of(fdp_id)]
    if driven:
        full = rotations.build_rotations(builder.vertices, builder.solver.faces, rig,
                                         {fdp_id: region}, jaw=jaw, builder=builder)
        carry(None, {k: v for k, v in full.items() if k in driven})
        fresh = rotations_entry(full, scale)
        for key in driven:
            if key in fresh:
                rots[key] = fresh[key]
            else:
                rots.pop(key, None)
    new_tables = make_tables(builder, rig, stored, rots, carry)
    for fap in list(tables):
        if int(fap) not in new_tables:
            tables.pop(fap)
    for fap, table in new_tables.items():
        entry = table_entry(table)
        if json.dumps(entry) != json.dumps(tables.get(str(fap))):
            tables[str(fap)] = entry
    return {"regions": regions, "facedeftables": tables, "rotations": rots}


def rotations_entry(rotations: Mapping, scale: float) -> dict:
    """JSON-ready copy of :func:`build_rotations`' output (positions to 6 digits of ``scale``)."""
    out: dict = {}
    for key, entry in rotations.items():
        if key == "notes":
            out[key] = dict(entry)
            continue
        out[key] = {
            "fdp": entry["fdp"],
            "kind": entry["kind"],
            "center": round_sig(entry["center"], scale),
            "axis": (np.round(entry["axis"], 9) + 0.0).tolist(),
            "radians_per_unit": float(f"{entry['radians_per_unit']:.6g}"),
            "vertices": np.asarray(entry["vertices"]).tolist(),
            "weights": np.round(entry["weights"], 6).tolist(),
        }
    return out
