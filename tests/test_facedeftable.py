"""Tests for autofdp.rig.facedeftable and autofdp.rig.rotations: the paper's displacement,
directions, units, sparsity, and the rotational FAPs (eyeballs, head, jaw)."""

from __future__ import annotations

import numpy as np
import pytest
from test_regions import (
    CORPUS,
    flat_rig,
    ict_mesh,
    mediapipe_mesh,
    needs_corpus,
    polar_disc,
    read_obj,
    rig_from_vertices,
)

from autofdp.fapu import FaceFrame
from autofdp.geometry.components import connected_parts
from autofdp.resources import fap_table
from autofdp.rig import rotations
from autofdp.rig.assemble import animation_data
from autofdp.rig.facedeftable import (
    build_tables,
    carried_points,
    carried_weights,
    faps_of,
    forward_shares,
    translation_faps,
)
from autofdp.rig.regions import RegionBuilder


def apply_tables(vertices: np.ndarray, tables: dict, fapu: dict, values: dict) -> np.ndarray:
    """The documented deformation: v * fapu[unit] / 1024 * motion_i, summed over FAPs."""
    out = np.array(vertices, float)
    for fap, value in values.items():
        t = tables[fap]
        out[t.vertices] += value * fapu[t.unit + "0"] / 1024 * t.motion
    return out


def rotate(points: np.ndarray, centre: np.ndarray, axis: np.ndarray, angle: np.ndarray
           ) -> np.ndarray:
    """Rodrigues rotation of points (k, 3) by angle(s) (k,) about the axis through centre."""
    p = points - centre
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return centre + p * c + np.cross(axis, p) * s + axis * (p @ axis)[:, None] * (1 - c)


def tilted_disc_rig() -> tuple[np.ndarray, np.ndarray, dict]:
    """The polar disc turned by an arbitrary rotation, with the face frame turned with it, so the
    Table C-1 directions in mesh coordinates are not the mesh axes."""
    v, f = polar_disc()
    angle = 0.7
    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    rot = rotate(np.eye(3), np.zeros(3), axis, np.full(3, angle))  # rows: R e_i
    v = v @ rot
    rig = flat_rig(v, 0)
    rig["frame"] = {"origin": [0.0, 0.0, 0.0], "x": rot[0].tolist(), "y": rot[1].tolist(),
                    "z": rot[2].tolist()}
    return v, f, rig


def test_fap_moves_its_fdp_exactly_along_table_c1():
    # Every translational FAP driven by the disc's FDPs: its FDP moves by exactly
    # v * FAPU / 1024 along the Table C-1 direction turned into mesh coordinates (float64
    # round-off only: 1e-12 of the unit).
    v, f, rig = tilted_disc_rig()
    frame = FaceFrame.from_dict(rig["frame"])
    builder = RegionBuilder(v, f, rig, barriers=False)
    regions = {k: builder.build(k, radius=0.55) for k in rig["fdp"]}
    tables = build_tables(regions, rig)
    assert set(tables) == {fap for fap, (fdp, _, _) in translation_faps().items()
                           if fdp in rig["fdp"]}
    value = 317.0
    depth = frame.to_mesh_direction(np.array([0.0, 0.0, 1.0]))
    for fap, table in tables.items():
        row = fap_table()[fap]
        table_direction = frame.to_mesh_direction(
            np.array([float(row[k]) for k in ("dx", "dy", "dz")]))
        # a raise that comes forward (motion_fields.csv's `forward`) adds the face's z at right
        # angles to Table C-1's direction, which it keeps exactly
        direction = table_direction + forward_shares().get(fap, 0.0) * depth
        moved = apply_tables(v, tables, rig["fapu"], {fap: value})
        unit = rig["fapu"][f"{row['unit']}0"]
        expected = v[0] + value * unit / 1024 * direction
        assert (moved[0] - v[0]) @ table_direction == pytest.approx(value * unit / 1024)
        np.testing.assert_allclose(moved[0], expected, atol=1e-12 * unit)
        # Vertices outside the region do not move at all.
        outside = np.setdiff1d(np.arange(len(v)), table.vertices)
        assert len(outside) > 0
        assert (moved[outside] == v[outside]).all()
        # Inside, each vertex moves along the same direction by at most its region's weight
        # (the group's FAPs share it out: facedeftable.blend_group), the FDP by exactly 1.
        # A FAP that carries other points (motion_fields.csv) has their regions' envelope.
        norm = np.linalg.norm(table.motion, axis=1)
        if fap in carried_points():
            assert norm[0] == pytest.approx(1.0) and (norm <= 1.0 + 1e-12).all()
        else:
            w = regions[table.fdp].weights
            length = np.linalg.norm(direction)
            assert norm[0] == pytest.approx(length) and (norm <= length * w + 1e-12).all()
        np.testing.assert_allclose(np.cross(table.motion, direction), 0.0, atol=1e-12)


