"""Deform a labelled mesh by MPEG-4 FAP values: the FaceDefTables, then the rotations.

This is the paper's section 2.3. A frame's positions are the neutral positions plus, for every
translational FAP j, its value ``v_j`` times ``FAPU_j / 1024`` times the motion factor of each
vertex the FaceDefTable lists::

    p_i = p0_i + sum_j v_j * (FAPU_j / 1024) * m_ij            (translations, FaceDefTables)

written as one sparse product ``P = p0 + M @ v`` with ``M`` the ``(3n, 69)`` CSR matrix of the
motion factors pre-multiplied by ``FAPU / 1024`` (column = FAP number). The rotational FAPs then
turn the translated positions about their centres, vertex ``i`` by ``v * radians_per_unit * w_i``
(Rodrigues' formula with a per-vertex angle; :func:`rotate_per_vertex` is the reference), in
:data:`ROTATION_ORDER`.

Speed. The product is evaluated for a block of :data:`FRAME_BLOCK` frames at a time, tile by
tile over :data:`ROW_TILE` coordinate rows of ``M``: each tile keeps only the FAP columns that
touch it, dense (a block-sparse form of the same matrix), with the neutral positions as one more
row multiplied by a column of ones, so that one BLAS ``sgemm`` per tile writes the finished
frame-major positions straight into the output, every output row exactly once. scipy's CSR
kernels produce the frame-minor layout ``(3n, f)`` and the transpose to ``(f, n, 3)`` costs as
much as the product (measured: 133 us/frame CSR + transpose against 69 us/frame tiled, on a
27k-vertex head with 165k non-zeros). The CSR matrix stays the reference representation
(:attr:`Deformer.matrix`); the tiles are built from it.

Rotations. A joint of one rotation (the jaw, a lid) is played inside the product: its turn is
two fixed vectors per vertex times ``sin a`` and ``1 - cos a`` where it turns rigidly and, in its
fall-off band, a power series in the angle (:func:`linear_rotations`), so it costs a few more
columns of the tiles, not a pass over its vertices. A joint of several rotations (the head's
50/48/49, an eyeball's pair) splits once, in
:class:`Deformer`, into its rigid part (weight 1) and the rest. The rigid vertices lie in a few
spans of consecutive ids (the ICT head: 2 spans holding its 24,925 rigid vertices), each turned by
the frame's one composed matrix in one batched matmul; the fall-off band and the stray rigid
vertices are turned per vertex by vectorised Rodrigues on coordinate planes, the joint's
rotations one after the other. Vertices of a span that the joint does not move are saved before
and written back after. Per-vertex Rodrigues on every vertex cost 5.5 ms per frame for the ICT
head; with the split and the jaw and lids in the product, Xface's anger.fap (the jaw, lids, both
eyes and the head turning in every frame) plays at about four times the translations' cost per
frame (figures: README, Benchmarks).

Threads. OpenBLAS runs the tile products on every core by default; set
``OPENBLAS_NUM_THREADS=1`` (before numpy is imported; this module does not set it) when other
processes share the cores. Measured on 2 shared cores: idle, 2 threads give 53 us per frame for
the translations against 63 us with 1; with the other core busy, 2 threads give 160-700 us and
1 thread 68-76 us (the second thread waits for a core it does not get). The rotations are
single-threaded numpy either way.

Precision. Everything is float32: a position is off by at most a few float32 ulps of its
coordinate (relative 6e-8 per rounding, a handful of roundings), about 1e-6 of the head's size,
far below one FAP unit (``ES0 / 1024``, about 1e-3 of the head's size). Zero values give the
neutral positions exactly (``1 * p0 + 0 * m`` is exact; a joint whose angles are all zero in a
block is skipped, and a still frame in a moving block gets the identity matrix, ``p I + 0``, and
a per-vertex term that is exactly zero, see :func:`rotate_delta`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np
import scipy.sparse

from autofdp.errors import RigError
from autofdp.resources import fap_table
from autofdp.rig.facedeftable import blend_weights

logger = logging.getLogger(__name__)

#: Columns of a FAP value array: index = FAP number, column 0 unused (FAP 1-68).
N_COLUMNS = 69

#: Frames per product. With :data:`ROW_TILE` rows a tile's output is 64 x 4096 x 4 B = 1 MiB,
#: which stays in the 2 MiB per-core L2 next to its table tile; 64 frames also amortise the
#: table read (each tile of the table is read once per block, not once per frame).
FRAME_BLOCK = 64

#: Coordinate rows (3 per vertex) per tile of the product; see :data:`FRAME_BLOCK`.
ROW_TILE = 4096

#: Order in which rotational FAPs apply (after all translations). Jaw first (it hangs from the
#: skull), then the eyeballs, then the head last (it carries everything). Within a joint the
#: rotations compose as ``R = R_yaw @ R_pitch @ R_roll``: roll is applied first, yaw last, about
#: the rig's fixed axes -- the usual heading-elevation-bank (Tait-Bryan) convention, so a turned
#: head still nods about its own ear-to-ear axis. Eyes: pitch (25/26) then yaw (23/24).
ROTATION_ORDER = (3, 25, 23, 26, 24, 50, 48, 49)

#: FAPs that move the whole head (exported as a node rotation in the GLB).
HEAD_FAPS = (48, 49, 50)
#: The rigid bodies that carry what the tables moved (the head, the eyeballs): their joints
#: turn after the product even when the rig gives them a single rotation.
CARRYING_FAPS = HEAD_FAPS + (23, 24, 25, 26)

#: Weights within this of 1 count as rigid (one matrix per frame). Treating a weight of
#: ``1 - 1e-6`` as 1 moves a point by at most ``1e-6 * angle * radius``: a float32 rounding.
RIGID_TOLERANCE = 1e-6

#: Rigid vertices come in runs of consecutive ids; runs closer than this many ids merge into one
#: span, turned by one batched matmul (one sgemm per frame). The vertices of a span that are not
#: rigid are turned too and then overwritten: the loose ones by their per-vertex result, the
#: others (not in the joint) by their saved positions, about 5 ns per vertex and frame against
#: about 1 us per frame for each more matmul call. The ICT head: 127 runs, 2 spans.
MERGE_GAP = 256

#: A span with fewer rigid vertices than this is dissolved into the per-vertex path.
MIN_RUN = 32

#: Vertices per row of the rigid product: a run ``(b, k, 3)`` is viewed as ``(b, k / 4, 12)`` and
#: multiplied by ``kron(I_4, R^T)`` (12 x 12). OpenBLAS is slow at ``(k, 3) x (3, 3)`` (43 us per
#: frame for the ICT head against 27 us with 12 columns, measured; 2 and 8 were no better in
#: the whole joint). Spans are cut to a multiple of this; the 0-3 vertices left over go to the
#: per-vertex path.
RIGID_GROUP = 4

#: Vertices per row of the spans' offset add ``c - R c`` (an inner loop of 192 floats; numpy's
#: broadcast add with an inner loop of 12 took 2.5 times as long as the matmul).
ADD_GROUP = 64

#: Floats per temporary of the per-vertex path (64 KiB): see :func:`_apply_joint`.
LOOSE_ELEMENTS = 16384

#: Frames per pass of the rigid product, so that its scratch ``(frames, run, 3)`` float32 (1.2
#: MiB for the ICT head's longest run) stays in the per-core L2 between the matmul that writes
#: it and the add that reads it back.
ROTATION_BLOCK = 4

_UNITS = ("ES", "IRISD", "ENS", "MNS", "MW", "AU")


@dataclass(frozen=True)
class Rotation:
    """One rotational FAP of the rig.

    Attributes
    ----------
    fap : int
        FAP number.
    center : (3,) float64
        A point on the axis, mesh units.
    axis : (3,) float64
        Unit axis, mesh coordinates (right-handed: a positive value turns counter-clockwise
        seen from the axis' tip).
    radians_per_unit : float
        Angle of one unit of the FAP value, radians (1e-5 for AU).
    vertices : (m,) int64
        File-order vertex ids.
    weights : (m,) float32
        Fraction of the angle each vertex turns.
    """

    fap: int
    center: np.ndarray
    axis: np.ndarray
    radians_per_unit: float
    vertices: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class Joint:
    """Consecutive rotations sharing vertices, weights and centre (the head's 50, 48, 49).

    The vertices split into the rigid part (weight 1 within :data:`RIGID_TOLERANCE`), in spans
    of consecutive ids turned by one matrix per frame, and the loose part (the fall-off band and
    rigid vertices outside the spans), turned per vertex. Vertices of weight 0 are in neither.

    Attributes
    ----------
    rotations : tuple of Rotation
        In application order (the first is applied first).
    vertices : (m,) int64
    weights : (m,) float32
    center : (3,) float64
    spans : tuple of (int, int)
        ``(start, stop)`` vertex id ranges turned rigidly, lengths multiples of
        :data:`RIGID_GROUP`; they may contain loose vertices and vertices of no weight.
    loose : (k,) int64
        Vertex ids turned per vertex, sorted.
    loose_weights : (k,) float32
        Their weights.
    kept : (q,) int64
        Ids inside the spans that the joint does not move (restored after the rigid pass).
    """

    rotations: tuple[Rotation, ...]
    vertices: np.ndarray
    weights: np.ndarray
    center: np.ndarray
    spans: tuple[tuple[int, int], ...]
    loose: np.ndarray
    loose_weights: np.ndarray
    kept: np.ndarray

    @property
    def faps(self) -> tuple[int, ...]:
        """FAP numbers in application order."""
        return tuple(r.fap for r in self.rotations)


@dataclass(frozen=True)
class _Tile:
    """Rows ``r0:r1`` of the translation matrix with the FAP columns that touch them, dense."""

    r0: int
    r1: int
    columns: np.ndarray  # (k + 1,) int64: FAP numbers, then N_COLUMNS (the column of ones)
    table: np.ndarray  # (k + 1, r1 - r0) float32: motion * FAPU / 1024, then the neutral rows


# ----------------------------------------------------------------------------------------------
# Building the tables


@cache
def unidirectional_faps() -> np.ndarray:
    """The FAPs Table C-1 marks unidirectional (``U``: values below 0 mean 0), as column ids."""
    return np.array(sorted(f for f, row in fap_table().items()
                           if row["sign"] == "U" and row["kind"] in ("translation", "rotation")),
                    np.int64)


def fapu_scale(fapu: Mapping[str, float], unit: str, where: str) -> float:
    """Mesh units per unit of FAP value: ``X0 / 1024`` (``1e-5`` rad for AU).

    Parameters
    ----------
    fapu : mapping
        The rig's ``"fapu"`` entry: ``ES0``, ``IRISD0``, ``ENS0``, ``MNS0``, ``MW0``, ``AU``.
    unit : str
        ``"ES"``, ``"IRISD"``, ``"ENS"``, ``"MNS"``, ``"MW"`` or ``"AU"``.
    where : str
        Name of the table entry for error messages.
    """
    if unit not in _UNITS:
        raise RigError(f"{where}: unknown FAPU {unit!r}; expected one of {', '.join(_UNITS)}")
    if unit == "AU":
        return float(fapu.get("AU", 1e-5))
    key = unit + "0"
    if key not in fapu:
        raise RigError(f"{where}: rig fapu has no {key}; relabel the mesh")
    return float(fapu[key]) / 1024.0


def translation_matrices(rig: Mapping, n_vertices: int, neutral: np.ndarray | None = None
                         ) -> tuple[scipy.sparse.csr_matrix, scipy.sparse.csr_matrix,
                                    scipy.sparse.csr_matrix, np.ndarray]:
    """The FaceDefTables as sparse matrices: their first interval, and what the others add.

    Parameters
    ----------
    rig : mapping
        The rig (``"fapu"``, ``"facedeftables"``).
    n_vertices : int
        Number of file-order vertices n.
    neutral : (n, 3) float, optional
        Neutral positions: copies of an FDP's vertex (a welded triangle soup) blend as it does.

    Returns
    -------
    matrix, below_zero, above : csr_matrix, (3n, 69) float32
        Row ``3 i + c`` (vertex i, coordinate c), column = FAP number; ``matrix``'s entry is
        ``motion_ic * FAPU / 1024`` (mesh units per unit of FAP value), times the blend factor
        of :func:`autofdp.rig.facedeftable.blend_weights`; ``below_zero``'s the same of
        ``motion_negative - motion`` for the tables that have an interval below 0 (what a
        negative value moves on top of ``motion``), ``above``'s of ``motion_above - motion``
        for those with one above a positive border (what ``v - border`` moves on top).
        Duplicates summed.
    borders : (69,) float64
        Each FAP's positive interval border (0 where it has none).
    """
    fapu = rig.get("fapu", {})
    tables = rig.get("facedeftables", {})
    checked = []
    borders = np.zeros(N_COLUMNS)
    for key, table in tables.items():
        where = f"facedeftables[{key}]"
        fap = _fap_number(key, where)
        ids = np.asarray(table.get("vertices", []), dtype=np.int64).reshape(-1)
        motion = np.asarray(table.get("motion", []), dtype=np.float64)
        if ids.size == 0:
            continue
        if motion.shape != (ids.size, 3):
            raise RigError(
                f"{where}: motion must be ({ids.size}, 3) for {ids.size} vertices, "
                f"got {motion.shape}"
            )
        negative = None
        if "motion_negative" in table:
            negative = np.asarray(table["motion_negative"], dtype=np.float64)
            if negative.shape != motion.shape:
                raise RigError(f"{where}: motion_negative must be ({ids.size}, 3) like motion, "
                               f"got {negative.shape}")
        above = None
        if "motion_above" in table:
            above = np.asarray(table["motion_above"], dtype=np.float64)
            border = table.get("interval_border")
            if above.shape != motion.shape:
                raise RigError(f"{where}: motion_above must be ({ids.size}, 3) like motion, "
                               f"got {above.shape}")
            if type(border) not in (int, float) or not math.isfinite(border) or border <= 0:
                raise RigError(f"{where}: interval_border must be a finite number > 0 with "
                               f"motion_above, got {border!r}")
            borders[fap] = float(border)
        _check_ids(ids, n_vertices, where)
        scale = fapu_scale(fapu, str(table.get("unit", "")), where)
        checked.append((key, fap, ids, motion, negative, above, scale))
    if rig.get("motion_model", 1) >= 2:  # the tables are the blended fields already
        blend = {key: np.ones(len(ids)) for key, _, ids, *_ in checked}
    else:
        fdp_vertex = {k: int(v["vertex"]) for k, v in rig.get("fdp", {}).items()}
        blend = blend_weights({key: tables[key] for key, *_ in checked}, fdp_vertex,
                              n_vertices, neutral)
    first = [(fap, ids, motion, scale * blend[key])
             for key, fap, ids, motion, _, _, scale in checked]
    below = [(fap, ids, negative - motion, scale * blend[key])
             for key, fap, ids, motion, negative, _, scale in checked if negative is not None]
    over = [(fap, ids, above - motion, scale * blend[key])
            for key, fap, ids, motion, _, above, scale in checked if above is not None]
    return (_factor_matrix(first, n_vertices), _factor_matrix(below, n_vertices),
            _factor_matrix(over, n_vertices), borders)


def _factor_matrix(entries: list, n_vertices: int) -> scipy.sparse.csr_matrix:
    """``(3n, 69) float32`` from ``(fap, ids (k,), factors (k, 3), scale (k,))`` entries."""
    if not entries:
        return scipy.sparse.csr_matrix((3 * n_vertices, N_COLUMNS), dtype=np.float32)
    rows = [(3 * ids[:, None] + np.arange(3)).reshape(-1) for _, ids, _, _ in entries]
    cols = [np.full(3 * ids.size, fap, dtype=np.int64) for fap, ids, _, _ in entries]
    vals = [(factors * scale[:, None]).reshape(-1) for _, _, factors, scale in entries]
    matrix = scipy.sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(3 * n_vertices, N_COLUMNS),
        dtype=np.float64,
    )
    matrix.sum_duplicates()
    matrix.eliminate_zeros()
    return matrix.astype(np.float32)


def build_tiles(
    matrix: scipy.sparse.csr_matrix, neutral: np.ndarray, rows: int = ROW_TILE
) -> list[_Tile]:
    """Split the translation matrix into dense row tiles (see the module docstring).

    Parameters
    ----------
    matrix : csr_matrix, (3n, c) float32
        The translation matrix (c = 69), or it with more columns (the blended rotations').
    neutral : (3n,) float32
        Neutral positions, flattened.
    rows : int
        Rows per tile.

    Returns
    -------
    list of _Tile
        Covering rows ``0:3n`` in order; a tile no FAP touches has ``columns == [c]`` (the
        column of ones) and a table that is just its neutral row.
    """
    tiles = []
    for r0 in range(0, matrix.shape[0], rows):
        r1 = min(r0 + rows, matrix.shape[0])
        sub = matrix[r0:r1]
        faps = np.unique(sub.indices).astype(np.int64)
        table = np.empty((faps.size + 1, r1 - r0), dtype=np.float32)
        table[: faps.size] = sub[:, faps].toarray().T
        table[faps.size] = neutral[r0:r1]
        tiles.append(_Tile(r0, r1, np.append(faps, matrix.shape[1]), table))
    return tiles


def read_rotations(rig: Mapping, n_vertices: int) -> list[Rotation]:
    """The rig's rotational FAPs in :data:`ROTATION_ORDER` (others: before the head, by number).

    Raises
    ------
    RigError
        A malformed entry (axis not a non-zero 3-vector, ids out of range, weights of the
        wrong length).
    """
    out = []
    for key, entry in rig.get("rotations", {}).items():
        where = f"rotations[{key}]"
        fap = _fap_number(key, where)
        center = np.asarray(entry.get("center", []), dtype=np.float64)
        axis = np.asarray(entry.get("axis", []), dtype=np.float64)
        if center.shape != (3,) or axis.shape != (3,) or not np.linalg.norm(axis) > 0:
            raise RigError(f"{where}: center and axis must be 3-vectors, axis non-zero")
        ids = np.asarray(entry.get("vertices", []), dtype=np.int64).reshape(-1)
        weights = np.asarray(entry.get("weights", np.ones(ids.size)), dtype=np.float32)
        if weights.shape != ids.shape:
            raise RigError(f"{where}: {ids.size} vertices but {weights.size} weights")
        _check_ids(ids, n_vertices, where)
        rate = float(entry.get("radians_per_unit", 1e-5))
        axis = axis / np.linalg.norm(axis)
        out.append(Rotation(fap, center, axis, rate, ids, weights))
    return sorted(out, key=lambda r: _rotation_rank(r.fap))


def group_joints(rotations: list[Rotation]) -> list[Joint]:
    """Fuse consecutive rotations with the same vertices, weights and centre into joints."""
    joints: list[list[Rotation]] = []
    for rot in rotations:
        last = joints[-1][-1] if joints else None
        if (
            last is not None
            and np.array_equal(last.vertices, rot.vertices)
            and np.array_equal(last.weights, rot.weights)
            and np.allclose(last.center, rot.center, rtol=0, atol=0)
        ):
            joints[-1].append(rot)
        else:
            joints.append([rot])
    return [_make_joint(tuple(group)) for group in joints]


def _make_joint(rotations: tuple[Rotation, ...]) -> Joint:
    first = rotations[0]
    order = np.argsort(first.vertices, kind="stable")
    ids, w = first.vertices[order], first.weights[order]
    rigid = np.abs(w - 1.0) <= RIGID_TOLERANCE
    rigid_ids = ids[rigid]
    spans = []
    if rigid_ids.size:
        # Split where the gap between consecutive rigid ids exceeds MERGE_GAP.
        breaks = np.flatnonzero(np.diff(rigid_ids) > MERGE_GAP + 1) + 1
        for lo, hi in zip(np.r_[0, breaks], np.r_[breaks, rigid_ids.size], strict=True):
            start = int(rigid_ids[lo])
            stop = start + (int(rigid_ids[hi - 1]) + 1 - start) // RIGID_GROUP * RIGID_GROUP
            if np.count_nonzero(rigid_ids[lo:hi] < stop) >= MIN_RUN:
                spans.append((start, stop))
    in_span = np.zeros(ids.size, dtype=bool)
    for start, stop in spans:
        in_span |= (ids >= start) & (ids < stop)
    loose = ~(rigid & in_span) & (w != 0)
    covered = np.concatenate([np.arange(a, b) for a, b in spans] or [np.zeros(0, np.int64)])
    kept = np.setdiff1d(covered, ids[w != 0]).astype(np.int64)
    return Joint(
        rotations, first.vertices, first.weights, first.center, tuple(spans), ids[loose],
        np.where(rigid, np.float32(1.0), w)[loose].astype(np.float32), kept,
    )


#: Terms of the power series of ``sin`` and ``1 - cos`` in :func:`linear_rotations`.
SERIES_TERMS = 8
#: The largest turn (radians) the series plays; a frame that turns a band further (an absurd
#: value: the jaw at 1024 turns 0.3 rad, a lid 0.5) turns that band per vertex, exactly.
SERIES_LIMIT = 1.0
#: Columns per rotation played in the product: ``sin a``, ``1 - cos a``, then ``a^1 .. a^8``.
LINEAR_COLUMNS = 2 + SERIES_TERMS


def linear_rotations(joints: list[Joint], neutral: np.ndarray
                     ) -> tuple[list[Joint], list[Joint], scipy.sparse.csr_matrix | None]:
    """The one-rotation joints (the jaw, a lid) as columns of the sparse product.

    Turning vertex ``i`` by ``w_i a`` about ``k`` through ``c`` moves it by ``sin(w a) (k x v) +
    (1 - cos(w a)) (k (k.v) - v)`` with ``v = p - c``. Where ``w = 1`` that is two fixed
    vectors times two numbers per frame, ``sin a`` and ``1 - cos a``; in the fall-off band, in
    powers of the angle, ``sin(w a) = w a - w^3 a^3 / 6 + w^5 a^5 / 120 - ...`` and ``1 - cos(w a)
    = w^2 a^2 / 2 - w^4 a^4 / 24 + w^6 a^6 / 720 - ...``, each term a fixed vector times ``a^p``.
    So such a joint is :data:`LINEAR_COLUMNS` more columns of the product instead of a gather,
    Rodrigues and scatter of its band after it (the ICT jaw's band has 10,000 vertices: see
    README, Benchmarks); eight terms are exact to ``(w a)^9 / 9!`` of the lever, 3e-6 at a turn
    of 1 radian. The joint turns the neutral positions and its motion adds to the
    translations' (a lip raised on an open jaw goes up the face, not up the turned jaw: a
    second-order difference, ``(R - I) t``), the same for the rigid part and the band, so the
    two meet without a seam. A frame turning further than :data:`SERIES_LIMIT` plays the band
    per vertex instead (:meth:`Deformer._turn_bands`). Joints of several rotations, and the head's
    and the eyeballs' even with one (:data:`CARRYING_FAPS`), stay turned after the product.

    Returns
    -------
    turned : list of Joint
        The joints still turned after the product.
    linear : list of Joint
        The joints played in the product, :data:`LINEAR_COLUMNS` columns each, in order.
    columns : csr_matrix (3n, LINEAR_COLUMNS b) float32 or None
        Per linear rotation, the vectors of ``sin a``, ``1 - cos a``, ``a^1 .. a^8``; None when
        there is none.
    """
    turned, linear, blocks = [], [], []
    n = neutral.shape[0]
    powers = np.arange(1, SERIES_TERMS + 1)
    # sin: + a, - a^3/3!, + a^5/5!, - a^7/7!; 1 - cos: + a^2/2!, - a^4/4!, + a^6/6!, - a^8/8!
    signs = np.where(powers % 2 == 1, (-1.0) ** ((powers - 1) // 2), (-1.0) ** (powers // 2 + 1))
    factorials = np.cumprod(powers).astype(np.float64)
    for joint in joints:
        if len(joint.rotations) != 1 or set(joint.faps) & set(CARRYING_FAPS):
            turned.append(joint)
            continue
        rot = joint.rotations[0]
        moving = joint.weights != 0
        ids = joint.vertices[moving]
        w = joint.weights[moving].astype(np.float64)
        rigid = np.abs(w - 1.0) <= RIGID_TOLERANCE
        v = neutral[ids].astype(np.float64) - rot.center
        cross = np.cross(rot.axis, v)
        radial = np.outer(v @ rot.axis, rot.axis) - v
        parts = [(ids[rigid], cross[rigid], 0), (ids[rigid], radial[rigid], 1)]
        band = ~rigid
        for p in powers:
            scale = (signs[p - 1] / factorials[p - 1] * w[band] ** p)[:, None]
            parts.append((ids[band], scale * (cross if p % 2 else radial)[band], 1 + p))
        rows = np.concatenate([(3 * i[:, None] + np.arange(3)).reshape(-1) for i, _, _ in parts])
        cols = np.concatenate([np.full(3 * len(i), c) for i, _, c in parts])
        data = np.concatenate([vec.reshape(-1) for _, vec, _ in parts])
        blocks.append(scipy.sparse.coo_matrix((data, (rows, cols)), shape=(3 * n, LINEAR_COLUMNS)))
        linear.append(joint)
    if not blocks:
        return turned, [], None
    return turned, linear, scipy.sparse.hstack(blocks).tocsr().astype(np.float32)


def _rotation_rank(fap: int) -> float:
    if fap in ROTATION_ORDER:
        rank = float(ROTATION_ORDER.index(fap))
        return rank if fap not in HEAD_FAPS else rank + 100.0
    return 50.0 + fap / 100.0  # unknown rotations: after jaw and eyes, before the head


def _fap_number(key: object, where: str) -> int:
    try:
        fap = int(str(key))
    except ValueError:
        raise RigError(f"{where}: key must be a FAP number 3-68, got {key!r}") from None
    if not 3 <= fap <= 68:
        raise RigError(f"{where}: FAP number must be 3-68, got {fap}")
    return fap


def _check_ids(ids: np.ndarray, n_vertices: int, where: str) -> None:
    if ids.size and (ids.min() < 0 or ids.max() >= n_vertices):
        raise RigError(
            f"{where}: vertex ids must be in 0..{n_vertices - 1}, got {ids.min()}..{ids.max()}; "
            "the rig was made for another mesh"
        )


# ----------------------------------------------------------------------------------------------
# Rotations


def rotation_matrices(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for many angles about one axis.

    Parameters
    ----------
    axis : (3,) float
        Unit axis.
    angles : (f,) float
        Radians, right-handed.

    Returns
    -------
    (f, 3, 3) float64
        ``R = cos a I + sin a [k]x + (1 - cos a) k k^T``; ``R @ p`` rotates column vectors.
    """
    k = np.asarray(axis, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)[:, None, None]
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.cos(a) * np.eye(3) + np.sin(a) * cross + (1.0 - np.cos(a)) * np.outer(k, k)


def rotate_per_vertex(
    points: np.ndarray, center: np.ndarray, axis: np.ndarray, angles: np.ndarray
) -> np.ndarray:
    """Rotate each point by its own angle about one axis (Rodrigues, vectorised).

    Parameters
    ----------
    points : (f, m, 3) float32
        Positions, mesh units.
    center : (3,) float
        A point on the axis.
    axis : (3,) float
        Unit axis.
    angles : (f, m) float
        Radians per frame and point.

    Returns
    -------
    (f, m, 3) float32
        ``c + v cos a + (k x v) sin a + k (k . v)(1 - cos a)`` with ``v = p - c``.
    """
    c = [np.float32(x) for x in center]
    k = [np.float32(x) for x in axis]
    # Coordinate planes (f, m): long inner loops instead of numpy's length-3 broadcasts.
    v = [points[..., d] - c[d] for d in range(3)]
    a = np.asarray(angles, dtype=np.float32)
    cos, sin = np.cos(a), np.sin(a)
    along = (k[0] * v[0] + k[1] * v[1] + k[2] * v[2]) * (1.0 - cos)
    cross = (k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2], k[0] * v[1] - k[1] * v[0])
    out = np.empty(points.shape, dtype=np.float32)
    for d in range(3):
        out[..., d] = c[d] + v[d] * cos + cross[d] * sin + k[d] * along
    return out


def rotate_delta(
    planes: list[np.ndarray], center: np.ndarray, axis: np.ndarray, angles: np.ndarray
) -> None:
    """Rotate points given as coordinate planes in place, each by its own angle about one axis.

    The same rotation as :func:`rotate_per_vertex`, written as ``p += sin a (k x v) -
    (1 - cos a) (v - k (k . v))`` with ``v = p - c``: the added term is exactly zero where the
    angle is zero, so a frame that does not move a vertex leaves it bit for bit where it was
    (``c + (p - c)`` would not be exact in float32).

    Parameters
    ----------
    planes : list of 3 (f, m) float32
        x, y and z of the points, C-contiguous; overwritten.
    center : (3,) float
        A point on the axis.
    axis : (3,) float
        Unit axis.
    angles : (f, m) float32
        Radians per frame and point.
    """
    c = [np.float32(x) for x in center]
    k = [np.float32(x) for x in axis]
    v = [np.subtract(planes[d], c[d]) for d in range(3)]
    sin = np.sin(angles)
    vers = np.cos(angles)
    np.subtract(np.float32(1.0), vers, out=vers)
    along = k[0] * v[0]
    along += k[1] * v[1]
    along += k[2] * v[2]
    term = np.empty_like(along)
    for d in range(3):
        e, g = (d + 1) % 3, (d + 2) % 3
        # (k x v)_d = k_e v_g - k_g v_e
        np.multiply(v[g], k[e], out=term)
        term -= k[g] * v[e]
        term *= sin
        planes[d] += term
        # (1 - cos a) (v_d - k_d (k . v))
        np.multiply(along, -k[d], out=term)
        term += v[d]
        term *= vers
        planes[d] -= term


def _apply_joint(positions: np.ndarray, joint: Joint, values: np.ndarray) -> None:
    """Rotate ``positions (f, n, 3)`` in place by one joint.

    Every frame of the block goes through the same passes: a frame whose angles are zero gets
    the identity matrix on the spans (``p I + 0`` is exact) and a zero term on the loose
    vertices, so it stays exactly as the translations left it, with no gather of frames.
    """
    angles = np.stack(
        [values[:, r.fap] * r.radians_per_unit for r in joint.rotations], axis=1
    )  # (f, r) radians at weight 1
    if not np.any(angles):
        return  # the common case (most files never turn the head): nothing to read or write
    flat = positions.reshape(positions.shape[0], -1)
    # Read the loose and kept vertices before the rigid pass turns the spans they lie in.
    loose_cols = [3 * joint.loose + d for d in range(3)]
    # Coordinate planes (f, m): long contiguous inner loops for the per-vertex arithmetic.
    planes = [np.take(flat, cols, axis=1) for cols in loose_cols] if joint.loose.size else []
    kept_cols = (3 * joint.kept[:, None] + np.arange(3)).reshape(-1)
    kept = np.take(flat, kept_cols, axis=1)
    if planes:
        # Frames per pass: every temporary (frames, m) stays under LOOSE_ELEMENTS floats, in
        # L2 and below glibc's mmap threshold (a larger one is a fresh mmap, page faults and
        # all, each time: measured three times slower for the ICT jaw's 2,305 vertices).
        step = max(1, LOOSE_ELEMENTS // joint.loose.size)
        angles32 = angles.astype(np.float32)
        for f0 in range(0, flat.shape[0], step):
            rows = [plane[f0 : f0 + step] for plane in planes]  # views: updated in place
            for r, rot in enumerate(joint.rotations):
                vertex_angles = angles32[f0 : f0 + step, r, None] * joint.loose_weights
                rotate_delta(rows, rot.center, rot.axis, vertex_angles)
    if joint.spans:
        matrix = np.broadcast_to(np.eye(3), (angles.shape[0], 3, 3))
        for r, rot in enumerate(joint.rotations):  # later rotations multiply on the left
            matrix = rotation_matrices(rot.axis, angles[:, r]) @ matrix
        _rotate_runs(positions, joint.spans, joint.center, matrix)
    for cols, plane in zip(loose_cols, planes, strict=False):
        flat[:, cols] = plane
    flat[:, kept_cols] = kept


def _rotate_runs(
    positions: np.ndarray,
    runs: tuple[tuple[int, int], ...],
    center: np.ndarray,
    matrix: np.ndarray,
) -> None:
    """``p <- R p + (c - R c)`` on the rigid runs, one matrix ``R`` per frame, in place.

    Parameters
    ----------
    positions : (f, n, 3) float32
        C-contiguous.
    runs : tuple of (int, int)
        Vertex id ranges, lengths multiples of :data:`RIGID_GROUP`.
    center : (3,) float
    matrix : (f, 3, 3) float
        Rotation per frame (column vectors).
    """
    f = positions.shape[0]
    g = RIGID_GROUP
    # Row vectors of g vertices: p_row @ kron(I_g, R^T) turns all g at once (see RIGID_GROUP).
    block = np.zeros((f, 3 * g, 3 * g), dtype=np.float32)
    for j in range(g):
        block[:, 3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = matrix.transpose(0, 2, 1)
    c = np.asarray(center, dtype=np.float64)
    offset = c - matrix @ c  # (f, 3); exactly 0 where R = I
    # The offset is added over rows of ADD_GROUP vertices (see ADD_GROUP), the tail over rows
    # of g.
    wide = np.tile(offset, (1, ADD_GROUP)).astype(np.float32)[:, None, :]
    narrow = wide[:, :, : 3 * g]
    flat = positions.reshape(f, -1)
    longest = max(stop - start for start, stop in runs) // g
    scratch = np.empty((min(f, ROTATION_BLOCK), longest, 3 * g), dtype=np.float32)
    for f0 in range(0, f, ROTATION_BLOCK):
        f1 = min(f0 + ROTATION_BLOCK, f)
        for start, stop in runs:
            rows = flat[f0:f1, 3 * start : 3 * stop].reshape(f1 - f0, -1, 3 * g)  # a view
            tmp = scratch[: f1 - f0, : rows.shape[1]]
            np.matmul(rows, block[f0:f1], out=tmp)  # one sgemm per frame
            split = (stop - start) // ADD_GROUP * ADD_GROUP
            if split:
                shape = (f1 - f0, -1, 3 * ADD_GROUP)
                np.add(tmp[:, : split // g].reshape(shape), wide[f0:f1],
                       out=flat[f0:f1, 3 * start : 3 * (start + split)].reshape(shape))
            if split < stop - start:
                np.add(tmp[:, split // g :], narrow[f0:f1], out=rows[:, split // g :])


# ----------------------------------------------------------------------------------------------
# The deformer


class Deformer:
    """Neutral mesh + rig -> positions for any FAP values (build once, deform many frames).

    Parameters
    ----------
    neutral : (n, 3) float
        Neutral file-order positions, mesh units.
    rig : mapping
        The rig: ``"fapu"``, ``"facedeftables"`` and optionally ``"rotations"``
        (see ``docs/design.md``).
    block : int
        Frames per sparse product (:data:`FRAME_BLOCK`).

    Attributes
    ----------
    matrix : csr_matrix, (3n, 69) float32
        Motion factors times FAPU/1024; ``positions.ravel() = neutral.ravel() + matrix @ v``.
    translational : list of int
        FAPs the FaceDefTables drive (columns of ``matrix`` with entries).
    joints : list of Joint
        Rotations in application order.

    Raises
    ------
    RigError
        A malformed or mismatched table.
    ValueError
        ``neutral`` is not ``(n, 3)``.
    """

    def __init__(self, neutral: np.ndarray, rig: Mapping, *, block: int = FRAME_BLOCK) -> None:
        neutral = np.asarray(neutral)
        if neutral.ndim != 2 or neutral.shape[1] != 3:
            raise ValueError(f"neutral must be (n, 3), got {neutral.shape}")
        self.n = int(neutral.shape[0])
        self.block = int(block)
        self.neutral = np.ascontiguousarray(neutral, dtype=np.float32)
        self.matrix, below, above, borders = translation_matrices(rig, self.n, self.neutral)
        self.below_zero_faps = [int(j) for j in np.flatnonzero(np.diff(below.tocsc().indptr))]
        self.below_zero = below[:, self.below_zero_faps].tocsr()
        self.above_faps = [int(j) for j in np.flatnonzero(np.diff(above.tocsc().indptr))]
        self.above = above[:, self.above_faps].tocsr()
        self.borders = borders[self.above_faps].astype(np.float32)
        moved = np.diff(self.matrix.tocsc().indptr) + np.diff(below.tocsc().indptr)
        self.translational = [int(j) for j in np.flatnonzero(moved)]
        self.joints = group_joints(read_rotations(rig, self.n))
        self._turned, self._linear, columns = linear_rotations(self.joints, self.neutral)
        # The product's columns: the FAP values, the blended rotations' terms, then the
        # negative parts of the FAPs whose tables have an interval below 0 and the parts
        # beyond the border of those with one above.
        parts = [self.matrix] + ([columns] if columns is not None else []) + \
            ([self.below_zero] if self.below_zero_faps else []) + \
            ([self.above] if self.above_faps else [])
        product = parts[0] if len(parts) == 1 else scipy.sparse.hstack(parts).tocsr()
        self._tiles = build_tiles(product, self.neutral.reshape(-1))
        logger.debug(
            "deformer: %d vertices, %d translational FAPs (%d non-zeros, %d tiles), joints %s",
            self.n, len(self.translational), self.matrix.nnz, len(self._tiles),
            [j.faps for j in self.joints],
        )

    @property
    def rotational(self) -> list[int]:
        """FAPs applied as rotations, in application order."""
        return [fap for joint in self.joints for fap in joint.faps]

    def table_bytes(self) -> int:
        """Bytes of the CSR table's values and indices (what a product must read)."""
        return int(self.matrix.data.nbytes + self.matrix.indices.nbytes + self.matrix.indptr.nbytes)

    def deform(self, values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Positions of every frame.

        Parameters
        ----------
        values : (f, 69) float
            FAP values indexed by FAP number (column 0-2 ignored), FAPU/1024 or AU units.
        out : (f, n, 3) float32, optional
            Where to write (C-contiguous).

        Returns
        -------
        (f, n, 3) float32
            File-order positions, mesh units.
        """
        values = self._check_values(values)
        if out is None:
            out = np.empty((values.shape[0], self.n, 3), dtype=np.float32)
        elif out.shape != (values.shape[0], self.n, 3) or out.dtype != np.float32:
            raise ValueError(f"out must be ({values.shape[0]}, {self.n}, 3) float32")
        for start in range(0, values.shape[0], self.block):
            stop = min(start + self.block, values.shape[0])
            self._deform_block(values[start:stop], out[start:stop])
        return out

    def blocks(self, values: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
        """Deform block by block into one reused buffer (for streaming outputs).

        Yields
        ------
        start : int
            Index of the block's first frame.
        positions : (b, n, 3) float32
            The block's positions; **overwritten by the next block** (copy to keep).
        """
        values = self._check_values(values)
        buffer = np.empty((min(self.block, max(len(values), 1)), self.n, 3), dtype=np.float32)
        for start in range(0, values.shape[0], self.block):
            stop = min(start + self.block, values.shape[0])
            view = buffer[: stop - start]
            self._deform_block(values[start:stop], view)
            yield start, view

    def deform_frame(self, values: np.ndarray) -> np.ndarray:
        """Positions ``(n, 3) float32`` for one frame of values ``(69,)``."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (N_COLUMNS,):
            raise ValueError(f"values must be ({N_COLUMNS},), got {values.shape}")
        return self.deform(values[None])[0]

    def morph_targets(self, *, below_zero: bool = False, above: bool = False
                      ) -> dict[int, np.ndarray]:
        """Displacement of every vertex at value 1 of each translational FAP.

        Parameters
        ----------
        below_zero : bool
            The tables' interval below 0 instead: what a value of -1 moves on top of minus the
            first (:func:`translation_matrices`), for the FAPs that have one.
        above : bool
            The intervals above a positive border instead: what each unit beyond the border
            moves on top of the first, for the FAPs that have one (borders: ``self.borders``).

        Returns
        -------
        dict of int to (n, 3) float32
            FAP number -> displacement, mesh units per unit of FAP value (FAPU/1024 scaled).
            Positions at values v: ``sum_f v_f T_f + sum_g min(v_g, 0) B_g + sum_h max(v_h -
            b_h, 0) A_h`` (T the targets, B the ``below_zero`` ones, A the ``above`` ones, b
            their borders), before the rotations.
        """
        out = {}
        if below_zero or above:
            csc = (self.below_zero if below_zero else self.above).tocsc()
            faps = self.below_zero_faps if below_zero else self.above_faps
        else:
            csc = self.matrix.tocsc()
            faps = [f for f in self.translational if csc.indptr[f + 1] > csc.indptr[f]]
        for k, fap in enumerate(faps):
            c = k if below_zero or above else fap
            column = np.zeros(3 * self.n, dtype=np.float32)
            lo, hi = csc.indptr[c], csc.indptr[c + 1]
            column[csc.indices[lo:hi]] = csc.data[lo:hi]
            out[fap] = column.reshape(self.n, 3)
        return out

    def _check_values(self, values: np.ndarray) -> np.ndarray:
        values = np.asarray(values)
        if values.ndim != 2 or values.shape[1] != N_COLUMNS:
            raise ValueError(f"values must be (f, {N_COLUMNS}), got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError("values contain NaN or infinity")
        unidirectional = unidirectional_faps()
        if (values[:, unidirectional] < 0).any():
            # Table C-1's unidirectional FAPs (open_jaw, thrust_jaw, lift_cheek) have no
            # negative motion: a jaw does not close past shut.
            values = values.copy()
            values[:, unidirectional] = np.maximum(values[:, unidirectional], 0)
        return values

    def _turn_bands(self, out: np.ndarray, values: np.ndarray) -> None:
        """Frames that turn a linear rotation past :data:`SERIES_LIMIT`: its band per vertex."""
        for joint in self._linear:
            rot = joint.rotations[0]
            angle = values[:, rot.fap] * rot.radians_per_unit
            far = np.flatnonzero(np.abs(angle) > SERIES_LIMIT)
            if far.size == 0:
                continue  # the common case: the series played the whole block
            band = (joint.weights != 0) & (np.abs(joint.weights - 1.0) > RIGID_TOLERANCE)
            if not band.any():
                continue
            ids = joint.vertices[band]
            rest = self.neutral[ids].astype(np.float64)
            turned = rotate_per_vertex(
                np.broadcast_to(rest, (far.size, *rest.shape)), rot.center, rot.axis,
                angle[far, None] * joint.weights[band].astype(np.float64))
            out[far[:, None], ids[None, :]] += (turned - rest).astype(np.float32)

    def _deform_block(self, values: np.ndarray, out: np.ndarray) -> None:
        """One block: the tiled sparse product, then the joints, into ``out (b, n, 3)``."""
        b = values.shape[0]
        flat = out.reshape(b, 3 * self.n)
        rotation_end = N_COLUMNS + LINEAR_COLUMNS * len(self._linear)
        below_end = rotation_end + len(self.below_zero_faps)
        width = below_end + len(self.above_faps)
        extended = np.empty((b, width + 1), dtype=np.float32)
        extended[:, :N_COLUMNS] = values
        extended[:, rotation_end:below_end] = np.minimum(values[:, self.below_zero_faps], 0.0)
        extended[:, below_end:width] = np.maximum(values[:, self.above_faps] - self.borders, 0.0)
        for j, joint in enumerate(self._linear):  # sin, 1 - cos and the powers of the angle
            rot = joint.rotations[0]
            angle = values[:, rot.fap] * rot.radians_per_unit
            first = N_COLUMNS + LINEAR_COLUMNS * j
            extended[:, first] = np.sin(angle)
            extended[:, first + 1] = 1.0 - np.cos(angle)
            series = np.where(np.abs(angle) <= SERIES_LIMIT, angle, 0.0)
            extended[:, first + 2 : first + LINEAR_COLUMNS] = \
                series[:, None] ** np.arange(1, SERIES_TERMS + 1)
        extended[:, width] = 1.0  # multiplies the neutral row of every tile
        for tile in self._tiles:
            # One sgemm per tile, written in place into the frame-major output rows.
            np.matmul(extended[:, tile.columns], tile.table, out=flat[:, tile.r0 : tile.r1])
        self._turn_bands(out, values)
        for joint in self._turned:
            _apply_joint(out, joint, values)
