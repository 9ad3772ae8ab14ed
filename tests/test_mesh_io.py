"""Tests for autofdp.io.mesh: file-order ids, render mapping, textures, bad input, orientation."""

from __future__ import annotations

import hashlib
import itertools
import logging
import os
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from autofdp.errors import MeshError
from autofdp.io.mesh import (
    MAKEHUMAN_FACE_GROUPS,
    SUPPORTED_EXTENSIONS,
    FaceMesh,
    axis_orientations,
    bounding_diagonal,
    load_mesh,
    orientation_matrix,
    sha256_file,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CORPUS = SHARED / "corpus" / "meshes"
ICT = CORPUS / "ict_facekit" / "generic_neutral_mesh.obj"
MEDIAPIPE = CORPUS / "mediapipe_canonical" / "canonical_face_model.obj"
LPS = CORPUS / "lee_perry_smith" / "LeePerrySmith.glb"
MAKEHUMAN = CORPUS / "makehuman_base" / "base.obj"

needs_corpus = pytest.mark.skipif(not CORPUS.is_dir(), reason="shared mesh corpus not present")


# ----------------------------------------------------------------------------------------------
# independent readers used as references


def _obj_v(path: Path) -> np.ndarray:
    """The file's v lines, read with a plain loop (independent of mesh_io)."""
    rows = []
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line in handle:
            if line.startswith("v "):
                rows.append([float(x) for x in line.split()[1:4]])
    return np.array(rows)


def _obj_polygons(path: Path, limit: int | None = None) -> list[list[int]]:
    """0-based vertex ids of the file's f lines (positive ids only), in file order."""
    polygons = []
    with open(path, encoding="utf-8", errors="replace") as handle:
        for line in handle:
            if line.startswith("f "):
                polygons.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
                if limit is not None and len(polygons) == limit:
                    break
    return polygons


def _triangle_set(triangles: np.ndarray) -> set[tuple]:
    """Triangles ``(t, 3, 3)`` as a set of corner-order-free position tuples."""
    rounded = np.round(triangles, 6)
    return {tuple(sorted(map(tuple, tri))) for tri in rounded}


def _check_render_mapping(mesh: FaceMesh) -> None:
    """The render mesh is the file mesh, split: same positions, same triangles."""
    assert mesh.render_to_file.dtype == np.int64
    assert np.array_equal(mesh.render_mesh.vertices, mesh.vertices[mesh.render_to_file])
    assert np.array_equal(mesh.render_to_file[mesh.render_mesh.faces], mesh.faces)
    if mesh.uv is not None:
        assert mesh.uv.shape == (len(mesh.render_to_file), 2)


# ----------------------------------------------------------------------------------------------
# corpus meshes


@needs_corpus
def test_ict_file_order_and_seams():
    start = time.perf_counter()
    mesh = load_mesh(ICT)
    elapsed = time.perf_counter() - start
    assert elapsed < 3.0  # ~0.2 s measured; generous for slow CI machines
    assert mesh.vertices.shape == (26719, 3)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert np.array_equal(mesh.vertices, _obj_v(ICT))
    assert len(mesh.render_to_file) == 28911  # trimesh's seam-split count
    assert mesh.used.all()
    assert mesh.texture is None  # ICT ships no image
    _check_render_mapping(mesh)


@needs_corpus
def test_ict_faces_are_the_files_quads():
    mesh = load_mesh(ICT)
    polygons = _obj_polygons(ICT)
    assert len(mesh.faces) == sum(len(p) - 2 for p in polygons)
    triangle = 0
    for polygon in polygons[:50]:
        if len(polygon) == 4:
            a, b, c, d = polygon
            assert mesh.faces[triangle].tolist() == [a, b, c]
            assert mesh.faces[triangle + 1].tolist() == [c, d, a]
        else:
            assert mesh.faces[triangle].tolist() == polygon[:3]
        triangle += len(polygon) - 2


@needs_corpus
def test_ict_same_surface_as_trimesh():
    scene = trimesh.load(ICT, process=False)
    theirs = np.concatenate([g.vertices[g.faces] for g in scene.geometry.values()])
    mesh = load_mesh(ICT)
    assert _triangle_set(theirs) == _triangle_set(mesh.vertices[mesh.faces])


@needs_corpus
def test_mediapipe_ids_are_landmark_ids():
    mesh = load_mesh(MEDIAPIPE)
    assert mesh.vertices.shape == (468, 3)
    assert np.array_equal(mesh.vertices, _obj_v(MEDIAPIPE))
    assert mesh.faces.tolist() == _obj_polygons(MEDIAPIPE)  # all triangles, in file order
    _check_render_mapping(mesh)


@needs_corpus
def test_makehuman_drops_joint_markers_keeps_ids():
    mesh = load_mesh(MAKEHUMAN)
    assert mesh.vertices.shape == (19158, 3)
    assert np.array_equal(mesh.vertices, _obj_v(MAKEHUMAN))
    names = [mesh.group_names[g] for g in np.unique(mesh.face_group)]
    assert "body" in names and "helper-tongue" in names
    assert not any(name.startswith("joint-") for name in names)
    # The hair and clothes proxies are shells around the body, not its surface.
    assert not {"helper-hair", "helper-skirt", "helper-tights", "helper-genital"} & set(names)
    assert mesh.used.sum() < 19158 - 125 * 8  # 125 marker cubes of 8 vertices, and the shells
    _check_render_mapping(mesh)
    everything = load_mesh(MAKEHUMAN, groups=["*"])
    assert everything.used.all()
    assert len(everything.faces) == 2 * 18486  # all quads
    face = load_mesh(MAKEHUMAN, groups=MAKEHUMAN_FACE_GROUPS)
    assert {face.group_names[g] for g in np.unique(face.face_group)} == set(MAKEHUMAN_FACE_GROUPS)


@needs_corpus
def test_lee_perry_smith_glb_texture_beside_and_v_convention():
    mesh = load_mesh(LPS)
    assert mesh.vertices.shape == (9279, 3)
    assert mesh.faces.shape == (17684, 3)
    assert mesh.texture is not None and mesh.texture.shape == (1024, 1024, 3)
    assert mesh.texture.dtype == np.uint8
    assert mesh.texture_source == "beside"
    _check_render_mapping(mesh)
    assert isinstance(mesh.render_mesh.visual, trimesh.visual.TextureVisuals)
    unflipped = load_mesh(LPS, flip_v=False)
    assert np.allclose(mesh.uv[:, 1], 1.0 - unflipped.uv[:, 1])
    # lip colour must land on the lips (y 0.2..0.5 in front), not on the chin (y -0.4..0)
    assert _redness(mesh, 0.2, 0.5) > _redness(mesh, -0.4, 0.0) + 10
    assert _redness(unflipped, 0.2, 0.5) < _redness(unflipped, -0.4, 0.0)


def _redness(mesh: FaceMesh, y_low: float, y_high: float) -> float:
    """Mean R - (G+B)/2 of the texture at the frontal render vertices in a y band."""
    height, width = mesh.texture.shape[:2]
    rows = np.clip(((1.0 - mesh.uv[:, 1]) * height).astype(int), 0, height - 1)
    cols = np.clip((mesh.uv[:, 0] * width).astype(int), 0, width - 1)
    color = mesh.texture[rows, cols].astype(float)
    points = mesh.render_mesh.vertices
    band = (abs(points[:, 0]) < 0.35) & (points[:, 1] > y_low) & (points[:, 1] < y_high)
    band &= points[:, 2] > 1.5
    return float((color[band, 0] - color[band, 1:].mean(axis=1)).mean())


@needs_corpus
def test_corpus_file_hash_and_untouched():
    before = (ICT.stat().st_mtime_ns, ICT.stat().st_size)
    mesh = load_mesh(ICT)
    assert mesh.sha256 == hashlib.sha256(ICT.read_bytes()).hexdigest() == sha256_file(ICT)
    assert (ICT.stat().st_mtime_ns, ICT.stat().st_size) == before
    assert mesh.path == ICT and mesh.name == ICT.name


# ----------------------------------------------------------------------------------------------
# synthetic meshes


@pytest.fixture
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=2)


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "glb"])
def test_round_trip_keeps_vertex_order(tmp_path, sphere, ext):
    path = tmp_path / f"sphere.{ext}"
    exported = sphere.export(file_type=ext)
    path.write_bytes(exported.encode() if isinstance(exported, str) else exported)
    mesh = load_mesh(path)
    assert np.allclose(mesh.vertices, sphere.vertices, atol=1e-6)
    assert np.array_equal(np.sort(mesh.faces, axis=1), np.sort(sphere.faces, axis=1))
    _check_render_mapping(mesh)