def test_squeeze_draws_the_brow_as_one_sheet():
    # squeeze_l_eyebrow (37) is Table C-1's motion of 4.1; the corrugator draws the middle of
    # the brow (4.3) in with it (motion_fields.csv `carries`). Brow points 0.3 apart on the
    # flat disc, regions of radius 0.2: without the carry, 4.3 would stay still; 4.5, not
    # carried, does.
    v, f = polar_disc()
    rig = flat_rig(v, 0)
    brow = {"4.1": 0, "4.3": 1 + 2 * 24, "4.5": 1 + 5 * 24}  # centre, ring 3 and ring 6, x > 0
    rig["fdp"] = {k: {"vertex": i, "position": v[i].tolist()} for k, i in brow.items()}
    builder = RegionBuilder(v, f, rig, barriers=False)
    regions = {k: builder.build(k, radius=0.2) for k in brow}
    assert carried_points()[37] == ("4.3",)
    tables = build_tables(regions, rig)
    value = 200.0
    moved = apply_tables(v, tables, rig["fapu"], {37: value})
    step = value * rig["fapu"]["ES0"] / 1024 * np.array([-1.0, 0.0, 0.0])
    for k in ("4.1", "4.3"):
        np.testing.assert_allclose(moved[brow[k]] - v[brow[k]], step, atol=1e-12, err_msg=k)
    assert np.allclose(moved[brow["4.5"]], v[brow["4.5"]])
    # The sheet is the regions' envelope: the union of their vertices, within (0, 1].
    sheet = [regions["4.1"], regions["4.3"]]
    ids, w = carried_weights(sheet)
    union = np.unique(np.concatenate([r.vertices for r in sheet]))
    assert ids[0] == 0 and set(ids) == set(union) and len(ids) == len(union)
    assert (w > 0).all() and (w <= 1.0).all()
    # The raises of the same points are still Table C-1's own regions, each point alone.
    raised = apply_tables(v, tables, rig["fapu"], {33: value})
    assert np.allclose(raised[brow["4.1"]], v[brow["4.1"]])


def test_open_jaw_uses_mns_as_table_c1_says():
    # The paper's text scales open_jaw with MW0; Table C-1 says MNS; we follow the table.
    v, f, rig = tilted_disc_rig()
    region = RegionBuilder(v, f, rig, barriers=False).build("2.1", radius=0.5)
    tables = build_tables({"2.1": region}, rig)
    assert tables[3].unit == "MNS"
    assert tables[15].unit == "MW"
    assert 3 not in build_tables({"2.1": region}, rig, exclude={3})


def test_missing_fdps_have_no_tables_and_only_translations_are_tabulated():
    v, f, rig = tilted_disc_rig()
    regions = {k: RegionBuilder(v, f, rig, barriers=False).build(k, 0.3) for k in rig["fdp"]}
    del rig["fdp"]["2.2"]
    tables = build_tables(regions, rig)
    assert not set(faps_of("2.2")) & set(tables)  # 2.2 is missing from the rig
    kinds = {fap_table()[fap]["kind"] for fap in tables}
    assert kinds == {"translation"}
    assert 23 not in tables and 48 not in tables


