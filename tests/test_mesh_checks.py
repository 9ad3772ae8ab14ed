"""Meshes that used to label wrongly without a word (issue 10): soups, duplicates, two heads.

The bundled face (2,121 vertices, no ears) is written out three ways: as a triangle soup
(every triangle its own three ``v`` and ``vt`` lines), with every triangle twice, and as two
copies side by side. Each labels like the plain face, and says what it repaired or chose.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from autofdp.errors import MeshError
from autofdp.io.mesh import SOUP_WELD_TOLERANCE, check_surface, load_mesh
from autofdp.label.labeller import label_mesh
from tests.conftest import FIXTURE_FACE, labelled

EARS = [f"10.{i}" for i in range(1, 11)]

#: Labels of a repaired copy against the plain face's, in ES0. The soup and the duplicated
#: face are the same surface drawn the same way, so 1 % (the issue's bound for a moved copy).
SAME_LABELS = 0.01


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``v (n, 3)``, ``vt (t, 2)``, faces ``(m, 3, 2)`` (v, vt ids, 0-based) of a triangle OBJ."""
    v, vt, f = [], [], []
    for line in path.read_text().splitlines():
        t = line.split()
        if t and t[0] == "v":
            v.append([float(x) for x in t[1:4]])
        elif t and t[0] == "vt":
            vt.append([float(x) for x in t[1:3]])
        elif t and t[0] == "f":
            f.append([[int(x) for x in c.split("/")[:2]] for c in t[1:]])
    return np.array(v), np.array(vt), np.array(f) - 1


def _write_obj(folder: Path, name: str, v: np.ndarray, vt: np.ndarray, f: np.ndarray) -> Path:
    """Write an OBJ beside the fixture's material and texture; ``f (m, 3, 2)`` 0-based."""
    for other in ("astronaut_face.mtl", "astronaut_face.png"):
        if not (folder / other).exists():
            shutil.copy(FIXTURE_FACE.parent / other, folder / other)
    lines = ["mtllib astronaut_face.mtl"]
    lines += [f"v {a!r} {b!r} {c!r}" for a, b, c in v.tolist()]
    lines += [f"vt {a!r} {b!r}" for a, b in vt.tolist()]
    lines += ["usemtl face"]
    lines += ["f " + " ".join(f"{a + 1}/{b + 1}" for a, b in tri) for tri in f.tolist()]
    path = folder / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _errors(rig: dict, plain: dict, shift: np.ndarray | None = None) -> dict[str, float]:
    """Distance of every FDP from the plain face's, in ES0 of the plain face."""
    es0 = plain["fapu"]["ES0"]
    shift = np.zeros(3) if shift is None else shift
    return {i: float(np.linalg.norm(np.subtract(e["position"], shift) - plain["fdp"][i]["position"])
                     / es0) for i, e in rig["fdp"].items() if i in plain["fdp"]}


# ----------------------------------------------------------------------------------------------
# check_surface on analytic shapes


def _cube_soup() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    cube = trimesh.creation.box()
    return cube.vertices[cube.faces.ravel()], np.arange(36).reshape(12, 3)


def test_soup_of_a_cube_welds_to_its_eight_corners():
    vertices, faces = _cube_soup()
    # noise 100 times below the tolerance (relative to the diagonal, sqrt(12) here) still welds
    noisy = vertices + np.random.default_rng(0).normal(0, 0.01 * SOUP_WELD_TOLERANCE, (36, 3))
    check = check_surface(noisy, faces)
    assert check and check.welded == 36 - 8
    assert len(np.unique(check.rep)) == 8
    assert len(check.faces) == 12 and check.dropped == 0
    # every copy stands for the same corner: the smallest file id at that position
    for r in np.unique(check.rep):
        assert np.allclose(noisy[check.rep == r], noisy[r], atol=1e-6)
        assert r == np.flatnonzero(check.rep == r).min()
    assert len(check.notes) == 1 and "28 of 36 vertices welded" in check.notes[0]


def test_duplicates_in_any_order_are_dropped_and_a_clean_mesh_is_left_alone():
    import trimesh

    cube = trimesh.creation.box()
    clean = check_surface(cube.vertices, cube.faces)
    assert clean and not clean.changed and not clean.notes
    assert np.array_equal(clean.rep, np.arange(8))
    twice = np.concatenate([cube.faces, cube.faces[:, ::-1], np.roll(cube.faces, 1, axis=1)])
    check = check_surface(cube.vertices, twice)
    assert check.dropped == 24 and np.array_equal(check.kept, np.arange(12))
    assert check.notes == ["24 duplicate triangles (the same three vertices as an earlier one) "
                           "dropped"]


def test_a_soup_whose_corners_do_not_meet_is_refused(tmp_path):
    vertices, faces = _cube_soup()
    corners = vertices.reshape(12, 3, 3)
    shrunk = (corners + 0.1 * (corners.mean(axis=1, keepdims=True) - corners)).reshape(-1, 3)
    check = check_surface(shrunk, faces, name="shrunk.obj")
    assert not check and "do not meet" in check.problem and "\n" not in check.problem
    # the labeller refuses it with that line, before rendering anything
    v, vt, f = _read_obj(FIXTURE_FACE)
    tri = v[f[:, :, 0]]
    tri = tri + 0.1 * (tri.mean(axis=1, keepdims=True) - tri)
    soup = np.stack([np.arange(3 * len(f))] * 2, axis=1).reshape(-1, 3, 2)
    path = _write_obj(tmp_path, "shrunk.obj", tri.reshape(-1, 3), vt[f[:, :, 1].ravel()], soup)
    with pytest.raises(MeshError, match="triangle soup .* do not meet"):
        label_mesh(load_mesh(path))