def test_round_trip_gltf_with_external_buffer(tmp_path, sphere):
    for name, data in sphere.export(file_type="gltf").items():
        (tmp_path / name).write_bytes(data)
    mesh = load_mesh(tmp_path / "model.gltf")
    assert np.allclose(mesh.vertices, sphere.vertices, atol=1e-6)
    assert len(mesh.faces) == len(sphere.faces)


def test_stl_welds_in_order_of_first_appearance(tmp_path, sphere):
    path = tmp_path / "sphere.stl"
    path.write_bytes(sphere.export(file_type="stl"))
    mesh = load_mesh(path)
    assert len(mesh.vertices) == len(sphere.vertices)
    # vertex i is the i-th distinct corner met when reading the triangles in order
    corners = np.asarray(sphere.vertices[sphere.faces].reshape(-1, 3), dtype=np.float32)
    _, first = np.unique(corners, axis=0, return_index=True)
    expected = corners[np.sort(first)]
    assert np.allclose(mesh.vertices, expected)
    assert _triangle_set(mesh.vertices[mesh.faces]) == _triangle_set(
        np.asarray(sphere.vertices[sphere.faces], dtype=np.float32).astype(np.float64)
    )


def test_glb_scene_merges_nodes_with_transforms(tmp_path):
    box = trimesh.creation.box()
    scene = trimesh.Scene()
    shift = trimesh.transformations.translation_matrix([5.0, 0.0, 0.0])
    turn = trimesh.transformations.rotation_matrix(np.pi / 2, [0, 0, 1])
    scene.add_geometry(box, node_name="a", transform=shift)
    scene.add_geometry(trimesh.creation.icosphere(subdivisions=1), node_name="b", transform=turn)
    scene.camera  # noqa: B018 - creates a camera node, which must be ignored
    path = tmp_path / "scene.glb"
    path.write_bytes(scene.export(file_type="glb"))
    mesh = load_mesh(path)
    assert len(mesh.vertices) == 8 + 42
    assert np.allclose(mesh.vertices[:8], box.vertices + [5.0, 0.0, 0.0])
    assert len(mesh.faces) == 12 + 80
    only_b = load_mesh(path, groups=["b"])
    assert len(only_b.vertices) == 50 and not only_b.used[:8].any()


