"""pyrender's GL machinery as :class:`autofdp.render.renderer.Renderer` uses it.

- :func:`pyrender_module`: pyrender imported with a headless backend. pyrender picks its GL
  backend from ``PYOPENGL_PLATFORM`` when it is first imported, so the import lives here
  only, which sets ``egl`` unless the user chose a platform.
- :func:`ordered_light_scene`: a Scene whose lights reach the shader in a fixed order.
- :func:`offscreen_class`: pyrender's offscreen renderer (its EGL context, deleted without
  tearing down the other renderers' display) drawing through a small subclass of pyrender's
  renderer that

  - bounds the light loops of pyrender's PBR fragment shader by compile-time constants.
    llvmpipe runs every fragment-shader loop with a uniform bound at least once under an
    execution mask, so pyrender's three loops (directional, point, spot lights) cost three
    light evaluations per sample even when the scene has no point or spot light; with
    literal bounds LLVM unrolls the directional loop and drops the empty ones. Same
    arithmetic, same picture, a cheaper fragment shader;
  - makes the multisample count a parameter (pyrender hard-codes 4);
  - optionally smooths edges with an FXAA pass (:data:`FXAA_FRAGMENT`) after the resolve;
  - reads back the colour only: pyrender also blits and reads the depth buffer and
    linearises it in numpy, which we never use.
"""

from __future__ import annotations

import logging
import os
from functools import cache
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)


@cache
def pyrender_module() -> Any:
    """Import pyrender with a headless GL backend (EGL) unless the user chose one."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


@cache
def ordered_light_scene() -> Any:
    """pyrender's Scene, with the lights handed to the shader in the order they were added.

    pyrender keeps light nodes in sets hashed by object id, so the shader summed them in an
    order that changed from one process to the next: the same view rendered with last-bit
    differences, and labelling the same mesh twice gave different FDPs.
    """
    pyrender = pyrender_module()

    class OrderedLightScene(pyrender.Scene):
        @property
        def light_nodes(self) -> list:  # type: ignore[override]
            return sorted(super().light_nodes, key=lambda node: node.name or "")

    return OrderedLightScene


#: Uniform bounds of the light loops in pyrender's ``mesh.frag`` and the define that carries
#: each literal bound (the define also keys the program cache, one program per light count).
_LIGHT_LOOPS = (
    ("n_directional_lights", "AUTOFDP_N_DIRECTIONAL"),
    ("n_spot_lights", "AUTOFDP_N_SPOT"),
    ("n_point_lights", "AUTOFDP_N_POINT"),
)


#: FXAA (Lottes' console variant): a full-screen pass that blends along luminance edges, far
#: cheaper on llvmpipe than 4x MSAA, which shades every sample.
FXAA_VERTEX = """#version 330 core
void main() {  // one triangle covering the viewport, no vertex buffer
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(2.0 * p - 1.0, 0.0, 1.0);
}
"""
FXAA_FRAGMENT = """#version 330 core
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
def offscreen_class() -> type:
    """pyrender subclasses for :class:`~autofdp.render.renderer.Renderer`: the offscreen class.

    Built on first use because pyrender may only be imported by :func:`pyrender_module`. Everything
    is scoped to instances of these classes: no pyrender module attribute is patched, so
    other users of pyrender in the process (e.g. a test's own ``OffscreenRenderer``) keep
    pyrender's behaviour.
    """
    pyrender = pyrender_module()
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
                    shaders.compileShader(FXAA_VERTEX, GL.GL_VERTEX_SHADER),
                    shaders.compileShader(FXAA_FRAGMENT, GL.GL_FRAGMENT_SHADER),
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