# ----------------------------------------------------------------------------------------------
# the bundled face, three ways


def test_triangle_soup_labels_like_the_plain_face_and_moves_as_one(tmp_path):
    from autofdp.animate.deform import Deformer
    from autofdp.rig.assemble import animation_data

    plain_mesh, plain = labelled("fixture")
    v, vt, f = _read_obj(FIXTURE_FACE)
    corners = f.reshape(-1, 2)
    soup_faces = np.stack([np.arange(len(corners))] * 2, axis=1).reshape(-1, 3, 2)
    mesh = load_mesh(_write_obj(tmp_path, "soup.obj", v[corners[:, 0]], vt[corners[:, 1]],
                                soup_faces))
    assert len(mesh.vertices) == 3 * len(plain_mesh.faces)  # every triangle its own vertices
    rig = label_mesh(mesh)
    errors = _errors(rig, plain)
    assert set(rig["fdp"]) == set(plain["fdp"])
    assert max(errors.values()) < SAME_LABELS, max(errors.items(), key=lambda kv: kv[1])
    assert any("triangle soup" in n and "welded" in n for n in rig["labelling"]["notes"])
    # vertex ids index the soup file's own vertices, at the FDP's position
    for e in rig["fdp"].values():
        if not e.get("interior"):
            assert np.linalg.norm(mesh.vertices[e["vertex"]] - e["position"]) < 0.1 * plain[
                "fapu"]["ES0"]

    rig.update(animation_data(mesh.vertices, mesh.faces, rig))
    plain_regions = animation_data(plain_mesh.vertices, plain_mesh.faces, plain)["regions"]
    for fdp, region in rig["regions"].items():
        # a region holds every copy of its vertices: as many distinct positions as the plain
        # face's region has vertices (the soup used to give each FDP its own triangle: 2-3)
        positions = np.unique(np.round(mesh.vertices[region["vertices"]], 9), axis=0)
        assert len(positions) >= 0.9 * len(plain_regions[fdp]["vertices"]), fdp

    values = np.zeros((2, 69))
    values[0, 3], values[0, 4], values[0, 12] = 400.0, -200.0, 150.0  # jaw, lower lip, corner
    values[1, 31], values[1, 19] = 200.0, 300.0  # brow, eyelid
    moved = Deformer(mesh.vertices, rig).deform(values)
    rep = mesh.surface.rep
    # float32 positions: the jaw rotation turns copies in different runs, 1 ulp apart
    ulp = 1e-6 * np.abs(mesh.vertices).max()
    for frame in moved:
        assert np.abs(frame - mesh.vertices).max() > 0.01 * plain["fapu"]["ES0"]
        # every copy of a welded vertex is where its representative is: the soup does not tear
        assert np.abs(frame - frame[rep]).max() <= ulp


def test_duplicated_faces_label_like_the_plain_face_without_ears(tmp_path):
    plain_mesh, plain = labelled("fixture")
    v, vt, f = _read_obj(FIXTURE_FACE)
    mesh = load_mesh(_write_obj(tmp_path, "twice.obj", v, vt, np.concatenate([f, f])))
    rig = label_mesh(mesh)
    assert set(rig["fdp"]) == set(plain["fdp"])
    assert max(_errors(rig, plain).values()) < SAME_LABELS
    # the mask has no ears: the doubled surface used to make up all ten
    assert all(ear in rig["missing"] and ear not in rig["fdp"] for ear in EARS)
    assert {rig["missing"][e] for e in EARS} == {plain["missing"][e] for e in EARS}
    assert f"{len(f)} duplicate triangles" in " ".join(rig["labelling"]["notes"])


def test_two_faces_side_by_side_label_one_head_and_say_so(tmp_path, caplog):
    plain_mesh, plain = labelled("fixture")
    v, vt, f = _read_obj(FIXTURE_FACE)
    # 1.5 face widths apart: close enough that the rays at the side of the head and the jaw
    # search reached the other copy (at 3 widths they did not; both distances were measured)
    shift = np.array([1.5 * np.ptp(v[:, 0]), 0.0, 0.0])
    second = f + [len(v), len(vt)]
    mesh = load_mesh(_write_obj(tmp_path, "two.obj", np.concatenate([v, v + shift]),
                                np.concatenate([vt, vt]), np.concatenate([f, second])))
    with caplog.at_level(logging.WARNING, logger="autofdp.label.labeller"):
        rig = label_mesh(mesh)
    n = len(v)
    copy = {i: int(e["vertex"]) >= n for i, e in rig["fdp"].items() if not e.get("interior")}
    assert len(set(copy.values())) == 1, sorted(i for i, c in copy.items() if c)
    assert set(rig["fdp"]) == set(plain["fdp"])
    assert all(ear in rig["missing"] for ear in EARS)
    on_second = next(iter(copy.values()))
    errors = _errors(rig, plain, shift if on_second else None)
    # the framing differs from the plain face's (the view holds two heads): 5 %
    assert max(errors.values()) < 0.05, max(errors.items(), key=lambda kv: kv[1])
    assert any("2 faces seen" in n for n in rig["labelling"]["notes"])
    assert any("2 faces seen" in r.getMessage() for r in caplog.records)