TEXTURED_OBJ = """\
# two quads sharing an edge, with a UV seam along it, a duplicate-position vertex,
# a pentagon with negative ids, v//vn corners and a joint marker group
mtllib skin.mtl
o head
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0 0
v 2 1 0
v 2 1 0
vt 0 0
vt 0.5 0
vt 0.5 1
vt 0 1
vt 0.6 0
vt 0.6 1
vt 1 0
vt 1 1
vn 0 0 1
usemtl skin
g face
f 1/1 2/2 3/3 4/4
f 2/5/1 5/7/1 6/8/1 3/6/1
g other
f -7//1 -6//1 -5//1 -4//1 -1//1
g joint-jaw
f 1 2 7
"""


def _write_textured(tmp_path: Path) -> Path:
    """An OBJ + MTL + PNG whose texture is left-half red, right-half blue."""
    (tmp_path / "head.obj").write_text(TEXTURED_OBJ)
    (tmp_path / "skin.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd -s 1 1 1 skin tex.png\n")
    image = np.zeros((8, 16, 3), dtype=np.uint8)
    image[:, :8] = (255, 0, 0)
    image[:, 8:] = (0, 0, 255)
    Image.fromarray(image).save(tmp_path / "skin tex.png")
    return tmp_path / "head.obj"


