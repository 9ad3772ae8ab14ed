"""The ``autofdp review`` window: a thin open3d layer over the editing model.

Toolkit. The legacy ``open3d.visualization.VisualizerWithKeyCallback`` (OpenGL through GLFW). Issue
5 measured on Mesa llvmpipe under Xvfb (what CI has): the legacy visualizer opens in 0.15 s and
draws an 82k-face head at 23 fps, while the new ``open3d.visualization.gui`` (Filament on software
Vulkan) left a 3,480-face scene black, froze ``render_to_image`` for over 50 s and stalled 9-250 s
after material changes; a review window CI cannot test reliably is not acceptable, and users on
real GPUs lose little. ``VisualizerWithEditing`` segfaults on picking, and
``VisualizerWithVertexSelection`` picks but has no key callbacks. So: key callbacks from
``VisualizerWithKeyCallback``, and picking done here: its mouse callbacks (open3d >= 0.17) give
the cursor, a ray from the current pinhole camera is cast into the mesh with open3d's
``RaycastingScene``, giving the exact surface point and triangle (a clicked point, not only a
vertex). Registering mouse callbacks switches off open3d's own mouse navigation, so drag-rotate
and pan are re-made with ``ViewControl.rotate``/``translate`` exactly as open3d's C++ does; the
wheel (not registered) still zooms.

What the legacy toolkit lacks, and the replacement:

* 3D text: the FDP numbers are flat text meshes (``open3d.t.geometry.TriangleMesh.create_text``)
  laid in the face frame's x-y plane beside each marker (readable from the front).
* panels and lists: the FDP list with status, the help and every message go to the terminal
  (``p``, ``h``); the window title shows the selection, the FAP preview and ``*`` for unsaved
  edits. open3d has no call to retitle a window, so the title is set through Xlib (ctypes);
  without X11 (macOS, Wayland without XWayland) title changes are printed instead.
* sliders: keys (``+``/``-`` radius, ``[``/``]`` FAP value).
* a close dialog: ``q`` with unsaved edits refuses once and says so; closing the window from the
  window manager (which GLFW cannot veto) asks in the terminal, or, with no terminal, writes the
  edits to ``<rig>.unsaved.json`` rather than losing them.

Every key and click goes through :class:`ReviewController` (no GUI imports), which calls the model;
the Xvfb test drives the window through the same :meth:`ReviewWindow.press` and
:meth:`ReviewWindow.click_pixel` the GLFW callbacks call.
"""


from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError
from autofdp.io.mesh import FaceMesh
from autofdp.review.controller import (
    BINDINGS,
    CTRL,
    RELEASE,
    REPEAT,
    REPEATABLE,
    SHIFT,
    Binding,
    ReviewController,
    terminal_ask,
    terminal_say,
)
from autofdp.review.model import ReviewModel
from autofdp.review.mouse import MouseNavigation
from autofdp.review.view import (
    BASE_COLOUR,
    LABEL_COLOUR,
    LABEL_HEIGHT,
    LOW_MARKER_RADIUS,
    MARKER_RADIUS,
    SELECTED_COLOUR,
    SELECTED_MARKER_RADIUS,
    SurfacePicker,
    confidence_colour,
    face_view,
    heat_colours,
    view_project,
    view_ray,
)
from autofdp.review.x11 import WindowTitle, check_display

logger = logging.getLogger(__name__)

