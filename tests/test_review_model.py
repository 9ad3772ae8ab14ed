"""Tests for autofdp.review.model: a session of edits, undo/redo, save, reload, --keep-manual.

The rig is a ground-truth rig of the project's own demo face (vertex i < 468 of
``autofdp/data/demo/astronaut_face.obj`` is MediaPipe landmark i, so
``autofdp/data/fdp_landmarks.csv`` gives the FDPs exactly) with real regions and FaceDefTables
from :mod:`autofdp.rig.regions`; it does not depend on the landmark detector.
tests/test_review_window.py uses the same helper.
"""

from __future__ import annotations

import copy
import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from autofdp.animate.deform import N_COLUMNS, Deformer
from autofdp.fapu import face_frame, measure_fapu
from autofdp.io.mesh import FaceMesh, load_mesh
from autofdp.io.rigfile import dumps_rig, read_rig
from autofdp.resources import fdp_points, read_table
from autofdp.review.model import LOW_CONFIDENCE, ReviewModel, fdp_sort_key
from autofdp.rig.facedeftable import faps_of, groups_of, translation_faps
from autofdp.workflow import keep_manual_fdps

FIXTURE = Path(__file__).resolve().parents[1] / "autofdp" / "data" / "demo" / "astronaut_face.obj"
#: Labelled with a low confidence (red), a middling one (amber); left missing (placeable).
LOW, AMBER, MISSING = "3.1", "2.10", "4.6"


@cache
def _fixture_mesh() -> FaceMesh:
    return load_mesh(FIXTURE)


@cache
def _fixture_rig_text() -> str:
    """The ground-truth rig of the fixture face as rig-file text (built once per session)."""
    from autofdp.rig.assemble import animation_data

    mesh = _fixture_mesh()
    v = mesh.vertices
    fdps: dict[str, int] = {}
    for row in read_table("fdp_landmarks.csv"):
        ids = [int(i) for i in row["landmarks"].split()]
        if max(ids) < 468:  # 468+ are the fixture's margin rings, not the iris model's points
            centre = v[ids].mean(axis=0)
            fdps[row["fdp"]] = int(np.argmin(np.linalg.norm(v - centre, axis=1)))
    # no iris landmarks on the fixture: the pupils are the centres of the eye contours
    for pupil, ring in (("3.5", ("3.7", "3.11", "3.1", "3.3")),
                        ("3.6", ("3.8", "3.12", "3.2", "3.4"))):
        centre = np.mean([v[fdps[i]] for i in ring], axis=0)
        fdps[pupil] = int(np.argmin(np.linalg.norm(v - centre, axis=1)))
    del fdps[MISSING]
    positions = {k: v[i] for k, i in fdps.items()}
    frame = face_frame(positions)
    fapu, _ = measure_fapu(positions, frame)
    confidence = {LOW: 0.3, AMBER: 0.5}
    rig = {
        "format": "autofdp-rig", "version": 1, "generator": "tests/test_review_model.py",
        "mesh": {"path": FIXTURE.name, "sha256": mesh.sha256, "vertices": len(v),
                 "faces": len(mesh.faces)},
        "frame": frame.as_dict(), "fapu": fapu,
        "fdp": {k: {"vertex": i, "position": v[i].tolist(), "confidence": confidence.get(k, 0.9),
                    "source": "auto", "method": "ground truth"}
                for k, i in sorted(fdps.items(), key=lambda kv: fdp_sort_key(kv[0]))},
        "missing": {k: "not on the fixture" for k in sorted(set(fdp_points()) - set(fdps),
                                                            key=fdp_sort_key)},
    }
    rig.update(animation_data(v, mesh.faces, rig))
    return dumps_rig(rig)


def write_fixture_rig(folder: Path) -> tuple[FaceMesh, Path]:
    """The fixture mesh and its ground-truth rig written to ``folder/astronaut.rig.json``."""
    path = folder / "astronaut.rig.json"
    path.write_text(_fixture_rig_text(), encoding="utf-8")
    return _fixture_mesh(), path


@pytest.fixture
def opened(tmp_path: Path) -> tuple[ReviewModel, Path]:
    mesh, path = write_fixture_rig(tmp_path)
    return ReviewModel(mesh.vertices, mesh.faces, read_rig(path), path=path), path