def test_obj_polygons_negative_ids_seams_and_mtl_texture(tmp_path):
    mesh = load_mesh(_write_textured(tmp_path))
    assert mesh.vertices.shape == (7, 3)
    assert mesh.faces.tolist() == [
        [0, 1, 2],
        [2, 3, 0],
        [1, 4, 5],
        [5, 2, 1],
        [0, 1, 2],  # pentagon -7 -6 -5 -4 -1 = 1 2 3 4 7, fanned from 1
        [0, 2, 3],
        [0, 3, 6],
    ]  # joint-jaw dropped by default
    assert mesh.used.tolist() == [True] * 7
    assert mesh.group_names[mesh.face_group[0]] == "face"
    assert mesh.texture.shape == (8, 16, 3) and mesh.texture_source == "material"
    _check_render_mapping(mesh)
    # vertices 1 and 2 (0-based) sit on the seam: two UVs each (plus none from the pentagon)
    assert np.count_nonzero(mesh.render_to_file == 1) == 3
    assert np.count_nonzero(mesh.render_to_file == 6) == 1  # duplicate position, own id
    assert np.allclose(
        mesh.render_mesh.vertices[mesh.render_mesh.faces[2]], [[1, 0, 0], [2, 0, 0], [2, 1, 0]]
    )
    corner_uv = mesh.uv[mesh.render_mesh.faces[2]]
    assert np.allclose(corner_uv, [[0.6, 0], [1, 0], [1, 1]])
    everything = load_mesh(tmp_path / "head.obj", groups=["*"])
    assert everything.faces[-1].tolist() == [0, 1, 6]


def test_obj_vertex_colors(tmp_path):
    path = tmp_path / "c.obj"
    path.write_text("v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nf 1 2 3\n")
    mesh = load_mesh(path)
    assert mesh.render_mesh.visual.vertex_colors[:, :3].tolist() == [
        [255, 0, 0],
        [0, 255, 0],
        [0, 0, 255],
    ]


def _uv_quad_obj(path: Path) -> Path:
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n"
    )
    return path


def _save(path: Path, color: tuple[int, int, int]) -> Path:
    Image.fromarray(np.full((4, 6, 3), color, dtype=np.uint8)).save(path)
    return path


def test_texture_same_stem_beside(tmp_path):
    mesh_path = _uv_quad_obj(tmp_path / "quad.obj")
    _save(tmp_path / "quad.png", (1, 2, 3))
    _save(tmp_path / "color.jpg", (200, 0, 0))  # same stem wins over a colour-named image
    mesh = load_mesh(mesh_path)
    assert mesh.texture.shape == (4, 6, 3) and mesh.texture[0, 0].tolist() == [1, 2, 3]


def test_texture_only_colour_named_image(tmp_path):
    mesh_path = _uv_quad_obj(tmp_path / "quad.obj")
    _save(tmp_path / "Head_Diffuse.png", (9, 9, 9))
    _save(tmp_path / "normal.png", (128, 128, 255))  # not a colour map name
    assert load_mesh(mesh_path).texture[0, 0].tolist() == [9, 9, 9]
    _save(tmp_path / "albedo.png", (7, 7, 7))  # now ambiguous: no guess
    assert load_mesh(mesh_path).texture is None


def test_explicit_texture_wins_and_must_exist(tmp_path):
    mesh_path = _uv_quad_obj(tmp_path / "quad.obj")
    _save(tmp_path / "quad.png", (1, 2, 3))
    other = _save(tmp_path / "elsewhere.png", (50, 60, 70))
    mesh = load_mesh(mesh_path, texture=other)
    assert mesh.texture[0, 0].tolist() == [50, 60, 70] and mesh.texture_source == "explicit"
    with pytest.raises(MeshError, match="missing.png"):
        load_mesh(mesh_path, texture=tmp_path / "missing.png")


def test_face_mesh_used_flags_unreferenced_vertices(tmp_path):
    path = tmp_path / "extra.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n")
    mesh = load_mesh(path)
    assert mesh.used.tolist() == [True, True, True, False]
    assert mesh.render_to_file.tolist() == [0, 1, 2]


# ----------------------------------------------------------------------------------------------
# bad input


def _assert_mesh_error(path: Path, *words: str, **kwargs) -> str:
    with pytest.raises(MeshError) as info:
        load_mesh(path, **kwargs)
    message = str(info.value)
    assert str(path) in message
    assert "\n" not in message
    for word in words:
        assert word in message.lower()
    return message


def test_missing_file(tmp_path):
    _assert_mesh_error(tmp_path / "nope.obj", "not found")


def test_directory(tmp_path):
    folder = tmp_path / "meshes.obj"
    folder.mkdir()
    _assert_mesh_error(folder, "directory")


def test_unknown_extension_lists_supported(tmp_path):
    path = tmp_path / "head.fbx"
    path.write_bytes(b"x")
    message = _assert_mesh_error(path, "unsupported")
    assert all(ext in message for ext in SUPPORTED_EXTENSIONS)


