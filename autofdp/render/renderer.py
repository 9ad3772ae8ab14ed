"""Offscreen colour rendering with pyrender (EGL, Mesa llvmpipe when there is no GPU).

Camera frame (OpenGL): ``pose`` is camera-to-world; the camera looks along its own -Z with +Y
up in the image. Images are ``(h, w, 3) uint8`` RGB, row 0 at the top. :meth:`Camera.project`
gives pixel coordinates with the origin at the top-left corner of the image and pixel centres
at integer + 0.5, the convention of ``docs/design.md``.

pyrender picks its GL backend from ``PYOPENGL_PLATFORM`` when it is first imported, so the
import lives in :func:`_pyrender` only, which sets ``egl`` unless the user chose a platform.

Speed on Mesa llvmpipe (no GPU): :class:`Renderer` draws through a small subclass of
pyrender's renderer (:func:`_gl_classes`) that

- bounds the light loops of pyrender's PBR fragment shader by compile-time constants.
  llvmpipe runs every fragment-shader loop with a uniform bound at least once under an
  execution mask, so pyrender's three loops (directional, point, spot lights) cost three
  light evaluations per sample even when the scene has no point or spot light; with literal
  bounds LLVM unrolls the directional loop and drops the empty ones. Same arithmetic, same
  picture, about half the fragment time;
- makes the multisample count a parameter (pyrender hard-codes 4);
- reads back the colour only: pyrender also blits and reads the depth buffer and linearises
  it in numpy, which we never use.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from autofdp.geometry.normals import NormalOperator

if TYPE_CHECKING:
    from autofdp.io.mesh import FaceMesh

logger = logging.getLogger(__name__)

#: Lightings of :class:`Renderer`: ``"studio"`` (a key light from above the camera, two side
#: fills, ambient 0.25: the labelling look) and ``"key"`` (the key light and a stronger
#: ambient term standing in for the fills; cheaper per pixel).
LIGHTINGS = ("studio", "key")

#: :class:`Renderer` options for animation video: one sample per pixel and FXAA. On llvmpipe
#: 4x MSAA shades every sample (4x the fragment work: ~30-50 ms a frame for the ICT head at
#: 640x480 on two shared cores, under 25 frames/s); FXAA smooths the silhouette and eyelid
#: edges almost as well for ~5 ms. The labelling views keep the defaults (4x MSAA).
VIDEO_SETTINGS: dict[str, Any] = {"samples": 1, "fxaa": True, "lighting": "studio"}

#: Base colour of an untextured mesh: a light skin tone, so that shading (not colour) shows
#: the eyes, nose and lips to the landmark detector.
SKIN_RGBA = (0.86, 0.70, 0.60, 1.0)


@cache
def _pyrender() -> Any:
    """Import pyrender with a headless GL backend (EGL) unless the user chose one."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