def _neighbour(model: ReviewModel, vertex: int) -> int:
    """A vertex sharing a triangle with ``vertex`` (a small, realistic correction)."""
    faces = model.faces[(model.faces == vertex).any(axis=1)]
    return int(next(v for v in faces.ravel() if v != vertex))


def _entry_json(section: dict, key: str) -> str | None:
    return json.dumps(section[key]) if key in section else None


# ----------------------------------------------------------------------------------------------
# the acceptance session


def test_session_of_edits_undo_redo_save_reload(opened):
    model, path = opened
    original = read_rig(path)
    assert not model.dirty

    # 1. move the upper-lip midpoint one vertex over
    model.select("2.2")
    old_vertex = model.rig["fdp"]["2.2"]["vertex"]
    target = _neighbour(model, old_vertex)
    assert model.move_to_vertex(target)
    assert model.dirty
    # 2. widen a mouth corner's region
    model.select("8.3")
    radius = model.radius()
    assert model.set_radius(1.25 * radius)
    # 3. place the missing brow point, then a mistaken move of 2.1 that is undone
    model.select(MISSING)
    brow = model.nearest_vertex(model.position("4.4") + [-0.5, 0.0, 0.0])
    assert model.move_to_vertex(brow)
    model.select("2.1")
    model.move_to_vertex(_neighbour(model, model.rig["fdp"]["2.1"]["vertex"]))
    assert model.undo().fdp == "2.1" and model.selected == "2.1"
    assert model.redo().fdp == "2.1"
    assert model.undo().fdp == "2.1"
    assert model.can_redo
    assert len(model.history) == 3 and model.history[0] == f"move 2.2 at vertex {target}"
    assert model.history[2] == f"place {MISSING} at vertex {brow}"

    saved = model.save()
    assert saved == path and not model.dirty
    after = read_rig(path)

    # changed FDPs: moved, manual, confident; the placed one no longer missing
    assert after["fdp"]["2.2"]["vertex"] == target
    assert after["fdp"]["2.2"]["position"] == model.vertices[target].tolist()
    for fdp in ("2.2", MISSING):
        assert after["fdp"][fdp]["source"] == "manual"
        assert after["fdp"][fdp]["confidence"] == 1.0
    assert MISSING not in after["missing"] and MISSING in original["missing"]
    assert after["fdp"]["2.1"] == original["fdp"]["2.1"]  # the undone move left no trace

    # regions rebuilt: centred on the new vertex, the new radius, the new brow region
    assert after["regions"]["2.2"]["vertex"] == target
    assert after["regions"]["2.2"]["vertices"][0] == target
    assert after["regions"]["8.3"]["radius"] == pytest.approx(1.25 * radius, rel=1e-5)
    assert after["regions"][MISSING]["vertex"] == brow
    changed_tables = {str(f) for fdp in ("2.2", "8.3", MISSING) for f in faps_of(fdp)}
    for fap in changed_tables & set(after["facedeftables"]):
        assert after["facedeftables"][fap] != original["facedeftables"].get(fap)
    assert changed_tables & set(after["facedeftables"])

    # untouched parts byte-identical
    for fdp in set(original["fdp"]) - {"2.2", "8.3"}:
        assert _entry_json(after["fdp"], fdp) == _entry_json(original["fdp"], fdp), fdp
    for fdp in set(original["regions"]) - {"2.2", "8.3"}:
        assert _entry_json(after["regions"], fdp) == _entry_json(original["regions"], fdp), fdp
    # The tables around the edited points may change too: the FAPs sharing a group with theirs
    # (their weights are shared out) and the fields that reach an edited point (they clear
    # it). Every other table is byte-identical.
    edited = {original["fdp"][f]["vertex"] for f in ("2.2", "8.3")} | \
        {after["fdp"][f]["vertex"] for f in ("2.2", "8.3")}
    groups = {g_fap for g in groups_of(translation_faps()) for g_fap in g
              if {int(f) for f in changed_tables} & set(g)}
    around = {fap for fap, t in original["facedeftables"].items()
              if int(fap) in groups or edited & set(t["vertices"])}
    for fap in set(original["facedeftables"]) - changed_tables - around:
        assert (_entry_json(after["facedeftables"], fap)
                == _entry_json(original["facedeftables"], fap)), fap
    assert set(original["facedeftables"]) - changed_tables - around  # not vacuous
    for key in ("format", "version", "generator", "mesh", "frame", "fapu"):
        assert json.dumps(after[key]) == json.dumps(original[key])
    assert after["fdp"]["8.3"] == original["fdp"]["8.3"]  # a radius edit leaves the point alone