@pytest.mark.parametrize("ext", list(SUPPORTED_EXTENSIONS))
def test_empty_file(tmp_path, ext):
    path = tmp_path / f"empty{ext}"
    path.write_bytes(b"")
    _assert_mesh_error(path, "empty")


@pytest.mark.parametrize("ext", list(SUPPORTED_EXTENSIONS))
def test_random_bytes(tmp_path, ext):
    path = tmp_path / f"noise{ext}"
    path.write_bytes(np.random.default_rng(7).bytes(3000))
    before = path.read_bytes()
    _assert_mesh_error(path)
    assert path.read_bytes() == before


def test_truncated_obj_face_refers_to_missing_vertex(tmp_path, sphere):
    text = sphere.export(file_type="obj")
    lines = text.splitlines()
    first_v = next(i for i, line in enumerate(lines) if line.startswith("v "))
    del lines[first_v + 20 : first_v + 42]  # lose the last v lines but keep the faces
    path = tmp_path / "cut.obj"
    path.write_text("\n".join(lines))
    _assert_mesh_error(path, "truncated")


def test_truncated_obj_mid_line(tmp_path):
    path = tmp_path / "cut.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nv 0 0")
    message = _assert_mesh_error(path, "truncated")
    assert ":5:" in message  # the line number


@pytest.mark.parametrize("ext", ["obj", "ply"])
def test_point_cloud(tmp_path, ext):
    points = trimesh.PointCloud(np.random.default_rng(0).random((30, 3)))
    path = tmp_path / f"cloud.{ext}"
    if ext == "obj":
        path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in points.vertices))
    else:
        path.write_bytes(points.export(file_type="ply"))
    _assert_mesh_error(path, "no faces", "point cloud", "30")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_coordinates(tmp_path, bad):
    path = tmp_path / "bad.obj"
    path.write_text(f"v 0 0 0\nv 1 0 0\nv 0 1 {bad}\nv {bad} 1 1\nf 1 2 3\nf 2 3 4\n")
    message = _assert_mesh_error(path, "nan or infinite")
    assert "2 of 4 vertices" in message


def test_non_finite_in_ply(tmp_path, sphere):
    broken = sphere.copy()
    broken.vertices[3] = np.nan
    path = tmp_path / "bad.ply"
    path.write_bytes(broken.export(file_type="ply"))
    _assert_mesh_error(path, "1 of 162 vertices")


def test_degenerate_all_vertices_identical(tmp_path):
    path = tmp_path / "dot.obj"
    path.write_text("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n")
    _assert_mesh_error(path, "zero extent")


def test_degenerate_collinear(tmp_path):
    path = tmp_path / "line.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    _assert_mesh_error(path, "zero area")


def test_groups_selecting_nothing(tmp_path):
    _assert_mesh_error(_write_textured(tmp_path), "groups", groups=["no-such-group"])


def test_binary_obj(tmp_path):
    path = tmp_path / "bin.obj"
    path.write_bytes(b"v 0 0 0\x00\x01\x02")
    _assert_mesh_error(path, "binary")


def test_loading_never_writes(tmp_path, sphere):
    path = tmp_path / "s.ply"
    path.write_bytes(sphere.export(file_type="ply"))
    os.chmod(path, 0o444)
    before = (path.stat().st_mtime_ns, path.read_bytes())
    load_mesh(path)
    assert (path.stat().st_mtime_ns, path.read_bytes()) == before


# ----------------------------------------------------------------------------------------------
# orientation and helpers

AXES = ["+x", "-x", "+y", "-y", "+z", "-z"]
UNIT = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}


def _vec(name: str) -> np.ndarray:
    return (-1.0 if name[0] == "-" else 1.0) * np.array(UNIT[name[-1]], dtype=float)


def test_orientation_matrix_maps_up_and_front():
    all_rotations = axis_orientations()
    pairs = [(u, f) for u, f in itertools.product(AXES, AXES) if u[-1] != f[-1]]
    assert len(pairs) == 24
    for up, front in pairs:
        rotation = orientation_matrix(up, front)
        assert rotation.shape == (3, 3)
        assert np.allclose(rotation @ _vec(up), [0, 1, 0])
        assert np.allclose(rotation @ _vec(front), [0, 0, 1])
        assert np.isclose(np.linalg.det(rotation), 1.0)
        assert np.allclose(rotation @ rotation.T, np.eye(3))
        assert any(np.array_equal(rotation, r) for r in all_rotations)