@cache
def _scene_class() -> Any:
    """pyrender's Scene, with the lights handed to the shader in the order they were added.

    pyrender keeps light nodes in sets hashed by object id, so the shader summed them in an
    order that changed from one process to the next: the same view rendered with last-bit
    differences, and labelling the same mesh twice gave different FDPs.
    """
    pyrender = _pyrender()

    class OrderedLightScene(pyrender.Scene):
        @property
        def light_nodes(self) -> list:  # type: ignore[override]
            return sorted(super().light_nodes, key=lambda node: node.name or "")

    return OrderedLightScene


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    pose : (4, 4) float
        Camera-to-world transform; the camera looks along its -Z, +Y is image up.
    yfov : float
        Vertical field of view, radians.
    width, height : int
        Image size, pixels.
    """

    pose: np.ndarray
    yfov: float
    width: int
    height: int

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels)."""
        return 0.5 * self.height / np.tan(0.5 * self.yfov)

    @property
    def eye(self) -> np.ndarray:
        """Camera centre ``(3,)`` in world coordinates."""
        return self.pose[:3, 3]

    @property
    def forward(self) -> np.ndarray:
        """Unit viewing direction ``(3,)`` in world coordinates."""
        return -self.pose[:3, 2]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Parameters
        ----------
        points : (n, 3) float
            World coordinates.

        Returns
        -------
        xy : (n, 2) float
            Image pixels, origin top-left, y down.
        depth : (n,) float
            Distance along the viewing direction, world units (positive in front).
        """
        world_to_cam = np.linalg.inv(self.pose)
        cam = np.asarray(points, float) @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        depth = -cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = self.focal * cam[:, 0] / depth + 0.5 * self.width
            y = -self.focal * cam[:, 1] / depth + 0.5 * self.height
        return np.stack([x, y], axis=1), depth

    def rays(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-space rays through image points.

        Parameters
        ----------
        xy : (n, 2) float
            Image pixels, origin top-left (pixel centres at integer + 0.5).

        Returns
        -------
        origins : (n, 3) float
        directions : (n, 3) float
            Unit vectors, world coordinates.
        """
        xy = np.asarray(xy, float).reshape(-1, 2)
        d_cam = np.stack(
            [
                (xy[:, 0] - 0.5 * self.width) / self.focal,
                -(xy[:, 1] - 0.5 * self.height) / self.focal,
                -np.ones(len(xy)),
            ],
            axis=1,
        )
        d = d_cam @ self.pose[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.eye, d.shape).copy(), d


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world pose ``(4, 4)`` at ``eye`` looking at ``target`` with ``up`` roughly up."""
    eye = np.asarray(eye, float)
    back = eye - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross(np.asarray(up, float), back)
    if np.linalg.norm(right) < 1e-9:  # up parallel to the view: pick any perpendicular
        right = np.cross([1.0, 0.0, 0.0] if abs(back[0]) < 0.9 else [0.0, 1.0, 0.0], back)
    right /= np.linalg.norm(right)
    true_up = np.cross(back, right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, true_up, back, eye
    return pose


def framing_camera(
    points: np.ndarray,
    view_dir: np.ndarray,
    up: np.ndarray,
    width: int,
    height: int,
    *,
    yfov: float = 0.5,
    margin: float = 1.1,
    center: np.ndarray | None = None,
) -> Camera:
    """A camera looking along ``view_dir`` that fits ``points`` in the image.

    Parameters
    ----------
    points : (n, 3) float
        World points to fit (e.g. the mesh, or the face's landmarks).
    view_dir : (3,) float
        Direction the camera looks (toward the object), world coordinates.
    up : (3,) float
        World direction that should appear up in the image.
    width, height : int
        Image size, pixels.
    yfov : float
        Vertical field of view, radians.
    margin : float
        Scale of the fitted extent (1 = points touch the border).
    center : (3,) float, optional
        Point to aim at; default the centre of the points' bounding box in the view.
    """
    points = np.asarray(points, float)
    view_dir = np.asarray(view_dir, float) / np.linalg.norm(view_dir)
    pose0 = look_at(-view_dir, np.zeros(3), up)
    right, true_up = pose0[:3, 0], pose0[:3, 1]
    u, v = points @ right, points @ true_up
    if center is None:
        center = (
            right * 0.5 * (u.min() + u.max())
            + true_up * 0.5 * (v.min() + v.max())
            + view_dir * np.median(points @ view_dir)
        )
    half_w = margin * 0.5 * (u.max() - u.min())
    half_h = margin * 0.5 * (v.max() - v.min())
    tan_half = np.tan(0.5 * yfov)
    half_extent = max(half_h, half_w * height / width)
    depth_front = (points - center) @ view_dir
    distance = half_extent / tan_half - depth_front.min()
    distance = max(distance, 1e-6 + (depth_front.max() - depth_front.min()))
    eye = center - view_dir * distance
    return Camera(pose=look_at(eye, center, true_up), yfov=yfov, width=width, height=height)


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
    pyrender = _pyrender()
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
    pyrender = _pyrender()
    nodes = []
    right, up = camera.pose[:3, 0], camera.pose[:3, 1]
    # Raking light (the key 72 degrees above the view, the fills 78 degrees to the sides)
    # shows the relief of an untextured face to the detector. Measured (labelling accuracy,
    # median / max % of ES0, ICT and MediaPipe's face): key at 27 degrees 1.7/4.0 and 1.6/5.6
    # but ICT's brows at 11.8 (limit 12); 45: 1.7/4.7 and 3.3/7.0; 63: 1.8/5.6 and 3.0/6.0;
    # 72: 2.2/5.7 and 2.3/4.9, brows 9.4 and 4.8 (the best margins all round).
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


#: Uniform bounds of the light loops in pyrender's ``mesh.frag`` and the define that carries
#: each literal bound (the define also keys the program cache, one program per light count).
_LIGHT_LOOPS = (
    ("n_directional_lights", "AUTOFDP_N_DIRECTIONAL"),
    ("n_spot_lights", "AUTOFDP_N_SPOT"),
    ("n_point_lights", "AUTOFDP_N_POINT"),
)


#: FXAA (Lottes' console variant): a full-screen pass that blends along luminance edges,
#: ~1 ms on llvmpipe at 640x480 where 4x MSAA costs ~4x the scene's fragment work.
_FXAA_VERTEX = """#version 330 core
void main() {  // one triangle covering the viewport, no vertex buffer
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(2.0 * p - 1.0, 0.0, 1.0);
}
"""
_FXAA_FRAGMENT = """#version 330 core
uniform sampler2D image;
uniform vec2 texel;  // 1 / image size
out vec4 frag_color;
const vec3 LUMA = vec3(0.299, 0.587, 0.114);
const float REDUCE_MIN = 1.0 / 128.0;
const float REDUCE_MUL = 1.0 / 8.0;
const float SPAN_MAX = 8.0;
float luma(ivec2 p) { return dot(texelFetch(image, p, 0).rgb, LUMA); }
void main() {
    // Neighbours at whole-texel offsets: texelFetch, no filtering (cheaper on llvmpipe).
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 top = textureSize(image, 0) - 1;
    vec2 uv = gl_FragCoord.xy * texel;
    vec4 centre = texelFetch(image, p, 0);
    float nw = luma(clamp(p + ivec2(-1, -1), ivec2(0), top));
    float ne = luma(clamp(p + ivec2(1, -1), ivec2(0), top));
    float sw = luma(clamp(p + ivec2(-1, 1), ivec2(0), top));
    float se = luma(clamp(p + ivec2(1, 1), ivec2(0), top));
    float m = dot(centre.rgb, LUMA);
    float lo = min(m, min(min(nw, ne), min(sw, se)));
    float hi = max(m, max(max(nw, ne), max(sw, se)));
    vec2 dir = vec2(-((nw + ne) - (sw + se)), (nw + sw) - (ne + se));
    float reduce = max((nw + ne + sw + se) * 0.25 * REDUCE_MUL, REDUCE_MIN);
    dir = clamp(dir / (min(abs(dir.x), abs(dir.y)) + reduce), -SPAN_MAX, SPAN_MAX) * texel;
    vec3 a = 0.5 * (texture(image, uv - dir / 6.0).rgb + texture(image, uv + dir / 6.0).rgb);
    vec3 b = 0.5 * a + 0.25 * (texture(image, uv - 0.5 * dir).rgb
                               + texture(image, uv + 0.5 * dir).rgb);
    float lb = dot(b, LUMA);
    frag_color = vec4((lb < lo || lb > hi) ? a : b, centre.a);
}
"""


@cache
def _gl_classes() -> type:
    """pyrender subclasses for :class:`Renderer`; returns the offscreen renderer class.

    Built on first use because pyrender may only be imported by :func:`_pyrender`. Everything
    is scoped to instances of these classes: no pyrender module attribute is patched, so
    other users of pyrender in the process (e.g. a test's own ``OffscreenRenderer``) keep
    pyrender's behaviour.
    """
    pyrender = _pyrender()
    import OpenGL.contextdata
    from OpenGL import GL
    from OpenGL.GL import shaders
    from pyrender.renderer import Renderer as PyrenderRenderer
    from pyrender.shader_program import ShaderProgram, ShaderProgramCache

    class LiteralLoopProgram(ShaderProgram):
        """pyrender's program with the light-loop bounds of ``mesh.frag`` made literal."""

        def _load(self, shader_filename: str) -> str:
            text = super()._load(shader_filename)
            if os.path.basename(shader_filename) != "mesh.frag":
                return text
            for uniform, define in _LIGHT_LOOPS:
                loop = f"i < {uniform};"
                if text.count(loop) != 1:  # another pyrender version: keep its shader as is
                    logger.warning("pyrender mesh.frag has no loop %r; not specialised", loop)
                    continue
                text = text.replace(loop, f"i < {int(self.defines[define])};")
            return text

    class LiteralLoopCache(ShaderProgramCache):
        """Program cache whose PBR programs are specialised to ``light_counts``."""

        light_counts: tuple[int, int, int] = (0, 0, 0)  # directional, spot, point

        def get_program(
            self,
            vertex_shader: str,
            fragment_shader: str,
            geometry_shader: str | None = None,
            defines: dict[str, Any] | None = None,
        ) -> Any:
            if fragment_shader != "mesh.frag":
                return super().get_program(vertex_shader, fragment_shader, geometry_shader,
                                           defines)
            defines = dict(defines or {})
            for (_, define), count in zip(_LIGHT_LOOPS, self.light_counts, strict=True):
                defines[define] = count
            names = (vertex_shader, fragment_shader, geometry_shader)
            key = (OpenGL.contextdata.getContext(), names, tuple(sorted(defines.items())))
            if key not in self._program_cache:
                paths = [None if n is None else os.path.join(self.shader_dir, n) for n in names]
                self._program_cache[key] = LiteralLoopProgram(*paths, defines=defines)
            return self._program_cache[key]

    class GLRenderer(PyrenderRenderer):
        """pyrender's renderer with ``samples`` MSAA samples, optional FXAA, colour readback.

        Framebuffers: the scene is drawn into ``_main_fb_ms`` (``samples`` samples; the same
        framebuffer as ``_main_fb`` when ``samples`` is 1), resolved into ``_main_fb``
        (colour in a texture when ``fxaa``), and with ``fxaa`` filtered into ``_post_fb``.
        """

        def __init__(self, width: int, height: int, samples: int, fxaa: bool) -> None:
            super().__init__(width, height)
            self.samples, self.fxaa = samples, fxaa
            self._program_cache = LiteralLoopCache()
            self._post_fb = self._post_cb = self._post_db = None
            self._fxaa_program = self._fxaa_vao = None

        def render(self, scene: Any, flags: int, seg_node_map: Any = None) -> Any:
            # The literal loop bounds must equal what pyrender would pass as uniforms.
            limits = self._compute_max_n_lights(flags)
            self._program_cache.light_counts = (
                min(len(scene.directional_light_nodes), limits[0]),
                min(len(scene.spot_light_nodes), limits[1]),
                min(len(scene.point_light_nodes), limits[2]),
            )
            return super().render(scene, flags, seg_node_map)

        def _configure_main_framebuffer(self) -> None:
            # pyrender's version with the sample count as a parameter.
            size = (self.viewport_width, self.viewport_height)
            if self._main_fb is not None and self._main_fb_dims != size:
                self._delete_main_framebuffer()
            if self._main_fb is not None:
                return
            samples = min(self.samples, int(GL.glGetIntegerv(GL.GL_MAX_SAMPLES)))
            self._main_fb, self._main_cb, self._main_db = _framebuffer(
                *size, 1, texture=self.fxaa
            )
            if samples > 1:
                self._main_fb_ms, self._main_cb_ms, self._main_db_ms = _framebuffer(
                    *size, samples
                )
            else:
                self._main_fb_ms = self._main_fb
            if self.fxaa:
                self._post_fb, self._post_cb, self._post_db = _framebuffer(*size, 1)
                self._fxaa_program = shaders.compileProgram(
                    shaders.compileShader(_FXAA_VERTEX, GL.GL_VERTEX_SHADER),
                    shaders.compileShader(_FXAA_FRAGMENT, GL.GL_FRAGMENT_SHADER),
                    validate=False,  # validation needs the VAO bound: done at draw time
                )
                self._fxaa_vao = GL.glGenVertexArrays(1)
            self._main_fb_dims = size

        def _delete_main_framebuffer(self) -> None:
            fbs = {self._main_fb, self._main_fb_ms, self._post_fb} - {None}
            rbs = {self._main_db, self._main_cb_ms, self._main_db_ms, self._post_cb,
                   self._post_db} - {None}
            if fbs:
                GL.glDeleteFramebuffers(len(fbs), list(fbs))
            if self._main_cb is not None and self.fxaa:
                GL.glDeleteTextures([self._main_cb])
            elif self._main_cb is not None:
                rbs.add(self._main_cb)
            if rbs:
                GL.glDeleteRenderbuffers(len(rbs), list(rbs))
            if self._fxaa_program is not None:
                GL.glDeleteProgram(self._fxaa_program)
                GL.glDeleteVertexArrays(1, [self._fxaa_vao])
            self._main_fb = self._main_cb = self._main_db = None
            self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
            self._post_fb = self._post_cb = self._post_db = None
            self._fxaa_program = self._fxaa_vao = None
            self._main_fb_dims = (None, None)

        def _read_main_framebuffer(self, scene: Any, flags: int) -> tuple[np.ndarray, None]:
            width, height = self._main_fb_dims
            if self._main_fb_ms != self._main_fb:  # resolve the samples
                GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
                GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
                GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height,
                                     GL.GL_COLOR_BUFFER_BIT, GL.GL_NEAREST)
            result = self._main_fb
            if self.fxaa:
                self._fxaa_pass(width, height)
                result = self._post_fb
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, result)
            # RGBA: rows are 4-byte aligned at any width (RGB rows are padded by the default
            # pack alignment), and llvmpipe reads RGBA faster.
            data = GL.glReadPixels(0, 0, width, height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
            rgba = np.frombuffer(data, np.uint8).reshape(height, width, 4)
            return np.ascontiguousarray(rgba[::-1, :, :3]), None  # GL row 0 is the bottom

        def _fxaa_pass(self, width: int, height: int) -> None:
            # pyrender sets depth test, blending, culling, program and VAO before each of its
            # draws, so changing them here does not leak into the next frame.
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._post_fb)
            GL.glViewport(0, 0, width, height)
            GL.glDisable(GL.GL_DEPTH_TEST)
            GL.glDisable(GL.GL_BLEND)
            GL.glDisable(GL.GL_CULL_FACE)
            GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
            GL.glUseProgram(self._fxaa_program)
            GL.glActiveTexture(GL.GL_TEXTURE0)
            GL.glBindTexture(GL.GL_TEXTURE_2D, self._main_cb)
            GL.glUniform1i(GL.glGetUniformLocation(self._fxaa_program, "image"), 0)
            GL.glUniform2f(GL.glGetUniformLocation(self._fxaa_program, "texel"),
                           1.0 / width, 1.0 / height)
            GL.glBindVertexArray(self._fxaa_vao)
            GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)
            GL.glBindVertexArray(0)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
            GL.glUseProgram(0)

    def _framebuffer(
        width: int, height: int, samples: int, texture: bool = False
    ) -> tuple[int, int, int]:
        """A framebuffer with RGBA colour and 24-bit depth: ``(fb, colour, depth)``.

        ``samples`` > 1: multisampled renderbuffers. ``texture``: the colour is a linearly
        filtered texture (for the FXAA pass) instead of a renderbuffer.
        """

        def storage(fmt: int) -> int:
            buffer = GL.glGenRenderbuffers(1)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, buffer)
            if samples > 1:
                GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt,
                                                    width, height)
            else:
                GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, width, height)
            return buffer

        if texture:
            colour = GL.glGenTextures(1)
            GL.glBindTexture(GL.GL_TEXTURE_2D, colour)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGBA8, width, height, 0, GL.GL_RGBA,
                            GL.GL_UNSIGNED_BYTE, None)
            for name, value in ((GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR),  # no mipmaps
                                (GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR),
                                (GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_EDGE),
                                (GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE)):
                GL.glTexParameteri(GL.GL_TEXTURE_2D, name, value)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        else:
            colour = storage(GL.GL_RGBA)
        depth = storage(GL.GL_DEPTH_COMPONENT24)
        fb = GL.glGenFramebuffers(1)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
        if texture:
            GL.glFramebufferTexture2D(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                      GL.GL_TEXTURE_2D, colour, 0)
        else:
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                         GL.GL_RENDERBUFFER, colour)
        GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT,
                                     GL.GL_RENDERBUFFER, depth)
        return fb, colour, depth

    class Offscreen(pyrender.OffscreenRenderer):
        """pyrender's offscreen renderer (EGL context and all) drawing with GLRenderer."""

        live = 0  # contexts of this class not yet deleted

        def __init__(self, width: int, height: int, samples: int, fxaa: bool) -> None:
            self._samples, self._fxaa = samples, fxaa
            super().__init__(width, height)

        def _create(self) -> None:
            super()._create()  # leaves the new context current
            self._renderer = GLRenderer(self.viewport_width, self.viewport_height,
                                        self._samples, self._fxaa)
            # Imported now, not in delete(), which may run at interpreter shutdown.
            self._egl = None
            if getattr(self._platform, "_egl_context", None) is not None:
                from OpenGL import EGL

                self._egl = EGL
            Offscreen.live += 1

        def delete(self) -> None:
            platform = self._platform
            if platform is None:
                return  # deleted already (close(), then garbage collection)
            Offscreen.live -= 1
            EGL = self._egl
            if Offscreen.live == 0 or EGL is None or platform._egl_context is None:
                super().delete()
                return
            # pyrender's EGL delete_context also calls eglTerminate on the display, which
            # every context of the process shares: the renderers still open would lose
            # theirs (EGL_BAD_DISPLAY). Destroy only this context.
            platform.make_current()
            self._renderer.delete()
            display = platform._egl_display
            EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE,
                               EGL.EGL_NO_CONTEXT)
            EGL.eglDestroyContext(display, platform._egl_context)
            platform._egl_context = platform._egl_display = None
            self._renderer = self._platform = None

    return Offscreen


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
        tuned on; 1 (aliased edges) is roughly 2.5x faster on llvmpipe.
    lighting : {"studio", "key"}
        ``"studio"`` (default): key light from above plus two side fills, the labelling
        look. ``"key"``: the key light and a stronger ambient term, cheaper per pixel.
    fxaa : bool
        Smooth edges with a full-screen FXAA pass after the resolve (about 1 ms): with
        ``samples=1`` it is the cheap stand-in for MSAA on a software rasteriser.

    Notes
    -----
    The ICT FaceKit head (52k triangles) at 640x480 on llvmpipe, two shared cores: about
    3 ms upload per frame, and 30-50 ms draw with the defaults, 15-25 ms with
    :data:`VIDEO_SETTINGS` (the spread is the machine's other load;
    ``benchmarks/bench_render.py``).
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
        pyrender = _pyrender()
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
        self.scene = _scene_class()(
            bg_color=[1.0, 1.0, 1.0, 1.0], ambient_light=[_AMBIENT[lighting]] * 3
        )
        self.scene.add(pyrender.Mesh([primitive]))
        self._camera_node = None
        self._camera_offset: np.ndarray | None = None
        self._light_nodes: list[Any] = []
        self._renderer = _gl_classes()(self.width, self.height, self.samples, self.fxaa)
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
        pyrender = _pyrender()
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


@dataclass
class RenderCache:
    """One :class:`Renderer` per (mesh, size), reused across views of a labelling run."""

    renderers: dict[tuple[int, int, int], Renderer] = field(default_factory=dict)

    def get(self, mesh: FaceMesh, width: int, height: int) -> Renderer:
        key = (id(mesh), width, height)
        if key not in self.renderers:
            self.renderers[key] = Renderer(mesh, width, height)
        return self.renderers[key]

    def close(self) -> None:
        for renderer in self.renderers.values():
            renderer.close()
        self.renderers.clear()


def render_color(
    mesh: FaceMesh, camera: Camera, vertices: np.ndarray | None = None
) -> np.ndarray:
    """Render one colour image ``(h, w, 3) uint8`` of ``mesh`` (a one-shot :class:`Renderer`)."""
    with Renderer(mesh, camera.width, camera.height) as renderer:
        return renderer.draw(vertices, camera)