def test_undo_everything_restores_the_file_byte_for_byte(opened):
    model, path = opened
    text = path.read_text(encoding="utf-8")
    model.select(MISSING)
    model.move_to_vertex(model.nearest_vertex(model.position("4.4")))
    model.select("2.3")
    model.scale_radius(0.8)
    model.move_to_vertex(_neighbour(model, model.rig["fdp"]["2.3"]["vertex"]))
    while model.undo():
        pass
    assert not model.dirty
    model.save()
    assert path.read_text(encoding="utf-8") == text


def test_dirty_follows_the_saved_state(opened):
    model, path = opened
    model.select("2.2")
    model.scale_radius(1.1)
    assert model.dirty
    model.save()
    assert not model.dirty
    model.undo()
    assert model.dirty  # the file has the radius, the model not
    model.redo()
    assert not model.dirty  # back to exactly what was saved
    model.undo()
    model.scale_radius(0.9)  # a new branch: the saved state is unreachable
    assert model.dirty and not model.can_redo


def test_save_as_writes_elsewhere_and_keeps_the_original(opened, tmp_path):
    model, path = opened
    text = path.read_text(encoding="utf-8")
    model.select("2.2")
    model.move_to_vertex(_neighbour(model, model.rig["fdp"]["2.2"]["vertex"]))
    other = tmp_path / "copy.rig.json"
    assert model.save(other) == other
    assert model.path == other and not model.dirty
    assert path.read_text(encoding="utf-8") == text
    assert read_rig(other)["fdp"]["2.2"]["source"] == "manual"


def test_move_to_an_exact_surface_point(opened):
    model, _ = opened
    model.select("9.3")
    vertex = model.rig["fdp"]["9.3"]["vertex"]
    point = model.vertices[vertex] + [0.01, 0.0, 0.0]
    assert model.move_to_vertex(vertex, point)
    assert model.rig["fdp"]["9.3"]["position"] == pytest.approx(point.tolist())
    assert model.rig["fdp"]["9.3"]["vertex"] == vertex
    assert not model.move_to_vertex(vertex, point)  # same place: nothing recorded
    assert len(model.history) == 1


def test_keep_manual_keeps_the_reviewed_fdps(opened):
    """`autofdp label --keep-manual`: a fresh labelling keeps what review placed."""
    model, path = opened
    fresh = read_rig(path)  # stands for the new automatic labelling
    model.select("2.2")
    model.move_to_vertex(_neighbour(model, model.rig["fdp"]["2.2"]["vertex"]))
    model.select(MISSING)
    model.move_to_vertex(model.nearest_vertex(model.position("4.4")))
    model.save()
    kept = keep_manual_fdps(fresh, read_rig(path))
    assert sorted(kept) == sorted(["2.2", MISSING]) == sorted(model.changed_fdps())
    assert fresh["fdp"]["2.2"] == model.rig["fdp"]["2.2"]
    assert MISSING in fresh["fdp"] and MISSING not in fresh["missing"]


# ----------------------------------------------------------------------------------------------
# queries


def test_status_confidence_and_problems(opened):
    model, _ = opened
    assert model.status("2.1") == "auto"
    assert model.status(MISSING) == "missing"
    assert model.low_confidence(LOW) and not model.low_confidence(AMBER)
    assert model.confidence(LOW) < LOW_CONFIDENCE <= model.confidence(AMBER)
    assert not model.low_confidence(MISSING) and model.confidence(MISSING) is None
    assert LOW in model.problems() and MISSING in model.problems()
    assert "2.1" not in model.problems()
    model.select(LOW)
    model.move_to_vertex(_neighbour(model, model.rig["fdp"][LOW]["vertex"]))
    assert model.status(LOW) == "manual" and not model.low_confidence(LOW)
    with pytest.raises(KeyError):
        model.status("99.1")


