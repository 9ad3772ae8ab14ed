"""The renderer and the camera model: projection, rays, textures, vertex colours."""

from __future__ import annotations

import copy

import numpy as np
import trimesh
from conftest import FIXTURE_FACE
from PIL import Image

from autofdp.io.mesh import load_mesh
from autofdp.render.camera import Camera, framing_camera, look_at
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.renderer import VIDEO_SETTINGS, Renderer


def _camera(size: int = 64) -> Camera:
    return Camera(pose=look_at(np.array([0.3, 0.2, 5.0]), np.zeros(3), np.array([0, 1.0, 0])),
                  yfov=0.6, width=size, height=size)


def test_project_and_rays_are_inverse():
    camera = _camera()
    points = np.random.default_rng(1).uniform(-0.5, 0.5, (50, 3))
    xy, depth = camera.project(points)
    origins, directions = camera.rays(xy)
    # The point lies on its own pixel's ray, at its depth along the view (1e-9 of the scene).
    along = np.einsum("nd,nd->n", points - origins, directions)
    np.testing.assert_allclose(origins + along[:, None] * directions, points, atol=1e-9)
    assert (depth > 0).all()


def test_ray_casting_hits_the_rendered_silhouette():
    """Pixels the renderer covers are those the ray caster hits (the two agree on the frame)."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    path_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "s.ply"
        path_mesh.export(path)
        mesh = load_mesh(path)
    camera = framing_camera(mesh.vertices, np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), 96, 96)
    # Dark grey, so that no lit pixel saturates to the white background.
    grey = np.full((len(mesh.vertices), 3), 0.25)
    with Renderer(mesh, 96, 96, vertex_colors=grey) as renderer:
        image = renderer.draw(None, camera)
    covered = (image < 250).any(axis=2)
    ys, xs = np.mgrid[0:96, 0:96]
    xy = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], axis=1)
    hit = SurfaceCaster(mesh.vertices, mesh.faces).cast_pixels(camera, xy).hit.reshape(96, 96)
    # Antialiased edge pixels may differ: at most a one-pixel rim of the disc (~3 % here).
    assert (covered != hit).sum() < 0.06 * hit.sum()
    assert hit.sum() > 1500


def _textured_quad(folder, width: int):
    """A unit square facing +Z with a texture whose left half is red, right half blue."""
    texture = np.zeros((16, width, 3), np.uint8)
    texture[:, : width // 2] = (255, 0, 0)
    texture[:, width // 2:] = (0, 0, 255)
    Image.fromarray(texture).save(folder / "quad.png")
    (folder / "quad.mtl").write_text("newmtl m\nmap_Kd quad.png\n")
    (folder / "quad.obj").write_text(
        "mtllib quad.mtl\nusemtl m\n"
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
    )
    return load_mesh(folder / "quad.obj")


def test_texture_of_odd_width_is_not_sheared(tmp_path):
    """An RGB texture 127 pixels wide once came out sheared (GL's 4-byte row alignment)."""
    for width in (128, 127):
        mesh = _textured_quad(tmp_path, width)
        camera = framing_camera(mesh.vertices, np.array([0, 0, -1.0]), np.array([0, 1.0, 0]),
                                64, 64, margin=0.8)
        with Renderer(mesh, 64, 64) as renderer:
            image = renderer.draw(None, camera).astype(int)
        left, right = image[:, :28], image[:, 36:]
        # Left of the seam red dominates in every row, right of it blue, top to bottom.
        assert (left[..., 0] > left[..., 2] + 50).all(), width
        assert (right[..., 2] > right[..., 0] + 50).all(), width


def test_file_vertex_colours_are_shown(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    colours = np.where(sphere.vertices[:, :1] > 0, [[0, 200, 0, 255]], [[200, 0, 200, 255]])
    trimesh.Trimesh(sphere.vertices, sphere.faces, vertex_colors=colours.astype(np.uint8),
                    process=False).export(tmp_path / "c.ply")
    mesh = load_mesh(tmp_path / "c.ply")
    camera = framing_camera(mesh.vertices, np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), 64, 64)
    with Renderer(mesh, 64, 64, **VIDEO_SETTINGS) as renderer:
        image = renderer.draw(None, camera).astype(int)
    # The file's right half (+x, image right) is green, its left half magenta.
    assert image[32, 44, 1] > image[32, 44, 0] + 40
    assert image[32, 20, 0] > image[32, 20, 1] + 40


def test_draw_follows_new_vertices():
    from conftest import FIXTURE_FACE  # the bundled face: a textured mesh the project owns

    mesh = load_mesh(FIXTURE_FACE)
    camera = framing_camera(mesh.vertices, np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), 80, 80)
    with Renderer(mesh, 80, 80) as renderer:
        before = renderer.draw(None, camera)
        moved = renderer.draw(mesh.vertices + np.array([0.3 * np.ptp(mesh.vertices[:, 0]), 0, 0]),
                              camera)
        again = renderer.draw(mesh.vertices, camera)
    assert np.abs(before.astype(int) - moved).mean() > 5  # the face moved in the image
    assert np.abs(before.astype(int) - again).max() <= 2  # and came back
    assert set(renderer.timing) >= {"upload", "draw"}


def test_a_moved_mesh_renders_like_the_original():
    """Where the mesh sits does not change the picture: positions go to the GPU about the
    mesh's own centre and the near plane follows the mesh (it was 1 % of the eye's distance from
    the origin, and the lights mixed that distance with an absolute length)."""
    mesh = load_mesh(FIXTURE_FACE)
    size = float(np.ptp(mesh.vertices, axis=0).max())
    images = []
    for scale, shift in ((1.0, np.zeros(3)), (1000.0, np.array([3e4, -2e4, 5e4]) * size)):
        moved = copy.copy(mesh)
        moved.vertices = mesh.vertices * scale + shift
        camera = framing_camera(moved.vertices, np.array([0, 0, -1.0]), np.array([0, 1.0, 0]),
                                128, 128)
        with Renderer(moved, 128, 128) as renderer:
            images.append(renderer.draw(None, camera).astype(int))
    difference = np.abs(images[0] - images[1])
    # Identical but for rounding at a few edge pixels.
    assert (difference > 8).mean() < 0.002, (difference > 8).mean()



def test_the_overview_panels_hold_every_feature_point():
    # The panels frame the head's box (1.6 ES0 above the pupils); an animal's ear tips stand
    # above it (Panda3D's walking panda: 2.3 ES0) and were drawn off the picture's top.
    from conftest import labelled

    from autofdp.fapu import FaceFrame
    from autofdp.render.overview import panel_cameras

    mesh, rig = labelled("fixture")
    frame = FaceFrame.from_dict(rig["frame"])
    es0 = float(rig["fapu"]["ES0"])
    points = np.array([v["position"] for v in rig["fdp"].values()], float)
    tip = frame.origin + es0 * np.array([0.8, 2.6, -0.5]) @ frame.axes
    points = np.vstack([points, tip])
    for camera in panel_cameras(mesh.vertices, frame, es0, 400, points):
        xy, _ = camera.project(points)
        assert ((xy >= 0) & (xy < 400)).all(), xy[~((xy >= 0) & (xy < 400)).all(axis=1)]