class ReviewWindow:
    """The open3d window over a controller.

    Parameters
    ----------
    mesh : FaceMesh
        The loaded mesh (its texture and UVs are drawn when present).
    model : ReviewModel
    width, height : int
        Window size, pixels.
    say : callable
        Messages to the user.
    """

    def __init__(self, mesh: FaceMesh, model: ReviewModel, *, width: int = 1280,
                 height: int = 960, say: Callable[[str], None] = terminal_say) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.mesh = mesh
        self.model = model
        self.say = say
        self.controller = ReviewController(model, say=say)
        self.es0 = float(model.rig["fapu"]["ES0"])
        self.picker = SurfacePicker(model.vertices, model.faces)
        self._normals_faces = mesh.faces
        check_display()
        self._initial_title = f"autofdp review [{os.getpid()}]"
        self.vis = o3d.visualization.VisualizerWithKeyCallback()
        if not self.vis.create_window(self._initial_title, width, height):
            raise AutofdpError("cannot open the review window: no display (set DISPLAY, or run "
                               "under xvfb-run)")
        self.title = WindowTitle(self._initial_title, say=lambda _t: None)
        # shift+click moves a point: a shifted drag does not turn the view
        self._mouse = MouseNavigation(self.click_pixel, still_with=SHIFT)
        self._build_geometry()
        self._register()
        self.refresh()
        self.frame_face()

    def frame_face(self) -> None:
        """Look at the head from the front, framed as the overview picture and videos frame it.

        open3d's own reset frames the whole mesh, which leaves a full body's face a few dozen
        pixels tall; its reset still runs first, for the clipping planes of the whole scene.
        """
        self.vis.reset_view_point(True)
        control = self.vis.get_view_control()
        params = control.convert_to_pinhole_camera_parameters()
        intrinsic, extrinsic = face_view(
            self.model.vertices, self.model.rig, np.asarray(params.intrinsic.intrinsic_matrix),
            params.intrinsic.width, params.intrinsic.height)
        params.intrinsic.intrinsic_matrix = intrinsic
        params.extrinsic = extrinsic
        if not control.convert_from_pinhole_camera_parameters(params):
            logger.warning("open3d refused the face view; showing the whole mesh")

    # -- geometry -----------------------------------------------------------------------------

    def _build_geometry(self) -> None:
        o3d = self.o3d
        render = self.mesh.render_mesh
        self._render_faces = np.asarray(render.faces, dtype=np.int64)
        self._to_file = self.mesh.render_to_file
        base = self._base_colours()
        self._base = base
        self.surface = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.model.vertices[self._to_file]),
            o3d.utility.Vector3iVector(self._render_faces.astype(np.int32)))
        self.surface.vertex_colors = o3d.utility.Vector3dVector(base)
        self.textured = None
        if self.mesh.texture is not None and self.mesh.uv is not None:
            self.textured = o3d.geometry.TriangleMesh(self.surface)
            uv = self.mesh.uv[self._render_faces].reshape(-1, 2).copy()
            uv[:, 1] = 1.0 - uv[:, 1]  # OBJ v up -> open3d's image rows down
            self.textured.triangle_uvs = o3d.utility.Vector2dVector(uv)
            self.textured.triangle_material_ids = o3d.utility.IntVector(
                np.zeros(len(self._render_faces), dtype=np.int32))
            self.textured.textures = [o3d.geometry.Image(np.ascontiguousarray(self.mesh.texture))]
        self._set_normals(self.model.vertices)
        self.markers = o3d.geometry.TriangleMesh()
        self.labels = o3d.geometry.TriangleMesh()
        sphere = o3d.geometry.TriangleMesh.create_sphere(1.0, resolution=8)
        self._sphere_v = np.asarray(sphere.vertices)
        self._sphere_f = np.asarray(sphere.triangles)
        self._shown_surface = None
        self._label_cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._labels_shown = False

    def _base_colours(self) -> np.ndarray:
        """``(k, 3)`` per render vertex: the texture sampled at its UV, or a skin grey."""
        k = len(self._to_file)
        if self.mesh.texture is None or self.mesh.uv is None:
            return np.tile(BASE_COLOUR, (k, 1))
        tex = self.mesh.texture
        h, w = tex.shape[:2]
        col = np.clip((self.mesh.uv[:, 0] * w).astype(int), 0, w - 1)
        row = np.clip(((1.0 - self.mesh.uv[:, 1]) * h).astype(int), 0, h - 1)
        return tex[row, col, :3].astype(np.float64) / 255.0

    def _set_normals(self, vertices: np.ndarray) -> None:
        from autofdp.geometry.normals import vertex_normals

        normals = vertex_normals(vertices, self.mesh.faces)[self._to_file]
        self.surface.vertex_normals = self.o3d.utility.Vector3dVector(normals)
        if self.textured is not None:
            self.textured.vertex_normals = self.o3d.utility.Vector3dVector(normals)

    def _marker_mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All FDP spheres as one mesh: vertices, triangles, colours."""
        model = self.model
        verts, tris, cols = [], [], []
        for fdp in model.rig["fdp"]:
            conf = model.confidence(fdp) or 0.0
            radius = LOW_MARKER_RADIUS if model.low_confidence(fdp) else MARKER_RADIUS
            colour = confidence_colour(conf)
            if fdp == model.selected:
                radius, colour = SELECTED_MARKER_RADIUS, SELECTED_COLOUR
            tris.append(self._sphere_f + len(verts) * len(self._sphere_v))
            verts.append(model.position(fdp) + radius * self.es0 * self._sphere_v)
            cols.append(np.tile(colour, (len(self._sphere_v), 1)))
        if not verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros((0, 3))
        return np.concatenate(verts), np.concatenate(tris), np.concatenate(cols)

    def _label_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Every FDP number as flat text in the face frame's x-y plane, beside its marker."""
        frame = self.model.rig["frame"]
        axes = np.array([frame["x"], frame["y"], frame["z"]], dtype=np.float64)
        scale = LABEL_HEIGHT * self.es0 / 12.0  # create_text glyphs are ~12 units tall
        verts, tris, count = [], [], 0
        for fdp in self.model.rig["fdp"]:
            if fdp not in self._label_cache:
                text = self.o3d.t.geometry.TriangleMesh.create_text(fdp, depth=0.0).to_legacy()
                self._label_cache[fdp] = (np.asarray(text.vertices), np.asarray(text.triangles))
            local, faces = self._label_cache[fdp]
            offset = np.array([MARKER_RADIUS * 1.5, MARKER_RADIUS * 0.5, MARKER_RADIUS * 2.0])
            placed = (self.model.position(fdp) + (offset * self.es0) @ axes
                      + (local * scale) @ axes)
            verts.append(placed)
            # create_text winds its glyphs clockwise seen from +z: flip them to face the viewer
            tris.append(faces[:, ::-1] + count)
            count += len(placed)
        if not verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
        return np.concatenate(verts), np.concatenate(tris)

    # -- drawing ------------------------------------------------------------------------------

    def refresh(self) -> None:
        """Redraw everything from the model: surface colours and shape, markers, labels, title."""
        o3d = self.o3d
        shape = self.controller.shape()
        points = o3d.utility.Vector3dVector(shape[self._to_file])
        region = self.controller.show_region and self.model.selected is not None
        weights = self.model.region_weights() if region else None
        use_texture = self.textured is not None and (weights is None or not weights.any())
        surface = self.textured if use_texture else self.surface
        surface.vertices = points
        if not use_texture:
            surface.vertex_colors = o3d.utility.Vector3dVector(self._surface_colours(weights))
        self._set_normals(shape)
        self._show_surface(surface)
        v, t, c = self._marker_mesh()
        self.markers.vertices = o3d.utility.Vector3dVector(v)
        self.markers.triangles = o3d.utility.Vector3iVector(t.astype(np.int32))
        self.markers.vertex_colors = o3d.utility.Vector3dVector(c)
        self.markers.compute_vertex_normals()
        self._update("markers", self.markers)
        self._refresh_labels()
        self.title.set(self.controller.title())

    def _surface_colours(self, weights: np.ndarray | None) -> np.ndarray:
        """Base colours with the region's weights blended in as a heat map."""
        if weights is None:
            return self._base
        w = weights[self._to_file]
        alpha = np.where(w > 0, 0.45 + 0.5 * w, 0.0)[:, None]
        return self._base * (1 - alpha) + heat_colours(w) * alpha

    def _show_surface(self, surface) -> None:
        if self._shown_surface is surface:
            self.vis.update_geometry(surface)
            return
        if self._shown_surface is not None:
            self.vis.remove_geometry(self._shown_surface, reset_bounding_box=False)
        self.vis.add_geometry(surface, reset_bounding_box=self._shown_surface is None)
        self._shown_surface = surface

    def _update(self, name: str, geometry) -> None:
        added = getattr(self, f"_{name}_added", False)
        if added:
            self.vis.update_geometry(geometry)
        else:
            self.vis.add_geometry(geometry, reset_bounding_box=False)
            setattr(self, f"_{name}_added", True)

    def _refresh_labels(self) -> None:
        if not self.controller.show_labels:
            if self._labels_shown:
                self.vis.remove_geometry(self.labels, reset_bounding_box=False)
                self._labels_shown = False
            return
        v, t = self._label_mesh()
        self.labels.vertices = self.o3d.utility.Vector3dVector(v)
        self.labels.triangles = self.o3d.utility.Vector3iVector(t.astype(np.int32))
        self.labels.paint_uniform_color(LABEL_COLOUR)
        self.labels.compute_vertex_normals()
        if self._labels_shown:
            self.vis.update_geometry(self.labels)
        else:
            self.vis.add_geometry(self.labels, reset_bounding_box=False)
            self._labels_shown = True

    # -- input: the same entry points for GLFW and for tests ------------------------------------

    def _register(self) -> None:
        keys = sorted({k for b in BINDINGS for k in b.keys})
        for key in keys:
            self.vis.register_key_action_callback(
                key, lambda _vis, action, mods, key=key: self._on_key(key, action, mods))
        self.vis.register_mouse_button_callback(self._mouse.on_button)
        self.vis.register_mouse_move_callback(self._mouse.on_move)

    def _on_key(self, key: int, action: int, mods: int) -> bool:
        if action == RELEASE:
            return False
        binding = self.binding_for(key, mods)
        if binding is None or (action == REPEAT and binding.action not in REPEATABLE):
            return False
        self.press(binding.action)
        return False  # press() already updated the geometry it changed

    @staticmethod
    def binding_for(key: int, mods: int) -> Binding | None:
        """The binding of a key with these modifiers (exact shift/ctrl match)."""
        mods &= SHIFT | CTRL
        for binding in BINDINGS:
            if key in binding.keys and binding.mods == mods:
                return binding
        return None

    def press(self, action: str) -> bool:
        """Run a key action (what the key callbacks call); redraw; return whether it changed."""
        changed = self.controller.do(action)
        if action == "reset_view":
            self.frame_face()
        if action == "quit" and changed:
            self.vis.close()
            return True
        if changed or action in ("save", "save_as", "undo", "redo"):
            self.refresh()
        return changed

    def click_pixel(self, x: float, y: float, mods: int = 0) -> bool:
        """A click at a window position (what the mouse callback calls on a click)."""
        origin, direction = view_ray(self.vis.get_view_control(), x, y)
        hit = self.picker.pick(origin, direction)
        if hit is None:
            return False
        face, point = hit
        changed = self.controller.click(point, self.model.faces[face], move=bool(mods & SHIFT))
        if changed:
            self.refresh()
        return changed

    def project(self, points: np.ndarray) -> np.ndarray:
        """``(k, 3)`` mesh points -> ``(k, 2)`` window positions under the current camera."""
        return view_project(self.vis.get_view_control(), points)

    # -- loop ---------------------------------------------------------------------------------

    def step(self) -> bool:
        """Process events and draw one frame; False once the window is closing."""
        alive = self.vis.poll_events()
        self.vis.update_renderer()
        self.title.retry()
        return bool(alive)

    def screenshot(self, path: str | Path) -> Path:
        """Render and write the window's content as a PNG."""
        from PIL import Image

        self.step()
        image = np.asarray(self.vis.capture_screen_float_buffer(do_render=True))
        path = Path(path)
        Image.fromarray((np.clip(image, 0, 1) * 255).astype(np.uint8)).save(path)
        return path

    def run(self) -> None:
        """The event loop until the window closes, then the unsaved-edits question."""
        while self.step():
            time.sleep(1 / 120)  # poll_events does not block: keep an idle window cheap
        self._on_closed()
        self.vis.destroy_window()

    def _on_closed(self) -> None:
        """Closed by the window manager with unsaved edits: ask, or keep them in a side file."""
        if not self.model.dirty or self.controller.quit_confirmed:
            return
        edits = len(self.model.history)
        if sys.stdin and sys.stdin.isatty():
            answer = terminal_ask(f"the window closed with {edits} unsaved edit(s); save them "
                                   f"to {self.model.path}? [y/N] ")
            if answer.strip().lower().startswith("y"):
                self.controller.do("save")
                return
            self.say("edits discarded")
            return
        side = self.model.path.with_name(self.model.path.name.removesuffix(".json")
                                         + ".unsaved.json")
        self.model.save(side)
        self.say(f"the window closed with {edits} unsaved edit(s); kept them in {side}")


