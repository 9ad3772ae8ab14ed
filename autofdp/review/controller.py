"""What each key and click of ``autofdp review`` does: the bindings and the controller.

No GUI imports: :class:`ReviewController` turns named actions and surface clicks into calls of
:class:`autofdp.review.model.ReviewModel`, so every key is tested without a display; the
window (:mod:`autofdp.review.window`) only maps GLFW events to these names.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError
from autofdp.resources import fap_table
from autofdp.review.model import ReviewModel
from autofdp.review.view import LOW_MARKER_RADIUS

# GLFW constants (open3d does not export them)
SHIFT, CTRL = 0x1, 0x2
RELEASE, PRESS, REPEAT = 0, 1, 2
LEFT, RIGHT, MIDDLE = 0, 1, 2
KEY_EQUAL, KEY_MINUS, KEY_LBRACKET, KEY_RBRACKET, KEY_0 = 61, 45, 91, 93, 48
KEY_ESCAPE, KEY_KP_ADD, KEY_KP_SUBTRACT = 256, 334, 333

#: Radius keys multiply or divide by this.
RADIUS_STEP = 1.1
#: FAP preview step per key press: FAPU/1024 units, and AU (1e-5 rad) for rotations.
FAP_STEP, AU_STEP = 100.0, 5000.0


def terminal_say(message: str) -> None:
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
    Binding((ord("V"),), 0, "reset_view", "v", "reset the view (framed on the face)"),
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

    def __init__(self, model: ReviewModel, *, say: Callable[[str], None] = terminal_say,
                 ask: Callable[[str], str] | None = None) -> None:
        self.model = model
        self.say = say
        self.ask = ask or terminal_ask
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
        return True  # the window goes back to the opening view, framed on the face


def terminal_ask(prompt: str) -> str:
    """Read an answer from the terminal; '' when there is none (no tty: never block)."""
    if not sys.stdin or not sys.stdin.isatty():
        terminal_say("no terminal to ask in; use s to save")
        return ""
    try:
        return input(prompt)
    except EOFError:
        return ""