@needs_corpus
def test_ict_tables_and_fdp_displacement():
    vertices, faces, info = ict_mesh()
    rig = info["rig"]
    builder = RegionBuilder(vertices, faces, rig)
    regions = builder.build_all()
    tables = build_tables(regions, rig)
    frame = FaceFrame.from_dict(rig["frame"])
    assert {4, 5, 19, 20, 21, 22, 31, 51, 52, 53, 54} <= set(tables)
    for fap in (4, 5, 19, 21, 53, 63):
        t = tables[fap]
        row = fap_table()[fap]
        direction = frame.to_mesh_direction(np.array([float(row[k]) for k in ("dx", "dy", "dz")]))
        moved = apply_tables(vertices, tables, rig["fapu"], {fap: -200.0})
        fdp_vertex = rig["fdp"][t.fdp]["vertex"]
        step = -200.0 * rig["fapu"][t.unit + "0"] / 1024 * direction
        np.testing.assert_allclose(moved[fdp_vertex] - vertices[fdp_vertex], step, atol=1e-12)
        untouched = np.ones(len(vertices), bool)
        untouched[t.vertices] = False
        assert (moved[untouched] == vertices[untouched]).all()


# ----------------------------------------------------------------------------------------------
# rotations


@needs_corpus
def test_ict_eyeballs_head_and_jaw():
    vertices, faces, info = ict_mesh()
    rig = info["rig"]
    builder = RegionBuilder(vertices, faces, rig)
    rots = rotations.build_rotations(vertices, faces, rig, {}, builder=builder)
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = rig["fapu"]["ES0"]
    assert {"23", "24", "25", "26", "48", "49", "50", "3"} <= set(rots)
    assert rots["notes"]["eyeballs"].startswith("eyeballs found")
    for fap, pupil in (("23", "3.5"), ("24", "3.6")):
        entry = rots[fap]
        ids = set(entry["vertices"].tolist())
        # The eyeball is ICT's eyeball range and contains the pupil; its centre is an eyeball
        # radius (~12 mm = 0.19 ES0, accept 0.1-0.3) behind the pupil.
        assert rig["fdp"][pupil]["vertex"] in ids
        # Both shells of the ball (ICT: the sclera and a clear outer shell, two parts), not the
        # skin and not the films along the lids.
        parts = connected_parts(faces, len(vertices))
        turned = np.unique(parts[list(ids)])
        assert len(turned) >= 2 and parts[rig["fdp"]["3.1"]["vertex"]] not in turned
        assert all(np.isin(np.flatnonzero(np.isin(parts, turned)), list(ids)))
        depth = np.linalg.norm(vertices[rig["fdp"][pupil]["vertex"]] - entry["center"])
        assert 0.1 * es0 < depth < 0.3 * es0
        # Positive yaw turns the pupil towards the face's left (+x of the face frame).
        p = vertices[[rig["fdp"][pupil]["vertex"]]]
        turned = rotate(p, entry["center"], entry["axis"], np.array([2000 * entry[
            "radians_per_unit"]]))
        assert frame.to_face(turned)[0, 0] > frame.to_face(p)[0, 0]
    # Positive pitch (25) turns the pupil down; positive head roll (50) lifts the face's left.
    e = rots["25"]
    p = vertices[[rig["fdp"]["3.5"]["vertex"]]]
    turned = rotate(p, e["center"], e["axis"], np.array([2000 * e["radians_per_unit"]]))
    assert frame.to_face(turned)[0, 1] < frame.to_face(p)[0, 1]
    e = rots["50"]
    p = vertices[[rig["fdp"]["3.7"]["vertex"]]]
    turned = rotate(p, e["center"], e["axis"], np.array([5000 * e["radians_per_unit"]]))
    assert frame.to_face(turned)[0, 1] > frame.to_face(p)[0, 1]
    # Head: weight 1 on the face, and falling smoothly (< 1) somewhere down the neck.
    head = rots["48"]
    w = np.zeros(len(vertices))
    w[head["vertices"]] = head["weights"]
    assert (w[[rig["fdp"][k]["vertex"] for k in rig["fdp"]]] == 1).all()
    assert ((w >= 0) & (w <= 1)).all()
    height = frame.to_face(vertices)[:, 1]
    assert (w[height < np.percentile(height, 1)] == 0).all()  # the neck's bottom stays
    assert ((w > 0) & (w < 1)).sum() > 100
    # Jaw: at rotations.JAW_REFERENCE_VALUE the chin drops exactly that many MNS0/1024 (Table
    # C-1's open_jaw is down); the upper lip stays.
    jaw = rots["3"]
    chin = frame.to_face(vertices[rig["fdp"]["2.1"]["vertex"]][None])[0] - \
        frame.to_face(np.asarray(jaw["center"])[None])[0]
    angle = jaw["radians_per_unit"] * rotations.JAW_REFERENCE_VALUE
    drop = chin[2] * np.sin(angle) + chin[1] * (1 - np.cos(angle))
    assert drop == pytest.approx(rotations.JAW_REFERENCE_VALUE * rig["fapu"]["MNS0"] / 1024,
                                 rel=1e-9)  # solved in closed form: float64 round-off only
    jw = np.zeros(len(vertices))
    jw[jaw["vertices"]] = jaw["weights"]
    upper = info["sets"]["upper lip"]
    lower = info["sets"]["lower lip"]
    # The upper lip stays in the middle half of the mouth; towards the corners, which stretch
    # between the jaws, it takes less than a third of the turn.
    x = frame.to_face(vertices[upper])[:, 0]
    half_width = 0.5 * rig["fapu"]["MW0"]
    assert (jw[upper[np.abs(x) < 0.5 * half_width]] == 0).all()
    assert jw[upper].max() < 1 / 3
    # The lower lip turns with the jaw, fully in the middle half and less towards the corners.
    x = frame.to_face(vertices[lower])[:, 0]
    assert jw[lower[np.abs(x) < 0.5 * half_width]].min() > 0.9
    assert np.median(jw[lower]) > 0.8


