"""Mouse navigation shared by the review windows: a click picks, a drag turns or pans.

open3d's legacy visualizer drops its own navigation once a mouse callback is registered, so the
windows register :class:`MouseNavigation`'s two handlers, which do what
``Visualizer::MouseMoveCallback`` does (left drag turns, middle or ctrl+left drag pans) and
report a press and release closer than :data:`CLICK_SLOP` as a click.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from autofdp.review.controller import CTRL, LEFT, MIDDLE, PRESS, RIGHT

#: A press and release closer than this (pixels) is a click, not a drag.
CLICK_SLOP = 4.0


class MouseNavigation:
    """Mouse state of one window and its two open3d callbacks.

    Parameters
    ----------
    click : callable
        ``click(x, y, mods)`` for a left click at window position ``(x, y)``.
    still_with : int
        Modifier bits under which a left or right drag does not turn the view (the review
        window's shift+click moves a point).
    """

    def __init__(self, click: Callable[[float, float, int], object], still_with: int = 0) -> None:
        self.click = click
        self.still_with = still_with
        self.down: int | None = None
        self.press = (0.0, 0.0)
        self.last = (0.0, 0.0)
        self.mods = 0

    def on_button(self, _vis, button: int, action: int, mods: int) -> bool:
        """open3d mouse-button callback."""
        if action == PRESS:
            self.down, self.press, self.mods = button, self.last, mods
            return False
        pressed, (px, py) = self.down, self.press
        self.down = None
        x, y = self.last
        if pressed == LEFT and np.hypot(x - px, y - py) < CLICK_SLOP:
            self.click(x, y, self.mods)
        return False

    def on_move(self, vis, x: float, y: float) -> bool:
        """open3d mouse-move callback."""
        lx, ly = self.last
        self.last = (x, y)
        if self.down is None:
            return False
        control = vis.get_view_control()
        if self.down == MIDDLE or (self.down == LEFT and self.mods & CTRL):
            control.translate(x - lx, y - ly, lx, ly)
        elif self.down in (LEFT, RIGHT) and not self.mods & self.still_with:
            control.rotate(x - lx, y - ly, lx, ly)
        return False
