"""The five hints clicked on the surface: ``autofdp review MESH --hints hints.json``.

When labelling failed (no face found) or was doubted, the review window asks for the two eye
centres, the nose tip and the two mouth corners, one click each, in :data:`HINT_NAMES`' order,
then writes the hint file (:func:`autofdp.io.hints.hints_json`) and the caller relabels with
it. :class:`HintPicker` holds what has been clicked (no GUI imports: tested without a display);
the window (:mod:`autofdp.review.hint_window`) only turns clicks into :meth:`HintPicker.add`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from autofdp.io.hints import HINT_NAMES, HintError, check_hint_layout, hints_json
from autofdp.io.output import write_atomic

#: What to click for each hint (the face's own left and right: its left is on your right).
PROMPTS = {
    "right_eye": "the centre of the face's RIGHT eye (on your left)",
    "left_eye": "the centre of the face's LEFT eye (on your right)",
    "nose_tip": "the tip of the nose (or snout)",
    "right_mouth_corner": "the face's RIGHT mouth corner (on your left)",
    "left_mouth_corner": "the face's LEFT mouth corner (on your right)",
}


#: Two hints closer than this share of the eyes' distance are one place (as
#: :func:`autofdp.io.hints.check_hint_layout` has it); before the second eye, only the same point.
SAME_PLACE = 0.05


class HintPicker:
    """The hints clicked so far, in order; undo; the hint file once all five are in.

    Attributes
    ----------
    points : dict of str to (3,) float
        The hints placed, mesh coordinates, in :data:`HINT_NAMES` order.
    """

    def __init__(self) -> None:
        self.points: dict[str, np.ndarray] = {}

    @property
    def next_name(self) -> str | None:
        """The hint the next click places; None when all five are placed."""
        return next((name for name in HINT_NAMES if name not in self.points), None)

    @property
    def done(self) -> bool:
        return self.next_name is None

    def prompt(self) -> str:
        """One line saying what to click next (or that the hints are complete)."""
        name = self.next_name
        if name is None:
            return "all five hints placed: s writes them and relabels, u undoes the last"
        k = list(HINT_NAMES).index(name) + 1
        return f"hint {k}/5: click {PROMPTS[name]} (u undoes, q quits)"

    def add(self, point: np.ndarray) -> str:
        """Place the next hint at the surface ``point (3,)``; returns the line to show.

        A click on a hint already placed (closer than :data:`SAME_PLACE` of the eyes' distance)
        is refused at once, so a later click cannot be asked to mend it. When the fifth is
        placed, the five are checked (:func:`check_hint_layout`): a layout that cannot be a
        face (the mouth level with the eyes) undoes the last click and says why, and that ``u``
        takes back the earlier ones.
        """
        name = self.next_name
        if name is None:
            return self.prompt()
        point = np.asarray(point, float).reshape(3)
        if self.points:
            placed = np.stack(list(self.points.values()))
            eyes = list(self.points.values())[:2]
            scale = float(np.linalg.norm(eyes[1] - eyes[0])) if len(eyes) == 2 else 0.0
            gap = np.linalg.norm(placed - point, axis=1)
            if gap.min() <= SAME_PLACE * scale:
                other = list(self.points)[int(np.argmin(gap))]
                return f"that is where {other} is; click {PROMPTS[name]}"
        self.points[name] = point
        if self.done:
            try:
                check_hint_layout(self.points, "the clicked hints")
            except HintError as exc:
                del self.points[name]
                return f"{exc}; click {PROMPTS[name]} again, or u to take back an earlier one"
        return self.prompt()

    def undo(self) -> str:
        """Take back the last hint; returns the line to show."""
        if self.points:
            self.points.pop(list(self.points)[-1])
        return self.prompt()

    def write(self, path: str | Path) -> Path:
        """Write the hint file (atomically) once all five are placed.

        Raises
        ------
        ValueError
            Fewer than five hints placed.
        """
        if not self.done:
            raise ValueError(f"{len(self.points)} of 5 hints placed; {self.prompt()}")
        return write_atomic(path, hints_json(self.points))
