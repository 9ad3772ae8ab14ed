"""Offscreen colour rendering of one mesh with pyrender (EGL, Mesa llvmpipe without a GPU).

:class:`Renderer` uploads a mesh once and redraws it with new vertex positions; images are
``(h, w, 3) uint8`` RGB, row 0 at the top. The camera is :class:`autofdp.render.camera.Camera`;
the GL work (the EGL context, the specialised shaders, MSAA and FXAA) is in
:mod:`autofdp.render.gl`.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from autofdp.geometry.normals import NormalOperator
from autofdp.render.camera import Camera, look_at
from autofdp.render.gl import offscreen_class, ordered_light_scene, pyrender_module

if TYPE_CHECKING:
    from autofdp.io.mesh import FaceMesh

#: Lightings of :class:`Renderer`: ``"studio"`` (a key light from above the camera, two side
#: fills, ambient 0.25: the labelling look) and ``"key"`` (the key light and a stronger
#: ambient term standing in for the fills; cheaper per pixel).
LIGHTINGS = ("studio", "key")

#: :class:`Renderer` options for animation video: one sample per pixel and FXAA. On llvmpipe
#: 4x MSAA shades every sample (four times the fragment work), and FXAA smooths the
#: silhouette and eyelid edges almost as well for a fraction of that (the frame rates are in
#: the README's benchmarks). The labelling views keep the defaults (4x MSAA).
VIDEO_SETTINGS: dict[str, Any] = {"samples": 1, "fxaa": True, "lighting": "studio"}

#: Base colour of an untextured mesh: a light skin tone, so that shading (not colour) shows
#: the eyes, nose and lips to the landmark detector.
SKIN_RGBA = (0.86, 0.70, 0.60, 1.0)


def _file_vertex_colors(mesh: FaceMesh) -> np.ndarray | None:
    """The file's own vertex colours per render vertex, ``(k, 3) float32`` in [0, 1], or None.

    Uniform colours (what exporters write when there are none) count as none.
    """
    visual = getattr(mesh.render_mesh, "visual", None)
    if visual is None or getattr(visual, "kind", None) != "vertex":
        return None
    rgb = np.asarray(visual.vertex_colors, np.float32)[:, :3] / 255.0
    if len(rgb) != len(mesh.render_to_file) or np.ptp(rgb, axis=0).max() < 1e-3:
        return None
    return rgb


def _material(mesh: FaceMesh, colored: bool = False) -> Any:
    pyrender = pyrender_module()
    if colored:  # per-vertex colours modulate a white base
        return pyrender.MetallicRoughnessMaterial(
            baseColorFactor=(1.0, 1.0, 1.0, 1.0), metallicFactor=0.0, roughnessFactor=0.8
        )
    if mesh.texture is not None and mesh.uv is not None:
        # RGBA rows are always 4-byte aligned; an RGB image whose width is not a multiple of 4
        # is sheared by OpenGL's default unpack alignment, which pyrender does not change.
        rgba = np.dstack([mesh.texture, np.full(mesh.texture.shape[:2], 255, np.uint8)])
        texture = pyrender.Texture(source=rgba, source_channels="RGBA")
        return pyrender.MetallicRoughnessMaterial(
            baseColorTexture=texture, metallicFactor=0.0, roughnessFactor=0.9
        )
    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=SKIN_RGBA, metallicFactor=0.0, roughnessFactor=0.7
    )


#: Ambient light of each lighting (the scene's ``ambient_light``, grey).
_AMBIENT = {"studio": 0.25, "key": 0.55}


def _add_lights(
    scene: Any, camera: Camera, strength: float = 1.0, lighting: str = "studio"
) -> list[Any]:
    """A key light from above the camera, fills from both sides and an ambient term.

    Light from slightly above casts soft shadows under the brows, nose and lower lip, which is
    what lets the detector read an untextured face. ``lighting="key"`` keeps only the key
    light (the scene's stronger ambient term, :data:`_AMBIENT`, replaces the fills).
    """
    pyrender = pyrender_module()
    nodes = []
    right, up = camera.pose[:3, 0], camera.pose[:3, 1]
    # Raking light (the key 72 degrees above the view, the fills 78 degrees to the sides)
    # shows the relief of an untextured face to the detector: of the key angles tried, it
    # gave the labelling accuracy the widest margins to its targets (docs/notes/labelling.md).
    lights = ((up * 3.0, 3.0), (right * 4.8, 1.2), (-right * 4.8, 1.0))
    if lighting == "key":
        lights = lights[:1]
    # Directions only (the lights are directional): from the camera's side toward where it
    # looks, so nothing depends on the mesh's units or where it sits.
    for direction, intensity in lights:
        eye = camera.eye + direction
        target = camera.eye + camera.forward
        light = pyrender.DirectionalLight(color=np.ones(3), intensity=intensity * strength)
        nodes.append(scene.add(light, pose=look_at(eye, target, up), name=f"light{len(nodes):02d}"))
    return nodes


class Renderer:
    """A persistent offscreen renderer for one mesh whose vertices change every frame.

    The mesh, texture and lights are uploaded once; :meth:`draw` rewrites only the vertex
    buffer (positions and normals) with ``glBufferSubData``.

    Parameters
    ----------
    mesh : FaceMesh
        The mesh (its render mesh, UVs and texture are used).
    width, height : int
        Image size, pixels.
    vertex_colors : (n, 3) float, optional
        RGB in [0, 1] per file-order vertex, drawn instead of the texture (colour maps).
    samples : int
        MSAA samples per pixel (clamped to the driver's maximum; llvmpipe offers 1 and 4,
        and treats 2 as 4). The default 4 gives the smooth edges the landmark detector is
        tuned on; 1 (aliased edges) is much cheaper on llvmpipe.
    lighting : {"studio", "key"}
        ``"studio"`` (default): key light from above plus two side fills, the labelling
        look. ``"key"``: the key light and a stronger ambient term, cheaper per pixel.
    fxaa : bool
        Smooth edges with a full-screen FXAA pass after the resolve: with
        ``samples=1`` it is the cheap stand-in for MSAA on a software rasteriser.

    Notes
    -----
    Upload and draw times per frame are in :attr:`timing`; ``benchmarks/bench_render.py``
    measures them (the README's benchmark table).
    """

    def __init__(
        self,
        mesh: FaceMesh,
        width: int,
        height: int,
        vertex_colors: np.ndarray | None = None,
        *,
        samples: int = 4,
        lighting: str = "studio",
        fxaa: bool = False,
    ) -> None:
        pyrender = pyrender_module()
        if lighting not in LIGHTINGS:
            raise ValueError(f"lighting must be one of {LIGHTINGS}, not {lighting!r}")
        if int(samples) < 1:
            raise ValueError(f"samples must be >= 1, not {samples}")
        self.mesh = mesh
        self.width, self.height = int(width), int(height)
        self.samples, self.lighting, self.fxaa = int(samples), lighting, bool(fxaa)
        self._render_faces = np.asarray(mesh.render_mesh.faces, np.int64)
        self._to_file = np.asarray(mesh.render_to_file, np.int64)
        # Normals on the file's topology, then split at the seams with the positions.
        self._normals = NormalOperator(mesh.faces, len(mesh.vertices))
        self._offset, self._radius = _bounding_sphere(np.asarray(mesh.vertices, float))
        positions = self._local(mesh.vertices)
        initial_normals = self._render_normals(mesh.vertices)
        uv = None if mesh.uv is None or mesh.texture is None else np.asarray(mesh.uv, np.float32)
        colors = None
        if vertex_colors is not None:
            uv = None
            rgb = np.asarray(vertex_colors, np.float32)[self._to_file]
            colors = np.hstack([rgb, np.ones((len(rgb), 1), np.float32)])
        elif uv is None and _file_vertex_colors(mesh) is not None:
            # A scan without a texture often carries its colour per vertex (PLY, OBJ "v x y z
            # r g b"): show it, the detector reads a coloured face better than a plain one.
            rgb = _file_vertex_colors(mesh)
            colors = np.hstack([rgb, np.ones((len(rgb), 1), np.float32)])
        normals = initial_normals
        # pyrender's interleaved vertex layout: position, normal, then texcoord or colour.
        # The constant columns are written once; each frame overwrites the first six.
        self._vertex_data = np.ascontiguousarray(
            np.hstack([c for c in (positions, normals, uv, colors) if c is not None]),
            dtype=np.float32,
        )
        primitive = pyrender.Primitive(
            positions=positions,
            normals=normals,
            texcoord_0=uv,
            color_0=colors,
            indices=self._render_faces,
            material=_material(mesh, colored=colors is not None),
            mode=pyrender.constants.GLTF.TRIANGLES,
        )
        self._primitive = primitive
        self.scene = ordered_light_scene()(
            bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[_AMBIENT[lighting]] * 3
        )
        self.scene.add(pyrender.Mesh([primitive]))
        self._camera_node = None
        self._camera_offset: np.ndarray | None = None
        self._light_nodes: list[Any] = []
        self._renderer = offscreen_class()(self.width, self.height, self.samples, self.fxaa)
        self.timing: dict[str, float] = {"upload": 0.0, "draw": 0.0}

    def _local(self, vertices: np.ndarray) -> np.ndarray:
        """File-order vertices ``(n, 3)`` to the GPU's render order, float32, about the offset.

        The GPU works in float32: positions are sent relative to the mesh's own centre, so a
        mesh placed far from the origin renders as precisely as one at it.
        """
        return self._file_local(vertices)[self._to_file]

    def _file_local(self, vertices: np.ndarray) -> np.ndarray:
        """File-order vertices about the offset, float32, still in file order."""
        return (np.asarray(vertices, float) - self._offset).astype(np.float32)

    def _render_normals(self, vertices: np.ndarray) -> np.ndarray:
        """Seam-free unit normals in render order, float32, of file-order ``vertices``."""
        return self._normals(self._file_local(vertices))[self._to_file]

    def _set_camera(self, camera: Camera) -> None:
        pyrender = pyrender_module()
        if self._camera_node is not None:
            self.scene.remove_node(self._camera_node)
            for node in self._light_nodes:
                self.scene.remove_node(node)
        pose = camera.pose.copy()
        pose[:3, 3] -= self._offset
        local = Camera(pose=pose, yfov=camera.yfov, width=camera.width, height=camera.height)
        aspect = camera.width / camera.height
        znear = _znear(np.linalg.norm(pose[:3, 3]), self._radius)
        cam = pyrender.PerspectiveCamera(yfov=camera.yfov, aspectRatio=aspect, znear=znear)
        self._camera_node = self.scene.add(cam, pose=pose)
        self._light_nodes = _add_lights(self.scene, local, lighting=self.lighting)
        self._camera = camera
        self._camera_offset = self._offset

    def _upload(self, vertices: np.ndarray) -> None:
        from OpenGL import GL

        vertices = np.asarray(vertices, float)
        centre, radius = _bounding_sphere(vertices)
        if np.linalg.norm(centre - self._offset) > 0.25 * self._radius:
            self._offset, self._radius = centre, radius  # e.g. the labeller's turned copy
        positions = self._local(vertices)
        normals = self._render_normals(vertices)
        self._primitive.positions = positions  # keeps bounds and CPU copy consistent
        if not self._primitive._in_context():
            self._primitive.normals = normals
            return  # first draw: pyrender uploads the primitive itself
        data = self._vertex_data
        data[:, 0:3] = positions
        data[:, 3:6] = normals
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self._primitive._buffers[0])
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, data.nbytes, data)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)

    def draw(self, vertices: np.ndarray | None, camera: Camera) -> np.ndarray:
        """Render the mesh with ``vertices`` (file order, ``(n, 3)``; None = as loaded).

        Returns
        -------
        image : (h, w, 3) uint8
            RGB, row 0 at the top.
        """
        if camera.width != self.width or camera.height != self.height:
            raise ValueError(
                f"camera is {camera.width}x{camera.height}, renderer is {self.width}x{self.height}"
            )
        t0 = time.perf_counter()
        if vertices is not None:
            self._upload(vertices)
        t1 = time.perf_counter()
        if (self._camera_node is None or camera is not getattr(self, "_camera", None)
                or self._camera_offset is not self._offset):
            self._set_camera(camera)
        color, _ = self._renderer.render(self.scene)
        t2 = time.perf_counter()
        self.timing = {"upload": t1 - t0, "draw": t2 - t1}
        return color

    def close(self) -> None:
        """Release the GL context."""
        self._renderer.delete()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _znear(distance: float, radius: float) -> float:
    """Near plane for an eye ``distance`` from the centre of a mesh of bounding ``radius``.

    As far from the eye as the mesh allows keeps depth precision on meshes of any scale and
    placement (it was 1 % of the eye's distance from the origin, which made a moved copy of
    a mesh render differently).
    """
    return max(distance - radius, 0.01 * distance, 1e-3 * radius, 1e-30)


def _bounding_sphere(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre ``(3,)`` and radius of the bounding box's sphere of ``vertices (n, 3)``."""
    finite = vertices[np.isfinite(vertices).all(axis=1)]
    if not len(finite):
        return np.zeros(3), 1.0
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    return 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-30)