def test_selection_cycles_in_numeric_order(opened):
    model, _ = opened
    ids = model.fdp_ids
    assert ids.index("2.9") < ids.index("2.10")
    model.select(ids[-1])
    assert model.select_next() == ids[0]
    assert model.select_next(-1) == ids[-1]
    model.select("2.1")
    first_problem = model.select_next(problems_only=True)
    assert first_problem in model.problems()
    with pytest.raises(KeyError):
        model.select("12.1")


def test_nearest_fdp_and_vertex(opened):
    model, _ = opened
    point = model.position("9.3") + [0.02, 0.0, 0.0]
    assert model.nearest_fdp(point) == "9.3"
    assert model.nearest_fdp(point + 100.0, max_distance=1.0) is None
    vertex = model.rig["fdp"]["9.3"]["vertex"]
    assert model.nearest_vertex(model.vertices[vertex] + 1e-4) == vertex
    tri = model.faces[0]
    assert model.nearest_vertex(model.vertices[tri[1]], candidates=tri) == tri[1]


def test_faps_for_reads_table_c1(opened):
    model, _ = opened
    # Table C-1: open_jaw, thrust_jaw, shift_jaw move 2.1; the left eyeball's yaw, pitch, thrust
    # and the pupil's dilation move 3.5; no FAP moves 11.6 (the back of the skull).
    assert model.faps_for("2.1") == [3, 14, 15]
    model.select("3.5")
    assert model.faps_for() == [23, 25, 27, 29]
    assert model.faps_for("11.6") == []


def test_region_weights_colour_map_data(opened):
    model, _ = opened
    model.select("2.2")
    weights = model.region_weights()
    region = model.rig["regions"]["2.2"]
    assert weights.shape == (len(model.vertices),) and weights.dtype == np.float64
    assert weights[region["vertex"]] == 1.0
    # (weights are stored to 6 decimals, so a border vertex may hold an exact 0)
    assert set(np.flatnonzero(weights)) <= set(region["vertices"])
    np.testing.assert_array_equal(weights[region["vertices"]], region["weights"])
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    assert not model.region_weights(MISSING).any()


# ----------------------------------------------------------------------------------------------
# FAP preview


def test_preview_plays_what_animate_plays(opened):
    """Every FAP the rig drives, at both signs: the preview is the animation's Deformer (the
    same float32 product, blended overlapping regions, rotations), so equal to float32 rounding.
    """
    model, _ = opened
    deformer = Deformer(model.vertices, model.rig)
    faps = deformer.translational + deformer.rotational
    assert 4 in faps and len(faps) > 10
    differs_from_raw_table = False
    # the Deformer works in float32: a few roundings of the largest coordinate
    tolerance = 4 * np.finfo(np.float32).eps * np.abs(model.vertices).max()
    for fap in faps:
        value = 20000.0 if fap in deformer.rotational else 300.0
        for signed in (value, -value):
            values = np.zeros(N_COLUMNS)
            values[fap] = signed
            expected = deformer.deform_frame(values)
            moved = model.preview(fap, signed)
            assert moved.shape == model.vertices.shape and moved.dtype == np.float64
            np.testing.assert_allclose(moved, expected, rtol=0, atol=tolerance)
        table = model.rig["facedeftables"].get(str(fap))
        if table is not None:  # the raw FaceDefTable, without the play-time blending
            raw = np.zeros_like(model.vertices)
            raw[table["vertices"]] = np.asarray(table["motion"])
            played = (moved - model.vertices) / -value
            differs_from_raw_table |= not np.allclose(played / _fapu(model, table), raw,
                                                      atol=1e-4)
    # the fixture's joined lips overlap: some FAP plays other than its raw table
    assert differs_from_raw_table
    assert model.preview(4, 0.0) == pytest.approx(model.vertices)
    assert model.previewable(4) and not model.previewable(1)


def _fapu(model: ReviewModel, table: dict) -> float:
    return model.rig["fapu"][str(table["unit"]).removesuffix("0") + "0"] / 1024


def test_preview_follows_an_edit_and_its_undo(opened):
    model, _ = opened
    before = model.preview(4, 300.0)
    model.select("2.2")
    model.scale_radius(1.5)
    widened = model.preview(4, 300.0)
    assert np.count_nonzero(np.linalg.norm(widened - model.vertices, axis=1)) > np.count_nonzero(
        np.linalg.norm(before - model.vertices, axis=1))
    model.undo()
    np.testing.assert_array_equal(model.preview(4, 300.0), before)


