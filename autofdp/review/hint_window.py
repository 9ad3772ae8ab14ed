"""The window of ``autofdp review MESH --hints hints.json``: five clicks on the surface.

A thin open3d layer (the same legacy visualizer, ray picking and X11 checks as
:mod:`autofdp.review.window`) over :class:`autofdp.review.hint_picker.HintPicker`: a click (no
drag) places the next hint, ``u`` undoes, ``s`` writes the file once five are placed and
closes, ``q`` quits without writing. Left drag rotates, ctrl+drag pans, the wheel zooms.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError
from autofdp.io.mesh import FaceMesh
from autofdp.review.controller import terminal_say
from autofdp.review.hint_picker import HintPicker
from autofdp.review.mouse import MouseNavigation
from autofdp.review.view import BASE_COLOUR, SurfacePicker, view_project, view_ray
from autofdp.review.x11 import check_display

#: Marker radius in eye-distance-free units: a share of the mesh's bounding-box diagonal.
HINT_MARKER = 0.008


class HintWindow:
    """The open3d window collecting five hints on ``mesh`` into ``path``."""

    def __init__(self, mesh: FaceMesh, path: Path, *, width: int = 1280, height: int = 960,
                 say: Callable[[str], None] = terminal_say) -> None:
        import open3d as o3d

        self.o3d, self.mesh, self.path, self.say = o3d, mesh, Path(path), say
        self.hints = HintPicker()
        self.written: Path | None = None
        self.picker = SurfacePicker(mesh.vertices, mesh.faces)
        self.radius = HINT_MARKER * float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
        check_display()
        self.vis = o3d.visualization.VisualizerWithKeyCallback()
        if not self.vis.create_window("autofdp review: hints", width, height):
            raise AutofdpError("cannot open the review window: no display (set DISPLAY, or run "
                               "under xvfb-run)")
        surface = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                            o3d.utility.Vector3iVector(mesh.faces))
        surface.compute_vertex_normals()
        surface.paint_uniform_color(BASE_COLOUR)
        self.vis.add_geometry(surface)
        self._markers = None
        self._mouse = MouseNavigation(lambda x, y, _mods: self.click_pixel(x, y))
        for key, action in ((ord("U"), self.undo), (ord("S"), self.save),
                            (ord("Q"), self.quit)):
            self.vis.register_key_callback(key, lambda _vis, act=action: act())
        self.vis.register_mouse_button_callback(self._mouse.on_button)
        self.vis.register_mouse_move_callback(self._mouse.on_move)
        self.say(self.hints.prompt())

    def _redraw(self) -> None:
        o3d = self.o3d
        if self._markers is not None:
            self.vis.remove_geometry(self._markers, reset_bounding_box=False)
        markers = o3d.geometry.TriangleMesh()
        for p in self.hints.points.values():
            ball = o3d.geometry.TriangleMesh.create_sphere(self.radius, 10)
            ball.translate(p)
            markers += ball
        markers.paint_uniform_color((0.1, 0.4, 1.0))
        markers.compute_vertex_normals()
        self._markers = markers
        self.vis.add_geometry(markers, reset_bounding_box=False)

    def click_pixel(self, x: float, y: float) -> bool:
        """A click at a window position: the next hint where the ray meets the surface."""
        origin, direction = view_ray(self.vis.get_view_control(), x, y)
        hit = self.picker.pick(origin, direction)
        if hit is None:
            return False
        self.say(self.hints.add(hit[1]))
        self._redraw()
        return True

    def project(self, points: np.ndarray) -> np.ndarray:
        """``(k, 3)`` mesh points -> ``(k, 2)`` window positions under the current camera."""
        return view_project(self.vis.get_view_control(), points)

    def undo(self) -> bool:
        self.say(self.hints.undo())
        self._redraw()
        return True

    def save(self) -> bool:
        """Write the hint file and close, once all five hints are placed."""
        try:
            self.written = self.hints.write(self.path)
        except ValueError as exc:
            self.say(str(exc))
            return False
        self.say(f"wrote {self.path}")
        self.vis.close()
        return True

    def quit(self) -> bool:
        self.vis.close()
        return True

    def step(self) -> bool:
        """Process events and draw one frame; False once the window is closing."""
        alive = self.vis.poll_events()
        self.vis.update_renderer()
        return bool(alive)

    def run(self) -> Path | None:
        """The event loop until the window closes; the hint file written, or None."""
        while self.step():
            time.sleep(1 / 120)
        self.vis.destroy_window()
        return self.written


def pick_hints(mesh_path: Path, hints_path: Path, *, texture: str | None = None) -> Path | None:
    """Open the hint window on the mesh; the hint file once written (None when quit)."""
    from autofdp.io.mesh import load_mesh

    return HintWindow(load_mesh(mesh_path, texture=texture), hints_path).run()
