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

import ctypes
import ctypes.util
import logging
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError
from autofdp.io.mesh import FaceMesh
from autofdp.resources import fap_table
from autofdp.review.model import ReviewModel

logger = logging.getLogger(__name__)

# GLFW constants (open3d does not export them)
SHIFT, CTRL = 0x1, 0x2
RELEASE, PRESS, REPEAT = 0, 1, 2
LEFT, RIGHT, MIDDLE = 0, 1, 2
KEY_EQUAL, KEY_MINUS, KEY_LBRACKET, KEY_RBRACKET, KEY_0 = 61, 45, 91, 93, 48
KEY_ESCAPE, KEY_KP_ADD, KEY_KP_SUBTRACT = 256, 334, 333

#: Marker radius in ES0: normal, low confidence (and the pick distance for a marker click).
MARKER_RADIUS, LOW_MARKER_RADIUS, SELECTED_MARKER_RADIUS = 0.035, 0.06, 0.07
#: Label text height, ES0.
LABEL_HEIGHT = 0.075
#: Radius keys multiply or divide by this.
RADIUS_STEP = 1.1
#: FAP preview step per key press: FAPU/1024 units, and AU (1e-5 rad) for rotations.
FAP_STEP, AU_STEP = 100.0, 5000.0
#: A press and release closer than this (pixels) is a click, not a drag.
CLICK_SLOP = 4.0

GREEN, AMBER, RED = (0.16, 0.67, 0.24), (0.92, 0.59, 0.08), (0.86, 0.16, 0.16)
SELECTED_COLOUR, LABEL_COLOUR = (0.15, 0.45, 1.0), (0.05, 0.05, 0.05)
BASE_COLOUR = (0.78, 0.74, 0.70)


def _say(message: str) -> None:
    """Talk to the user in the terminal (the window has no panel for text)."""
    print(message, flush=True)


@dataclass(frozen=True)
class Binding:
    """A keyboard shortcut.

    Attributes
    ----------
    keys : tuple of int
        GLFW key codes (letters are their upper-case ASCII code).
    mods : int
        Modifier bits that must be held (``SHIFT``, ``CTRL``).
    action : str
        :meth:`ReviewController.do` action name.
    label : str
        How the help shows the key.
    help : str
        What it does.
    """

    keys: tuple[int, ...]
    mods: int
    action: str
    label: str
    help: str


BINDINGS: tuple[Binding, ...] = (
    Binding((ord("N"),), 0, "next", "n", "select the next FDP"),
    Binding((ord("B"),), 0, "previous", "b", "select the previous FDP"),
    Binding((ord("M"),), 0, "next_problem", "m", "next missing or low-confidence FDP"),
    Binding((KEY_EQUAL, KEY_KP_ADD), 0, "radius_up", "+ / =", "grow the region radius 10%"),
    Binding((KEY_EQUAL,), SHIFT, "radius_up", "", ""),
    Binding((KEY_MINUS, KEY_KP_SUBTRACT), 0, "radius_down", "-", "shrink the region radius 10%"),
    Binding((ord("F"),), 0, "next_fap", "f / F", "next / previous FAP to preview"),
    Binding((ord("F"),), SHIFT, "previous_fap", "", ""),
    Binding((KEY_RBRACKET,), 0, "fap_up", "] / [", "FAP preview value up / down"),
    Binding((KEY_LBRACKET,), 0, "fap_down", "", ""),
    Binding((KEY_0,), 0, "fap_reset", "0", "FAP preview back to neutral"),
    Binding((ord("U"),), 0, "undo", "u / ctrl+z", "undo"),
    Binding((ord("Z"),), CTRL, "undo", "", ""),
    Binding((ord("R"),), 0, "redo", "r / ctrl+y", "redo"),
    Binding((ord("Y"),), CTRL, "redo", "", ""),
    Binding((ord("Z"),), CTRL | SHIFT, "redo", "", ""),
    Binding((ord("S"),), 0, "save", "s", "save the rig (atomic)"),
    Binding((ord("S"),), SHIFT, "save_as", "S", "save as (asks for a path in the terminal)"),
    Binding((ord("W"),), 0, "toggle_region", "w", "region colour map on / off (shows texture)"),
    Binding((ord("L"),), 0, "toggle_labels", "l", "FDP numbers on / off"),
    Binding((ord("V"),), 0, "reset_view", "v", "reset the view"),
    Binding((ord("P"),), 0, "list", "p", "print the FDP list with status"),
    Binding((ord("H"),), 0, "help", "h", "print this help"),
    Binding((ord("Q"), KEY_ESCAPE), 0, "quit", "q / Esc", "quit (asks first if unsaved)"),
)