def test_orientation_matrix_names():
    assert np.array_equal(orientation_matrix("y", "z"), np.eye(3))
    assert np.array_equal(orientation_matrix("+Y", "Z"), np.eye(3))
    z_up = orientation_matrix("z", "-y")  # a Blender-style Z-up file facing -Y
    assert np.allclose(z_up @ [0, 0, 1], [0, 1, 0]) and np.allclose(z_up @ [0, -1, 0], [0, 0, 1])


@pytest.mark.parametrize("up,front", [("y", "y"), ("+z", "-z"), ("x", "-x")])
def test_orientation_matrix_parallel_raises(up, front):
    with pytest.raises(ValueError, match="parallel"):
        orientation_matrix(up, front)


@pytest.mark.parametrize("name", ["w", "", "++x", "up", "x+"])
def test_orientation_matrix_unknown_axis(name):
    with pytest.raises(ValueError, match="axis"):
        orientation_matrix(name, "z")


def test_axis_orientations():
    rotations = axis_orientations()
    assert rotations.shape == (24, 3, 3)
    assert np.array_equal(rotations[0], np.eye(3))
    assert np.allclose(np.linalg.det(rotations), 1.0)
    assert all(np.allclose(r @ r.T, np.eye(3)) for r in rotations)
    assert set(np.unique(rotations)) == {-1.0, 0.0, 1.0}
    assert len({r.tobytes() for r in rotations}) == 24


def test_bounding_diagonal():
    cube = trimesh.creation.box(extents=[2.0, 2.0, 2.0]).vertices
    assert np.isclose(bounding_diagonal(cube), np.sqrt(12.0))
    assert np.isclose(bounding_diagonal(np.vstack([cube, [[np.nan, 0, 0]]])), np.sqrt(12.0))
    assert bounding_diagonal(np.zeros((0, 3))) == 0.0


def test_sha256_file(tmp_path):
    path = tmp_path / "blob.bin"
    data = np.random.default_rng(3).bytes(3 << 20)  # more than one 1 MiB chunk
    path.write_bytes(data)
    assert sha256_file(path) == hashlib.sha256(data).hexdigest()


def test_sha256_matches_loaded_bytes(tmp_path, sphere):
    path = tmp_path / "s.off"
    path.write_text(sphere.export(file_type="off"))
    assert load_mesh(path).sha256 == sha256_file(path)


def test_obj_bad_number_names_its_line(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\n# comment\nv 0 1.2.3 0\nf 1 2 3\n")
    message = _assert_mesh_error(path, "non-numeric")
    assert ":4:" in message


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "glb", "stl"])
def test_damaged_files_never_leak_other_exceptions(tmp_path, sphere, ext):
    exported = sphere.export(file_type=ext)
    data = exported.encode() if isinstance(exported, str) else exported
    rng = np.random.default_rng(11)
    for trial in range(30):
        damaged = bytearray(data[: rng.integers(1, len(data))] if trial % 2 else data)
        start = int(rng.integers(len(damaged)))
        damaged[start : start + 8] = rng.bytes(8)
        path = tmp_path / f"damaged{trial}.{ext}"
        path.write_bytes(bytes(damaged))
        try:
            load_mesh(path)
        except MeshError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)


