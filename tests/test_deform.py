"""Deformation on a small synthetic head with an analytic answer (paper section 2.3)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from autofdp.animate.deform import ROTATION_ORDER, Deformer, rotate_per_vertex, rotation_matrices
from autofdp.errors import RigError

FAPU = {"ES0": 6.4, "IRISD0": 1.1, "ENS0": 3.9, "MNS0": 1.6, "MW0": 5.0, "AU": 1e-5}
UNIT_SCALE = {"MNS": 1.6 / 1024, "MW": 5.0 / 1024, "ENS": 3.9 / 1024}

# float32 positions: a coordinate of size ~10 carries a rounding of ~1e-6; the tolerances below
# are a few ulps of the head's size (radius 10), far under one FAP unit (1.6 / 1024 = 1.6e-3).
ATOL = 1e-5


def synthetic_rig(vertices: np.ndarray, *, head_weights: str = "rigid") -> dict:
    """A rig on a sphere: FAP 3 (jaw down), 6 (corner out), 31 (brow up), eyes and head turns.

    Motion factors are a cosine fall-off around a centre vertex times the Table C-1 direction,
    as the regions helper builds them.
    """
    n = len(vertices)
    tables = {}
    for fap, unit, centre, direction in (
        (3, "MNS", [0.0, -6.0, 8.0], [0.0, -1.0, 0.0]),
        (6, "MW", [4.0, -4.0, 8.0], [1.0, 0.0, 0.0]),
        (31, "ENS", [2.0, 5.0, 8.0], [0.0, 1.0, 0.0]),
    ):
        dist = np.linalg.norm(vertices - centre, axis=1)
        ids = np.flatnonzero(dist < 4.0)
        weight = 0.5 * (1.0 + np.cos(np.pi * dist[ids] / 4.0))
        tables[str(fap)] = {
            "unit": unit,
            "vertices": ids.tolist(),
            "motion": (weight[:, None] * np.asarray(direction)).tolist(),
        }
    eye = np.flatnonzero(np.linalg.norm(vertices - [3.0, 3.0, 9.0], axis=1) < 2.5)
    rotations = {
        str(fap): {
            "center": [3.0, 3.0, 7.5], "axis": axis, "radians_per_unit": 1e-5,
            "vertices": eye.tolist(), "weights": [1.0] * eye.size,
        }
        for fap, axis in ((23, [0.0, 1.0, 0.0]), (25, [1.0, 0.0, 0.0]))
    }
    if head_weights == "rigid":
        weights = np.ones(n)
    else:  # a neck fall-off: many distinct weights -> per-vertex Rodrigues
        weights = np.clip((vertices[:, 1] + 10.0) / 10.0, 0.0, 1.0)
    for fap, axis in ((48, [1.0, 0.0, 0.0]), (49, [0.0, 1.0, 0.0]), (50, [0.0, 0.0, 1.0])):
        rotations[str(fap)] = {
            "center": [0.0, -8.0, 0.0], "axis": axis, "radians_per_unit": 1e-5,
            "vertices": list(range(n)), "weights": weights.tolist(),
        }
    return {"fapu": dict(FAPU), "facedeftables": tables, "rotations": rotations}


@pytest.fixture(scope="module")
def sphere() -> np.ndarray:
    return np.asarray(trimesh.creation.icosphere(subdivisions=3, radius=10.0).vertices)


@pytest.fixture(scope="module")
def deformer(sphere: np.ndarray) -> Deformer:
    return Deformer(sphere, synthetic_rig(sphere))


def values_with(**faps: float) -> np.ndarray:
    out = np.zeros(69)
    for name, value in faps.items():
        out[int(name[1:])] = value
    return out


def test_zero_values_give_neutral_exactly(deformer: Deformer, sphere: np.ndarray) -> None:
    frames = deformer.deform(np.zeros((5, 69)))
    assert frames.dtype == np.float32 and frames.shape == (5, len(sphere), 3)
    assert np.array_equal(frames, np.broadcast_to(sphere.astype(np.float32), frames.shape))


@pytest.mark.parametrize("fap", [3, 6, 31])
def test_translation_moves_by_value_times_fapu(
    deformer: Deformer, sphere: np.ndarray, fap: int
) -> None:
    rig = synthetic_rig(sphere)
    table = rig["facedeftables"][str(fap)]
    ids, motion = np.asarray(table["vertices"]), np.asarray(table["motion"])
    value = 417.0
    moved = deformer.deform_frame(values_with(**{f"f{fap}": value}))
    expected = sphere.copy()
    expected[ids] += value * UNIT_SCALE[table["unit"]] * motion
    np.testing.assert_allclose(moved, expected, rtol=0, atol=ATOL)
    # The FDP (the centre, weight 1 up to the mesh's sampling) moves by v * FAPU / 1024.
    fdp = ids[np.argmax(np.linalg.norm(motion, axis=1))]
    step = np.linalg.norm(moved[fdp] - sphere[fdp])
    assert step == pytest.approx(value * UNIT_SCALE[table["unit"]] * np.linalg.norm(
        motion[ids == fdp][0]), abs=ATOL)


def test_translations_are_linear(deformer: Deformer, sphere: np.ndarray) -> None:
    a, b = values_with(f3=120.0, f6=-40.0), values_with(f31=300.0, f6=75.0)
    pa, pb, pab = (deformer.deform_frame(v) - sphere for v in (a, b, a + b))
    np.testing.assert_allclose(pab, pa + pb, rtol=0, atol=ATOL)
    np.testing.assert_allclose(deformer.deform_frame(2.5 * a) - sphere, 2.5 * pa, atol=ATOL)


def test_blocks_match_single_frames(deformer: Deformer) -> None:
    rng = np.random.default_rng(3)
    values = rng.normal(0.0, 200.0, (deformer.block + 7, 69))
    values[:, [23, 25, 48, 49, 50]] *= 100.0  # angles of up to ~0.5 rad
    whole = deformer.deform(values)
    for k in (0, deformer.block - 1, deformer.block + 6):
        np.testing.assert_allclose(whole[k], deformer.deform_frame(values[k]), atol=ATOL)
    streamed = np.concatenate([b.copy() for _, b in deformer.blocks(values)])
    np.testing.assert_array_equal(streamed, whole)


@pytest.mark.parametrize("head_weights", ["rigid", "neck"])
def test_head_rotation_hits_angle_and_keeps_distances(sphere: np.ndarray, head_weights) -> None:
    deformer = Deformer(sphere, synthetic_rig(sphere, head_weights=head_weights))
    angle = 0.3  # rad
    moved = deformer.deform_frame(values_with(f49=angle / 1e-5))
    centre = np.array([0.0, -8.0, 0.0])
    np.testing.assert_allclose(
        np.linalg.norm(moved - centre, axis=1), np.linalg.norm(sphere - centre, axis=1), atol=ATOL
    )
    top = np.argmax(sphere[:, 1])  # weight 1 in both rigs
    expected = (rotation_matrices(np.array([0.0, 1.0, 0.0]), np.array([angle]))[0]
                @ (sphere[top] - centre)) + centre
    np.testing.assert_allclose(moved[top], expected, atol=ATOL)


def test_head_composition_order_is_yaw_pitch_roll(deformer: Deformer, sphere: np.ndarray) -> None:
    pitch, yaw, roll = 0.2, -0.4, 0.1
    moved = deformer.deform_frame(values_with(f48=pitch / 1e-5, f49=yaw / 1e-5, f50=roll / 1e-5))
    rx, ry, rz = (rotation_matrices(np.eye(3)[k], np.array([a]))[0]
                  for k, a in ((0, pitch), (1, yaw), (2, roll)))
    centre = np.array([0.0, -8.0, 0.0])
    np.testing.assert_allclose(moved, (sphere - centre) @ (ry @ rx @ rz).T + centre, atol=ATOL)
    assert ROTATION_ORDER.index(50) < ROTATION_ORDER.index(48) < ROTATION_ORDER.index(49)


def test_eyeball_rotation_after_translations(deformer: Deformer, sphere: np.ndarray) -> None:
    rig = synthetic_rig(sphere)
    eye = np.asarray(rig["rotations"]["23"]["vertices"])
    centre = np.array([3.0, 3.0, 7.5])
    moved = deformer.deform_frame(values_with(f23=20000.0, f31=200.0))
    translated = deformer.deform_frame(values_with(f31=200.0))
    r = rotation_matrices(np.array([0.0, 1.0, 0.0]), np.array([0.2]))[0]
    np.testing.assert_allclose(moved[eye], (translated[eye] - centre) @ r.T + centre, atol=ATOL)


@pytest.mark.parametrize("keep, moving", [(49, 6), (25, 31)])
def test_a_head_or_eye_of_one_rotation_still_turns_the_translated_face(sphere, keep,
                                                                      moving) -> None:
    # A rig whose head (or eyeball) has only one of its rotations (hand-edited, another tool's)
    # still turns what the tables moved: played in the product like the jaw, the turn would
    # add to the neutral and a stretched corner (a raised brow) would not turn with the head
    # (the eye). Each translation is across its rotation's axis, so the turn changes it.
    rig = synthetic_rig(sphere)
    for fap in ((48, 50) if keep == 49 else (23,)):
        del rig["rotations"][str(fap)]
    deformer = Deformer(sphere, rig)
    entry = rig["rotations"][str(keep)]
    ids = np.asarray(entry["vertices"])
    angle = 0.3
    moved = deformer.deform_frame(values_with(**{f"f{moving}": 300.0, f"f{keep}": angle / 1e-5}))
    translated = deformer.deform_frame(values_with(**{f"f{moving}": 300.0}))
    r = rotation_matrices(np.asarray(entry["axis"], float), np.array([angle]))[0]
    centre = np.asarray(entry["center"], float)
    np.testing.assert_allclose(moved[ids], (translated[ids] - centre) @ r.T + centre,
                               atol=ATOL)


def test_rotate_per_vertex_matches_matrices() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(2, 50, 3)).astype(np.float32)
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    angles = rng.uniform(-1, 1, (2, 50))
    out = rotate_per_vertex(pts, np.zeros(3), axis, angles)
    for f in range(2):
        mats = rotation_matrices(axis, angles[f])
        np.testing.assert_allclose(out[f], np.einsum("mij,mj->mi", mats, pts[f]), atol=1e-5)


def test_morph_targets_are_displacement_at_value_one(
    deformer: Deformer, sphere: np.ndarray
) -> None:
    targets = deformer.morph_targets()
    assert sorted(targets) == deformer.translational == [3, 6, 31]
    moved = deformer.deform_frame(values_with(f6=1000.0))
    np.testing.assert_allclose(moved - sphere, 1000.0 * targets[6], atol=ATOL)


def test_matrix_is_motion_times_fapu(deformer: Deformer, sphere: np.ndarray) -> None:
    assert deformer.matrix.shape == (3 * len(sphere), 69)
    motion = np.asarray(synthetic_rig(sphere)["facedeftables"]["3"]["motion"])
    column = deformer.matrix[:, 3].toarray().ravel()
    assert np.abs(column).max() == pytest.approx(np.abs(motion).max() * 1.6 / 1024, rel=1e-6)


def test_bad_rig_and_values_raise(sphere: np.ndarray) -> None:
    rig = synthetic_rig(sphere)
    rig["facedeftables"]["3"]["vertices"][0] = len(sphere) + 5
    with pytest.raises(RigError, match="another mesh"):
        Deformer(sphere, rig)
    rig = synthetic_rig(sphere)
    rig["facedeftables"]["6"]["unit"] = "XX"
    with pytest.raises(RigError, match="unknown FAPU"):
        Deformer(sphere, rig)
    rig = synthetic_rig(sphere)
    rig["facedeftables"]["6"]["motion"] = [[1.0, 0.0]]
    with pytest.raises(RigError, match="motion must be"):
        Deformer(sphere, rig)
    deformer = Deformer(sphere, synthetic_rig(sphere))
    with pytest.raises(ValueError, match=r"\(f, 69\)"):
        deformer.deform(np.zeros((3, 68)))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        Deformer(sphere[:, :2], synthetic_rig(sphere))


def _rodrigues64(points: np.ndarray, center, axis, angles: np.ndarray) -> np.ndarray:
    """Reference: per-vertex Rodrigues in float64, ``points (f, m, 3)``, ``angles (f, m)``."""
    k = np.asarray(axis, dtype=np.float64)
    v = points - np.asarray(center, dtype=np.float64)
    a = angles[..., None]
    return (center + v * np.cos(a) + np.cross(k, v) * np.sin(a)
            + k * (v @ k)[..., None] * (1.0 - np.cos(a)))


def test_rigid_and_falloff_split_matches_per_vertex_rodrigues() -> None:
    """The fast path (rigid spans by one matrix per frame, the rest per vertex, untouched
    vertices inside a span restored) equals per-vertex Rodrigues on every joint vertex."""
    rng = np.random.default_rng(7)
    n = 3000
    vertices = rng.normal(0.0, 5.0, (n, 3))
    rig = synthetic_rig(vertices)
    del rig["rotations"]["23"], rig["rotations"]["25"]
    # Head: rigid chunks of varied lengths, a fall-off band, weights 0 and 1 - 5e-7, and
    # vertices outside the joint, all interleaved by id.
    head = np.sort(rng.choice(n, 2700, replace=False))
    weights = np.ones(head.size)
    for start in rng.choice(head.size - 40, 25, replace=False):
        weights[start : start + rng.integers(1, 40)] = rng.uniform(0.0, 1.0)
    weights[rng.choice(head.size, 30, replace=False)] = 0.0
    weights[rng.choice(head.size, 30, replace=False)] = 1.0 - 5e-7
    for fap, axis in ((48, [1.0, 0.2, 0.0]), (49, [0.0, 1.0, 0.3]), (50, [0.1, 0.0, 1.0])):
        rig["rotations"][str(fap)] = {
            "center": [0.5, -8.0, 0.2], "axis": axis, "radians_per_unit": 1e-5,
            "vertices": head.tolist(), "weights": weights.tolist(),
        }
    jaw = np.flatnonzero(vertices[:, 1] < -2.0)
    rig["rotations"]["3"] = {
        "center": [0.0, -1.0, 2.0], "axis": [1.0, 0.0, 0.0], "radians_per_unit": 1e-4,
        "vertices": jaw.tolist(), "weights": np.clip(rng.uniform(0, 2, jaw.size), 0, 1).tolist(),
    }
    eye = np.arange(100, 300)  # a contiguous rigid eyeball
    for fap, axis in ((23, [0.0, 1.0, 0.0]), (25, [1.0, 0.0, 0.0])):
        rig["rotations"][str(fap)] = {
            "center": [3.0, 3.0, 7.5], "axis": axis, "radians_per_unit": 1e-5,
            "vertices": eye.tolist(), "weights": [1.0] * eye.size,
        }
    deformer = Deformer(vertices, rig, block=16)
    assert any(j.spans for j in deformer.joints) and any(j.kept.size for j in deformer.joints)
    values = rng.normal(0.0, 200.0, (40, 69))
    values[:, [3, 23, 25, 48, 49, 50]] = rng.normal(0.0, 20000.0, (40, 6))
    values[:, 3] = np.abs(values[:, 3]) / 10.0  # open_jaw is unidirectional (clamped at 0)
    values[[0, 5, 17], :] = 0.0  # still frames inside moving blocks
    values[[9, 20], 48:51] = 0.0
    moved = deformer.deform(values)

    flat = Deformer(vertices, {**rig, "rotations": {}}).deform(values).astype(np.float64)
    # A one-rotation joint (the jaw) turns the neutral positions and adds its motion to the
    # translations' (played in the product); joints of several rotations turn the result.
    linear = [j for j in deformer.joints if len(j.rotations) == 1]
    for joint in linear + [j for j in deformer.joints if len(j.rotations) > 1]:
        rest = np.broadcast_to(vertices[joint.vertices], (len(values), joint.vertices.size, 3))
        pts = rest if joint in linear else flat[:, joint.vertices]
        for rot in joint.rotations:
            angles = values[:, rot.fap, None] * rot.radians_per_unit * joint.weights
            pts = _rodrigues64(pts, rot.center, rot.axis, angles)
        flat[:, joint.vertices] = flat[:, joint.vertices] + pts - rest if joint in linear \
            else pts
    np.testing.assert_allclose(moved, flat, rtol=0, atol=ATOL)
    # A frame with no value is the neutral exactly, whatever the rest of its block does.
    assert np.array_equal(moved[5], vertices.astype(np.float32))


def test_a_jaw_turned_past_the_series_turns_its_band_exactly() -> None:
    """A one-rotation joint plays in the product by a power series of its angle; beyond
    SERIES_LIMIT (an absurd value) the band turns per vertex: both equal Rodrigues."""
    from autofdp.animate.deform import SERIES_LIMIT

    rng = np.random.default_rng(3)
    vertices = rng.normal(0.0, 5.0, (800, 3))
    rig = synthetic_rig(vertices)
    rig["rotations"] = {"3": {
        "center": [0.0, -1.0, 2.0], "axis": [1.0, 0.0, 0.0], "radians_per_unit": 1e-3,
        "vertices": list(range(800)), "weights": rng.uniform(0.0, 1.0, 800).tolist()}}
    deformer = Deformer(vertices, rig)
    flat = Deformer(vertices, {**rig, "rotations": {}})
    weights = np.asarray(rig["rotations"]["3"]["weights"])
    for angle in (0.5 * SERIES_LIMIT, 2.5 * SERIES_LIMIT):
        values = np.zeros((1, 69))
        values[0, 3] = angle / 1e-3
        turned = _rodrigues64(vertices[None].astype(np.float64), np.array([0.0, -1.0, 2.0]),
                              np.array([1.0, 0.0, 0.0]), angle * weights[None])
        expected = flat.deform(values)[0] + turned[0] - vertices
        np.testing.assert_allclose(deformer.deform(values)[0], expected, rtol=0, atol=ATOL)


def test_a_second_interval_moves_negative_values_by_its_own_factors(sphere: np.ndarray) -> None:
    # MPEG-4's FaceDefTable with one interval border at 0: a value v < 0 moves by v * FAPU / 1024
    # times motion_negative, v >= 0 by motion (the lower lip slides back only when lowered).
    rig = synthetic_rig(sphere)
    table = rig["facedeftables"]["31"]
    ids, motion = np.asarray(table["vertices"]), np.asarray(table["motion"])
    negative = motion + np.abs(motion[:, 1:2]) * np.array([0.0, 0.0, -0.5])
    table["motion_negative"] = negative.tolist()
    two = Deformer(sphere, rig)
    scale = UNIT_SCALE[table["unit"]]
    for value, factors in ((300.0, motion), (-300.0, negative)):
        expected = sphere.copy()
        expected[ids] += value * scale * factors
        moved = two.deform(np.stack([values_with(f31=value), values_with(f31=value, f6=50.0)]))
        np.testing.assert_allclose(moved[0], expected, rtol=0, atol=ATOL)
        # the other FAPs add as before
        one = Deformer(sphere, synthetic_rig(sphere))
        np.testing.assert_allclose(moved[1] - moved[0],
                                   one.deform_frame(values_with(f6=50.0)) - sphere, atol=ATOL)
    # morph targets: the first interval's and what a negative value adds on top of it
    below = two.morph_targets(below_zero=True)
    assert sorted(below) == two.below_zero_faps == [31]
    v = -700.0
    np.testing.assert_allclose(two.deform_frame(values_with(f31=v)) - sphere,
                               v * two.morph_targets()[31] + min(v, 0.0) * below[31], atol=ATOL)
    table["motion_negative"] = negative[:-1].tolist()
    with pytest.raises(RigError, match="motion_negative"):
        Deformer(sphere, rig)


def test_an_animation_glb_plays_a_second_interval_as_its_own_target(sphere: np.ndarray) -> None:
    from autofdp.animate.gltf import build_morphs

    rig = synthetic_rig(sphere)
    table = rig["facedeftables"]["31"]
    motion = np.asarray(table["motion"])
    table["motion_negative"] = (motion * np.array([1.0, 1.0, 0.0]) + np.abs(motion[:, 1:2])
                                * np.array([0.0, 0.0, -0.5])).tolist()
    two = Deformer(sphere, rig)
    values = np.stack([values_with(f31=v, f6=40.0) for v in (-600.0, 0.0, 450.0)])
    morphs = build_morphs(two, values, np.arange(len(sphere)))
    assert "fap31_raise_l_i_eyebrow_negative" in morphs.names
    played = np.einsum("ft,tkc->fkc", morphs.weights, np.stack(morphs.targets))
    np.testing.assert_allclose(played, two.deform(values) - sphere, atol=1e-4)


def test_an_interval_above_a_border_moves_what_is_beyond_it_by_its_own_factors(
        sphere: np.ndarray) -> None:
    # A FaceDefTable with an interval border b > 0: 0 <= v <= b moves by v times motion, v > b
    # by b times motion plus (v - b) times motion_above (a large brow raise drags the forehead).
    from autofdp.animate.gltf import build_morphs

    rig = synthetic_rig(sphere)
    table = rig["facedeftables"]["31"]
    ids, motion = np.asarray(table["vertices"]), np.asarray(table["motion"])
    above = 0.5 * motion + np.abs(motion[:, 1:2]) * np.array([0.0, 0.0, -0.3])
    table["motion_above"], table["interval_border"] = above.tolist(), 120.0
    deformer = Deformer(sphere, rig)
    scale = UNIT_SCALE[table["unit"]]
    for value in (80.0, 120.0, 400.0, -300.0):
        expected = sphere.copy()
        expected[ids] += scale * (min(value, 120.0) * motion + max(value - 120.0, 0.0) * above)
        np.testing.assert_allclose(deformer.deform_frame(values_with(f31=value)), expected,
                                   rtol=0, atol=ATOL)
    assert deformer.above_faps == [31]
    # the animation GLB plays it as its own target, weighted by how far beyond the border
    values = np.stack([values_with(f31=v, f6=40.0) for v in (-600.0, 100.0, 450.0)])
    morphs = build_morphs(deformer, values, np.arange(len(sphere)))
    assert "fap31_raise_l_i_eyebrow_above" in morphs.names
    played = np.einsum("ft,tkc->fkc", morphs.weights, np.stack(morphs.targets))
    np.testing.assert_allclose(played, deformer.deform(values) - sphere, atol=1e-4)
    for bad, match in (({"interval_border": 0.0}, "interval_border"),
                       ({"motion_above": above[:-1].tolist()}, "motion_above")):
        broken = synthetic_rig(sphere)
        broken["facedeftables"]["31"].update({"motion_above": above.tolist(),
                                              "interval_border": 120.0, **bad})
        with pytest.raises(RigError, match=match):
            Deformer(sphere, broken)