MOUSE_HELP = (
    ("click a marker", "select that FDP"),
    ("shift+click", "move the selected FDP to that surface point (places a missing one)"),
    ("drag", "rotate;  ctrl+drag or middle-drag: pan;  wheel: zoom"),
)

#: Actions a held key repeats.
REPEATABLE = {"next", "previous", "next_problem", "radius_up", "radius_down", "fap_up",
              "fap_down"}


def help_text() -> str:
    """The shortcuts, one per line (``h`` prints it; the README lists the same)."""
    rows = [(b.label, b.help) for b in BINDINGS if b.label]
    rows += list(MOUSE_HELP)
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k.ljust(width)}  {v}" for k, v in rows)


def confidence_colour(confidence: float) -> tuple[float, float, float]:
    """Marker RGB in [0, 1]: green >= 0.7, amber >= 0.4, red below (as the overview picture)."""
    return GREEN if confidence >= 0.7 else AMBER if confidence >= 0.4 else RED


def heat_colours(weights: np.ndarray) -> np.ndarray:
    """``(n,) float`` weights in [0, 1] -> ``(n, 3) float64`` RGB, blue -> cyan -> yellow -> red."""
    stops = np.array([[0.1, 0.2, 0.9], [0.0, 0.8, 0.9], [1.0, 0.9, 0.1], [0.9, 0.1, 0.05]])
    t = np.clip(np.asarray(weights, dtype=np.float64), 0.0, 1.0) * (len(stops) - 1)
    k = np.minimum(t.astype(int), len(stops) - 2)
    f = (t - k)[:, None]
    return stops[k] * (1 - f) + stops[k + 1] * f


# ----------------------------------------------------------------------------------------------
# controller: keys and clicks -> model calls (no GUI imports)