def open_review(mesh_path: Path, rig_path: Path, *, texture: str | None = None,
                width: int = 1280, height: int = 960,
                say: Callable[[str], None] = terminal_say) -> ReviewWindow:
    """Load the mesh and rig and open the window (not yet running its loop)."""
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import check_mesh_matches, read_rig

    mesh = load_mesh(mesh_path, texture=texture)
    rig = read_rig(rig_path)
    check_mesh_matches(rig, mesh, str(rig_path))
    model = ReviewModel(mesh.vertices, mesh.faces, rig, path=rig_path)
    return ReviewWindow(mesh, model, width=width, height=height, say=say)


def run_review(mesh_path: Path, rig_path: Path, *, texture: str | None = None) -> int:
    """``autofdp review MESH RIG``: open the window, run it until closed; the exit status.

    Raises
    ------
    AutofdpError
        Mesh or rig cannot be read, they do not belong together, or no display.
    """
    window = open_review(mesh_path, rig_path, texture=texture)
    controller = window.controller
    terminal_say(f"autofdp review: {len(window.model.rig['fdp'])} FDPs, "
         f"{len(window.model.rig.get('missing', {}))} missing, "
         f"{len(window.model.problems())} to check (m cycles through them); h for help")
    controller.do("list")
    window.run()
    return 0