def test_obj_with_two_textured_materials_draws_both_from_one_atlas(tmp_path):
    # A head and a body in their own images (assimp's Mr. Fixit): the renderer draws one
    # texture, which used to be the busiest material's (the head was drawn in the body's
    # image). Now both images sit side by side and each face's UVs point into its own tile; a
    # UV the two materials share becomes one row per tile.
    (tmp_path / "two.obj").write_text(
        "mtllib two.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
        "vt 0.25 0.5\nvt 0.75 0.5\nvt 0.75 0.9\nvt 0.25 0.9\n"
        "usemtl head\nf 1/1 2/2 3/3 4/4\nusemtl body\nf 2/1 5/2 6/3 3/4\n")
    (tmp_path / "two.mtl").write_text(
        "newmtl head\nmap_Kd head.png\nnewmtl body\nmap_Kd body.png\n")
    Image.fromarray(np.full((8, 8, 3), (255, 0, 0), np.uint8)).save(tmp_path / "head.png")
    Image.fromarray(np.full((16, 32, 3), (0, 0, 255), np.uint8)).save(tmp_path / "body.png")
    mesh = load_mesh(tmp_path / "two.obj")
    texture = mesh.texture
    # the tallest image's height; the head scaled to it (16 x 16), the body as it is (32 x 16)
    assert texture.shape == (16, 48, 3)
    assert mesh.uv is not None
    for face, colour in ((0, (255, 0, 0)), (2, (0, 0, 255))):  # face 0-1 head, 2-3 body
        for corner in mesh.render_mesh.faces[face]:
            u, v = mesh.uv[corner]
            x = min(int(u * texture.shape[1]), texture.shape[1] - 1)
            y = min(int((1 - v) * texture.shape[0]), texture.shape[0] - 1)
            assert tuple(texture[y, x]) == colour, (face, u, v)


def test_texture_atlas_moves_uvs_into_their_tiles():
    from autofdp.io.atlas import atlas_uv, texture_atlas

    atlas, spans = texture_atlas([Image.new("RGB", (10, 10)), Image.new("RGB", (20, 5))])
    assert atlas.size == (50, 10)  # the second scaled to height 10: 40 wide
    assert np.allclose(spans, [[0.0, 0.2], [0.2, 0.8]])
    table, corners = atlas_uv(np.array([[0.5, 0.5], [1.5, -0.2]]),
                              np.array([[0, 1, -1], [0, 1, 1]]), np.array([0, 1]), spans)
    # the shared UV 0 gives one row per tile; 1.5 / -0.2 are clamped to the tile
    assert corners[0, 2] == -1
    assert np.allclose(table[corners[0, 0]], [0.1, 0.5])
    assert np.allclose(table[corners[1, 0]], [0.2 + 0.4, 0.5])
    assert np.allclose(table[corners[1, 1]], [1.0, 0.0])


def test_glb_with_two_textured_primitives_draws_both_from_one_atlas(tmp_path):
    import trimesh

    def square(x0: float, colour: tuple[int, int, int]) -> trimesh.Trimesh:
        image = Image.fromarray(np.full((8, 8, 3), colour, np.uint8))
        uv = np.array([[0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.2, 0.8]])
        visual = trimesh.visual.TextureVisuals(
            uv=uv, material=trimesh.visual.material.PBRMaterial(baseColorTexture=image))
        return trimesh.Trimesh([[x0, 0, 0], [x0 + 1, 0, 0], [x0 + 1, 1, 0], [x0, 1, 0]],
                               [[0, 1, 2], [0, 2, 3]], visual=visual, process=False)

    scene = trimesh.Scene()
    scene.add_geometry(square(0.0, (255, 0, 0)), geom_name="head", node_name="head")
    scene.add_geometry(square(2.0, (0, 0, 255)), geom_name="body", node_name="body")
    scene.export(tmp_path / "two.glb")
    mesh = load_mesh(tmp_path / "two.glb")
    texture = mesh.texture
    assert texture.shape[1] == 2 * texture.shape[0]  # two square images side by side
    seen = set()
    for face in range(4):
        colours = {tuple(texture[min(int((1 - v) * texture.shape[0]), texture.shape[0] - 1),
                                 min(int(u * texture.shape[1]), texture.shape[1] - 1)])
                   for u, v in mesh.uv[mesh.render_mesh.faces[face]]}
        assert len(colours) == 1, (face, colours)
        seen |= colours
    assert seen == {(255, 0, 0), (0, 0, 255)}


def test_a_missing_texture_is_reported_once(tmp_path, caplog):
    # The loader looks the material's maps up three times (the input files an output may not
    # overwrite, the maps the faces use, the image to draw); each used to say the same line.
    (tmp_path / "face.mtl").write_text("newmtl skin\nmap_Kd skin.png\n")
    (tmp_path / "face.obj").write_text(
        "mtllib face.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
        "usemtl skin\nf 1/1 2/2 3/3\n")
    with caplog.at_level(logging.WARNING):
        load_mesh(tmp_path / "face.obj")
    said = [r for r in caplog.records if "skin.png" in r.getMessage()]
    assert len(said) == 1, [r.getMessage() for r in said]