@needs_corpus
def test_mediapipe_has_iris_discs_without_eyeballs_and_a_note():
    # Each iris is its own five-vertex part with no ball behind: it turns about an estimate.
    vertices, faces, info = mediapipe_mesh()
    data = animation_data(vertices, faces, info["rig"])
    rots = data["rotations"]
    assert {"23", "24", "25", "26"} <= set(rots)
    assert all(len(rots[k]["vertices"]) == 5 for k in ("23", "24", "25", "26"))
    assert "iris discs at 3.5, 3.6" in data["animation_notes"]["eyeballs"]
    assert "estimated eyeball centre" in data["animation_notes"]["lids"]
    assert {"48", "49", "50", "3"} <= set(rots)
    assert "3" not in data["facedeftables"]  # the jaw is a rotation by default
    translated = animation_data(vertices, faces, info["rig"], jaw="translation")
    assert "3" in translated["facedeftables"] and "3" not in translated["rotations"]


#: FDP vertices of the MakeHuman base mesh (groups autofdp.io.mesh.MAKEHUMAN_FACE_GROUPS), as
#: ``autofdp label`` placed them, checked by eye on the overview picture; only the points the
#: head rotation needs.
MAKEHUMAN_FDPS = {"2.1": 11830, "2.2": 474, "2.3": 493, "2.4": 7179, "2.5": 419, "3.5": 14661,
                  "3.6": 14670, "3.7": 11499, "3.8": 73, "3.11": 6854, "3.12": 14700,
                  "3.1": 14607, "3.3": 7762, "3.2": 1, "3.4": 6772, "8.3": 7174, "8.4": 424,
                  "9.15": 317, "7.1": 701}
MAKEHUMAN_GROUPS = ("body", "helper-l-eye", "helper-r-eye", "helper-upper-teeth",
                    "helper-lower-teeth", "helper-tongue")


@needs_corpus
def test_makehuman_body_below_the_neck_does_not_turn_with_the_head():
    vertices, faces = read_obj(CORPUS / "makehuman_base" / "base.obj", MAKEHUMAN_GROUPS)
    rig = rig_from_vertices(vertices, MAKEHUMAN_FDPS)
    builder = RegionBuilder(vertices, faces, rig, barriers=False)
    rots = rotations.build_rotations(vertices, faces, rig, {}, builder=builder)
    head = rots["49"]
    w = np.zeros(len(vertices))
    w[head["vertices"]] = head["weights"]
    face_y = builder.face_coords[:, 1]
    es0 = rig["fapu"]["ES0"]
    chin_y = face_y[rig["fdp"]["2.1"]["vertex"]]
    # Everything more than 1.5 ES0 (about 9.5 cm) below the chin -- shoulders, chest, arms,
    # legs -- has weight exactly 0; the face has weight 1.
    assert (w[face_y < chin_y - 1.5 * es0] == 0).all()
    assert (face_y < chin_y - 1.5 * es0).sum() > 10000
    assert (w[[v for v in MAKEHUMAN_FDPS.values()]] == 1).all()