class ReviewController:
    """What each key and click does, as calls of a :class:`ReviewModel`.

    Parameters
    ----------
    model : ReviewModel
    say : callable
        ``(message) -> None`` to tell the user something.
    ask : callable, optional
        ``(prompt) -> str`` for save-as; default the terminal when stdin is one, else refuse.

    Attributes
    ----------
    fap_index : int
        Which of the selected FDP's previewable FAPs the preview keys drive.
    fap_value : float
        Current preview value (0 = neutral).
    show_region, show_labels : bool
        Display toggles.
    close_warned : bool
        ``q`` was pressed once with unsaved edits.
    """

    def __init__(self, model: ReviewModel, *, say: Callable[[str], None] = _say,
                 ask: Callable[[str], str] | None = None) -> None:
        self.model = model
        self.say = say
        self.ask = ask or _terminal_ask
        self.fap_index = 0
        self.fap_value = 0.0
        self.show_region = True
        self.show_labels = True
        self.close_warned = False
        self.quit_confirmed = False

    # -- the action table ---------------------------------------------------------------------

    def do(self, action: str) -> bool:
        """Run a named action (the key bindings' names); return whether the view must change.

        Errors the user can fix (no selection, a missing FDP has no radius...) are said, not
        raised.
        """
        handler = getattr(self, f"_act_{action}", None)
        if handler is None:
            raise KeyError(f"unknown review action {action!r}")
        try:
            return bool(handler())
        except ValueError as exc:
            self.say(str(exc))
            return False

    def click(self, point: np.ndarray, corners: np.ndarray, *, move: bool) -> bool:
        """A click on the surface: select the nearest marker, or (``move``) move the FDP here.

        Parameters
        ----------
        point : (3,) float
            Surface point hit, mesh coordinates.
        corners : (3,) int
            File-order vertices of the triangle hit (the FDP goes to the nearest).
        move : bool
            shift+click: move (or place) the selected FDP.
        """
        model = self.model
        if move:
            try:
                vertex = model.nearest_vertex(point, corners)
                changed = model.move_to_vertex(vertex, point)
            except ValueError as exc:
                self.say(str(exc))
                return False
            if changed:
                self.close_warned = False
                self.say(f"{model.history[-1]}")
            return changed
        es0 = float(model.rig["fapu"]["ES0"])
        fdp = model.nearest_fdp(point, max_distance=2.5 * LOW_MARKER_RADIUS * es0)
        if fdp is None or fdp == model.selected:
            return False
        self._select(fdp)
        return True

    # -- what the window draws ----------------------------------------------------------------

    def previewable_faps(self) -> list[int]:
        """The selected FDP's FAPs that the rig can preview."""
        return [f for f in self.model.faps_for() if self.model.previewable(f)]

    def current_fap(self) -> int | None:
        """The FAP the preview keys drive, or None."""
        faps = self.previewable_faps()
        return faps[self.fap_index % len(faps)] if faps else None

    def shape(self) -> np.ndarray:
        """``(n, 3) float64`` file-order vertices to draw (the FAP preview, or neutral)."""
        fap = self.current_fap()
        if fap is None or self.fap_value == 0:
            return self.model.vertices
        return self.model.preview(fap, self.fap_value)

    def title(self) -> str:
        """Window title: ``*`` for unsaved edits, the file, the selection and the preview."""
        model = self.model
        name = model.path.name if model.path else "rig"
        parts = [f"{'* ' if model.dirty else ''}autofdp review: {name}"]
        if model.selected:
            fdp = model.selected
            text = f"{fdp} {model.status(fdp)}"
            conf = model.confidence(fdp)
            if conf is not None:
                text += f" conf {conf:.2f}"
            radius = model.radius(fdp)
            if radius is not None:
                text += f" r {radius:.3g}"
            parts.append(text)
            fap = self.current_fap()
            if fap is not None:
                parts.append(f"FAP {fap} {fap_table()[fap]['name']} = {self.fap_value:g}")
        return " | ".join(parts)

    def fdp_list(self) -> str:
        """Every FDP with status and confidence, one per line (the list panel, ``p``)."""
        model = self.model
        lines = []
        for fdp in model.fdp_ids:
            status = model.status(fdp)
            conf = model.confidence(fdp)
            flag = "  LOW" if model.low_confidence(fdp) else ""
            mark = ">" if fdp == model.selected else " "
            conf_text = f"{conf:.2f}" if conf is not None else "  - "
            note = model.note(fdp)
            lines.append(f"{mark} {fdp:<6} {status:<8} {conf_text}{flag}"
                         f"{'  (' + note + ')' if note else ''}")
        counts = {s: sum(model.status(i) == s for i in model.fdp_ids)
                  for s in ("auto", "manual", "missing")}
        lines.append(f"  {counts['auto']} auto, {counts['manual']} manual, "
                     f"{counts['missing']} missing, {len(model.problems())} to check (m)")
        return "\n".join(lines)

    def request_close(self) -> bool:
        """``q``: True when the window may close; the first ``q`` with unsaved edits refuses."""
        if not self.model.dirty or self.close_warned:
            self.quit_confirmed = True
            return True
        self.close_warned = True
        self.say(f"{len(self.model.history)} unsaved edit(s): press s to save, or q again to "
                 "discard them and quit")
        return False

    # -- actions ------------------------------------------------------------------------------

    def _select(self, fdp: str | None) -> None:
        self.model.select(fdp)
        self.fap_index, self.fap_value = 0, 0.0
        if fdp is not None:
            self.say(self._describe(fdp))

    def _describe(self, fdp: str) -> str:
        model = self.model
        text = f"{fdp}: {model.status(fdp)}"
        conf = model.confidence(fdp)
        if conf is not None:
            text += f", confidence {conf:.2f}"
        if model.note(fdp):
            text += f" ({model.note(fdp)})"
        faps = model.faps_for(fdp)
        if faps:
            text += f"; FAPs {' '.join(map(str, faps))}"
        if model.status(fdp) == "missing":
            text += "; shift+click the surface to place it"
        return text

    def _cycle(self, step: int, problems_only: bool = False) -> bool:
        before = self.model.selected
        fdp = self.model.select_next(step, problems_only=problems_only)
        if fdp is None:
            self.say("nothing to check: no missing or low-confidence FDPs")
            return False
        self.model.selected = before
        self._select(fdp)
        return True

    def _act_next(self) -> bool:
        return self._cycle(+1)

    def _act_previous(self) -> bool:
        return self._cycle(-1)

    def _act_next_problem(self) -> bool:
        return self._cycle(+1, problems_only=True)

    def _radius(self, factor: float) -> bool:
        changed = self.model.scale_radius(factor)
        if changed:
            self.close_warned = False
        return changed

    def _act_radius_up(self) -> bool:
        return self._radius(RADIUS_STEP)

    def _act_radius_down(self) -> bool:
        return self._radius(1.0 / RADIUS_STEP)

    def _fap_cycle(self, step: int) -> bool:
        faps = self.previewable_faps()
        if not faps:
            self.say("the selected FDP drives no FAP this rig can preview")
            return False
        self.fap_index = (self.fap_index + step) % len(faps)
        self.fap_value = 0.0
        fap = faps[self.fap_index]
        self.say(f"FAP {fap} {fap_table()[fap]['name']} ({fap_table()[fap]['unit']}): ] and [")
        return True

    def _act_next_fap(self) -> bool:
        return self._fap_cycle(+1)

    def _act_previous_fap(self) -> bool:
        return self._fap_cycle(-1)

    def _fap_step(self, sign: float) -> bool:
        fap = self.current_fap()
        if fap is None:
            self.say("the selected FDP drives no FAP this rig can preview")
            return False
        step = AU_STEP if fap_table()[fap]["unit"] == "AU" else FAP_STEP
        self.fap_value += sign * step
        return True

    def _act_fap_up(self) -> bool:
        return self._fap_step(+1.0)

    def _act_fap_down(self) -> bool:
        return self._fap_step(-1.0)

    def _act_fap_reset(self) -> bool:
        self.fap_value = 0.0
        return True

    def _act_undo(self) -> bool:
        command = self.model.undo()
        self.say(f"undo: {command.label}" if command else "nothing to undo")
        return command is not None

    def _act_redo(self) -> bool:
        command = self.model.redo()
        self.say(f"redo: {command.label}" if command else "nothing to redo")
        return command is not None

    def _act_save(self, path: Path | None = None) -> bool:
        try:
            written = self.model.save(path)
        except AutofdpError as exc:
            self.say(f"not saved: {exc}")
            return False
        self.close_warned = False
        self.say(f"saved {written}")
        return True

    def _act_save_as(self) -> bool:
        answer = self.ask("save the rig as (empty: cancel): ").strip()
        if not answer:
            self.say("save as: cancelled")
            return False
        return self._act_save(Path(answer).expanduser())

    def _act_toggle_region(self) -> bool:
        self.show_region = not self.show_region
        return True

    def _act_toggle_labels(self) -> bool:
        self.show_labels = not self.show_labels
        return True

    def _act_list(self) -> bool:
        self.say(self.fdp_list())
        return False

    def _act_help(self) -> bool:
        self.say("autofdp review shortcuts:\n" + help_text())
        return False

    def _act_quit(self) -> bool:
        return self.request_close()

    def _act_reset_view(self) -> bool:
        return True  # the window resets the camera