def test_preview_of_a_rotation_keeps_distances_to_the_centre(opened):
    model, _ = opened
    # A pure rotation: the top lids' FAPs also pull the bottom lid (a table).
    rotations = {k: r for k, r in model.rig.get("rotations", {}).items()
                 if "axis" in r and k not in model.rig.get("facedeftables", {})}
    if not rotations:
        pytest.skip("the fixture rig has no rotations")
    fap, entry = next(iter(rotations.items()))
    moved = model.preview(int(fap), 20000.0)
    ids = np.asarray(entry["vertices"])
    centre = np.asarray(entry["center"])
    np.testing.assert_allclose(np.linalg.norm(moved[ids] - centre, axis=1),
                               np.linalg.norm(model.vertices[ids] - centre, axis=1),
                               atol=1e-5)  # the animation's float32 rotation of ~7-unit points
    assert np.abs(moved - model.vertices).max() > 0
    assert model.previewable(int(fap)) and not model.previewable(1)


# ----------------------------------------------------------------------------------------------
# errors and injection


def test_edits_need_a_selection_and_valid_values(opened):
    model, _ = opened
    with pytest.raises(ValueError, match="no feature point selected"):
        model.move_to_vertex(0)
    model.select("2.2")
    with pytest.raises(ValueError, match="outside"):
        model.move_to_vertex(len(model.vertices))
    with pytest.raises(ValueError, match="positive"):
        model.set_radius(0.0)
    model.select(MISSING)
    with pytest.raises(ValueError, match="missing"):
        model.set_radius(1.0)
    assert not model.dirty and model.history == []
    assert model.undo() is None and model.redo() is None


def test_builder_is_injected_and_made_once_lazily(opened):
    """Dependency injection: a fake builder and rebuild stand in for autofdp.rig.regions."""
    model, path = opened
    made, calls = [], []

    def factory(vertices, faces, rig):
        made.append(len(vertices))
        return "fake builder"

    def rebuild(builder, rig, fdp_id, radius=None):
        calls.append((builder, fdp_id, radius))
        vertex = rig["fdp"][fdp_id]["vertex"]
        regions = dict(rig["regions"])
        regions[fdp_id] = {"vertex": vertex, "radius": radius or 1.0, "falloff": "linear",
                           "vertices": [vertex], "distances": [0.0], "weights": [1.0]}
        return {"regions": regions, "facedeftables": dict(rig["facedeftables"]),
                "rotations": dict(rig.get("rotations", {}))}

    fake = ReviewModel(model.vertices, model.faces, copy.deepcopy(model.rig), path=path,
                       builder_factory=factory, rebuild=rebuild, has_radius=lambda fdp: True)
    assert made == []  # nothing precomputed when the window opens
    fake.select("2.2")
    fake.move_to_vertex(5)
    fake.set_radius(2.5)
    assert made == [len(model.vertices)]
    assert calls == [("fake builder", "2.2", None), ("fake builder", "2.2", 2.5)]
    assert fake.rig["regions"]["2.2"] == {"vertex": 5, "radius": 2.5, "falloff": "linear",
                                          "vertices": [5], "distances": [0.0], "weights": [1.0]}
    fake.undo()
    assert fake.rig["regions"]["2.2"]["radius"] == 1.0
    # Moving a point the lip cut runs through makes the builder anew (the cut follows it);
    # moving one it does not run through reuses the builder.
    fake.select("5.1")
    fake.move_to_vertex(7)
    assert len(made) == 1
    fake.select("2.2")
    fake.move_to_vertex(6)
    assert len(made) == 2


def test_a_rig_without_regions_only_moves_points(opened):
    model, path = opened
    rig = read_rig(path)
    for key in ("regions", "facedeftables", "rotations"):
        rig.pop(key, None)
    bare = ReviewModel(model.vertices, model.faces, rig, path=path,
                       builder_factory=lambda *a: pytest.fail("no builder without regions"))
    bare.select("2.2")
    assert bare.move_to_vertex(7)
    assert "regions" not in bare.rig
    with pytest.raises(ValueError, match="no regions"):
        bare.set_radius(1.0)