def _terminal_ask(prompt: str) -> str:
    """Read an answer from the terminal; '' when there is none (no tty: never block)."""
    if not sys.stdin or not sys.stdin.isatty():
        _say("no terminal to ask in; use s to save")
        return ""
    try:
        return input(prompt)
    except EOFError:
        return ""


# ----------------------------------------------------------------------------------------------
# picking (numpy; the ray cast uses open3d's tensor RaycastingScene, not a GUI)


def pixel_ray(intrinsic: np.ndarray, extrinsic: np.ndarray, x: float, y: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """The viewing ray through a window position.

    Parameters
    ----------
    intrinsic : (3, 3) float
        open3d pinhole matrix (pixel centres at integer coordinates).
    extrinsic : (4, 4) float
        World-to-camera (open3d: camera looks along +Z, y down).
    x, y : float
        Cursor position, pixels from the window's top-left corner (GLFW: a pixel spans
        ``[i, i+1)``, so its centre is ``i + 0.5``).

    Returns
    -------
    origin : (3,) float64
        Camera centre, world coordinates.
    direction : (3,) float64
        Unit ray direction, world coordinates.
    """
    rot, t = extrinsic[:3, :3], extrinsic[:3, 3]
    d_cam = np.linalg.solve(intrinsic, np.array([x - 0.5, y - 0.5, 1.0]))
    direction = rot.T @ d_cam
    return -rot.T @ t, direction / np.linalg.norm(direction)


def project_points(intrinsic: np.ndarray, extrinsic: np.ndarray, points: np.ndarray
                   ) -> np.ndarray:
    """``(k, 3)`` world points -> ``(k, 2)`` cursor positions (inverse of :func:`pixel_ray`)."""
    cam = np.asarray(points, float) @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    uv = cam @ intrinsic.T
    return uv[:, :2] / uv[:, 2:3] + 0.5


class SurfacePicker:
    """Cast one ray into the neutral mesh: which triangle, where.

    Parameters
    ----------
    vertices : (n, 3) float
        File-order vertices.
    faces : (m, 3) int
        Triangles.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.faces = np.asarray(faces, dtype=np.int64)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                                 o3d.core.Tensor(self.faces.astype(np.uint32)))

    def pick(self, origin: np.ndarray, direction: np.ndarray
             ) -> tuple[int, np.ndarray] | None:
        """First hit of the ray: ``(face id, (3,) surface point)``, or None for a miss."""
        ray = np.concatenate([origin, direction]).astype(np.float32)[None]
        hit = self.scene.cast_rays(self._o3d.core.Tensor(ray))
        t = float(hit["t_hit"].numpy()[0])
        if not np.isfinite(t):
            return None
        return int(hit["primitive_ids"].numpy()[0]), origin + t * direction


# ----------------------------------------------------------------------------------------------
# window title through Xlib (open3d cannot retitle its window)


class WindowTitle:
    """Set (and read) the title of our X11 window by ctypes Xlib; falls back to the terminal.

    Parameters
    ----------
    initial : str
        The unique title the window was created with (how it is found).
    say : callable
        Where titles go when there is no X11.
    """

    def __init__(self, initial: str, say: Callable[[str], None] = _say) -> None:
        self.initial = initial
        self.say = say
        self.window: int | None = None
        self.current = initial
        self._x11 = None
        self._display = None
        name = ctypes.util.find_library("X11")
        if name and os.environ.get("DISPLAY"):
            try:
                self._x11 = ctypes.cdll.LoadLibrary(name)
                self._setup()
            except (OSError, AttributeError) as exc:
                logger.debug("no Xlib for the window title: %s", exc)
                self._x11 = None

    def _setup(self) -> None:
        x11 = self._x11
        x11.XOpenDisplay.restype = ctypes.c_void_p
        x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
        x11.XDefaultRootWindow.restype = ctypes.c_ulong
        x11.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
        x11.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                                   ctypes.POINTER(ctypes.c_ulong),
                                   ctypes.POINTER(ctypes.POINTER(ctypes.c_ulong)),
                                   ctypes.POINTER(ctypes.c_uint)]
        x11.XFetchName.argtypes = [ctypes.c_void_p, ctypes.c_ulong,
                                   ctypes.POINTER(ctypes.c_char_p)]
        x11.XStoreName.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_char_p]
        x11.XInternAtom.restype = ctypes.c_ulong
        x11.XInternAtom.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
        x11.XChangeProperty.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong,
                                        ctypes.c_ulong, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_char_p, ctypes.c_int]
        x11.XFlush.argtypes = [ctypes.c_void_p]
        x11.XFree.argtypes = [ctypes.c_void_p]
        self._display = x11.XOpenDisplay(None)
        if not self._display:
            self._x11 = None

    def _name_of(self, window: int) -> str | None:
        name = ctypes.c_char_p()
        if self._x11.XFetchName(self._display, window, ctypes.byref(name)) and name.value:
            text = name.value.decode("utf-8", "replace")
            return text
        return None

    def _find(self, window: int, title: str, depth: int = 0) -> int | None:
        if self._name_of(window) == title:
            return window
        if depth > 4:
            return None
        root, parent = ctypes.c_ulong(), ctypes.c_ulong()
        children = ctypes.POINTER(ctypes.c_ulong)()
        count = ctypes.c_uint()
        if not self._x11.XQueryTree(self._display, window, ctypes.byref(root),
                                    ctypes.byref(parent), ctypes.byref(children),
                                    ctypes.byref(count)):
            return None
        ids = [children[i] for i in range(count.value)]
        if children:
            self._x11.XFree(children)
        for child in ids:
            found = self._find(child, title, depth + 1)
            if found is not None:
                return found
        return None

    def set(self, title: str) -> None:
        """Retitle the window (or print the title when there is no X11 window to retitle)."""
        if title == self.current:
            return
        self.current = title
        if self._x11 is not None and self.window is None:
            root = self._x11.XDefaultRootWindow(self._display)
            self.window = self._find(root, self.initial)
        if self._x11 is None or self.window is None:
            self.say(title)
            return
        raw = title.encode("utf-8")
        self._x11.XStoreName(self._display, self.window, raw)
        utf8 = self._x11.XInternAtom(self._display, b"UTF8_STRING", 0)
        net_name = self._x11.XInternAtom(self._display, b"_NET_WM_NAME", 0)
        self._x11.XChangeProperty(self._display, self.window, net_name, utf8, 8, 0, raw, len(raw))
        self._x11.XFlush(self._display)

    def get(self) -> str | None:
        """The window's WM_NAME as the X server has it (None without X11)."""
        if self._x11 is None or self.window is None:
            return None
        return self._name_of(self.window)


# ----------------------------------------------------------------------------------------------
# the window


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
                 height: int = 960, say: Callable[[str], None] = _say) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.mesh = mesh
        self.model = model
        self.say = say
        self.controller = ReviewController(model, say=say)
        self.es0 = float(model.rig["fapu"]["ES0"])
        self.picker = SurfacePicker(model.vertices, model.faces)
        self._normals_faces = mesh.faces
        _check_display()
        self._initial_title = f"autofdp review [{os.getpid()}]"
        self.vis = o3d.visualization.VisualizerWithKeyCallback()
        if not self.vis.create_window(self._initial_title, width, height):
            raise AutofdpError("cannot open the review window: no display (set DISPLAY, or run "
                               "under xvfb-run)")
        self.title = WindowTitle(self._initial_title, say=lambda _t: None)
        self._mouse = {"down": None, "press": (0.0, 0.0), "last": (0.0, 0.0), "mods": 0}
        self._build_geometry()
        self._register()
        self.refresh()
        self.vis.reset_view_point(True)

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
        self.vis.register_mouse_button_callback(self._on_mouse_button)
        self.vis.register_mouse_move_callback(self._on_mouse_move)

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
            self.vis.reset_view_point(True)
        if action == "quit" and changed:
            self.vis.close()
            return True
        if changed or action in ("save", "save_as", "undo", "redo"):
            self.refresh()
        return changed

    def click_pixel(self, x: float, y: float, mods: int = 0) -> bool:
        """A click at a window position (what the mouse callback calls on a click)."""
        params = self.vis.get_view_control().convert_to_pinhole_camera_parameters()
        origin, direction = pixel_ray(np.asarray(params.intrinsic.intrinsic_matrix),
                                      np.asarray(params.extrinsic), x, y)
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
        params = self.vis.get_view_control().convert_to_pinhole_camera_parameters()
        return project_points(np.asarray(params.intrinsic.intrinsic_matrix),
                              np.asarray(params.extrinsic), points)

    def _on_mouse_button(self, _vis, button: int, action: int, mods: int) -> bool:
        mouse = self._mouse
        if action == PRESS:
            mouse.update(down=button, press=mouse["last"], mods=mods)
            return False
        pressed, (px, py) = mouse["down"], mouse["press"]
        mouse["down"] = None
        x, y = mouse["last"]
        if pressed == LEFT and np.hypot(x - px, y - py) < CLICK_SLOP:
            self.click_pixel(x, y, mouse["mods"])
        return False

    def _on_mouse_move(self, _vis, x: float, y: float) -> bool:
        mouse = self._mouse
        lx, ly = mouse["last"]
        mouse["last"] = (x, y)
        if mouse["down"] is None:
            return False
        control = self.vis.get_view_control()
        # as open3d's own Visualizer::MouseMoveCallback, which registering a callback replaces
        if mouse["down"] == MIDDLE or (mouse["down"] == LEFT and mouse["mods"] & CTRL):
            control.translate(x - lx, y - ly, lx, ly)
        elif mouse["down"] in (LEFT, RIGHT) and not mouse["mods"] & SHIFT:
            control.rotate(x - lx, y - ly, lx, ly)
        return False

    # -- loop ---------------------------------------------------------------------------------

    def step(self) -> bool:
        """Process events and draw one frame; False once the window is closing."""
        alive = self.vis.poll_events()
        self.vis.update_renderer()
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
            answer = _terminal_ask(f"the window closed with {edits} unsaved edit(s); save them "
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


def _check_display() -> None:
    """Refuse to start without a display: open3d would silently fall back to an invisible
    offscreen (EGL) context and the review loop would wait for a window nobody sees.

    Raises
    ------
    AutofdpError
        On Linux, with neither a Wayland nor a reachable X display.
    """
    if not sys.platform.startswith("linux") or os.environ.get("WAYLAND_DISPLAY"):
        return
    display = os.environ.get("DISPLAY")
    if not display:
        raise AutofdpError("cannot open the review window: no display (DISPLAY is not set; run "
                           "it on a desktop, with ssh -X, or under xvfb-run)")
    name = ctypes.util.find_library("X11")
    if not name:
        return  # cannot check; GLFW will say
    x11 = ctypes.cdll.LoadLibrary(name)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(None)
    if not handle:
        raise AutofdpError(f"cannot open the review window: X display {display} cannot be "
                           "reached (is the X server running? check DISPLAY)")
    x11.XCloseDisplay(handle)


def open_review(mesh_path: Path, rig_path: Path, *, texture: str | None = None,
                width: int = 1280, height: int = 960,
                say: Callable[[str], None] = _say) -> ReviewWindow:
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
    _say(f"autofdp review: {len(window.model.rig['fdp'])} FDPs, "
         f"{len(window.model.rig.get('missing', {}))} missing, "
         f"{len(window.model.problems())} to check (m cycles through them); h for help")
    controller.do("list")
    window.run()
    return 0
