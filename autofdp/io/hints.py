"""Five-click hints: the eye centres, the nose tip and the mouth corners of a face, from a file.

A hint file (``autofdp label MESH --hint hints.json``) is a JSON object with five points in the
mesh's file coordinates (the units and axes of the file, as any viewer shows them)::

    {"right_eye": [x, y, z], "left_eye": [x, y, z], "nose_tip": [x, y, z],
     "right_mouth_corner": [x, y, z], "left_mouth_corner": [x, y, z]}

Left and right are the face's own (MPEG-4's: the face's left eye is on the viewer's right when
it looks at you). The MPEG-4 ids 3.6, 3.5, 9.3, 8.4 and 8.3 are accepted as keys too. Anything
else about the file is one clear line (:class:`HintError`, exit status 2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError

#: The five hints, in order, with the FDP each one is.
HINT_NAMES = {"right_eye": "3.6", "left_eye": "3.5", "nose_tip": "9.3",
              "right_mouth_corner": "8.4", "left_mouth_corner": "8.3"}


class HintError(AutofdpError):
    """A hint file that cannot be used: missing, not JSON, a point missing or not a point."""


def parse_hints(data: object, where: str = "hints") -> dict[str, np.ndarray]:
    """The five hint points of a hint file's content: ``{name: (3,) float}``, file coordinates.

    Raises
    ------
    HintError
        Naming what is wrong and what the file must hold.
    """
    expected = ", ".join(HINT_NAMES)
    if not isinstance(data, dict):
        raise HintError(f"{where}: must be a JSON object with the points {expected}")
    by_fdp = {fdp: name for name, fdp in HINT_NAMES.items()}
    points: dict[str, np.ndarray] = {}
    for key, value in data.items():
        name = by_fdp.get(key, key)
        if name not in HINT_NAMES:
            raise HintError(f"{where}: unknown key {key!r}; the points are {expected}")
        if name in points:
            raise HintError(f"{where}: {name} is given twice (as its name and as "
                            f"{HINT_NAMES[name]})")
        if not (isinstance(value, list) and len(value) == 3
                and all(type(c) in (int, float) and math.isfinite(c) for c in value)):
            raise HintError(f"{where}: {key} must be [x, y, z], three finite numbers, got "
                            f"{json.dumps(value)[:60]}")
        points[name] = np.asarray(value, float)
    absent = [name for name in HINT_NAMES if name not in points]
    if absent:
        raise HintError(f"{where}: {', '.join(absent)} missing; a hint file has the five points "
                        f"{expected}")
    check_hint_layout(points, where)
    return {name: points[name] for name in HINT_NAMES}


def check_hint_layout(points: dict[str, np.ndarray], where: str = "hints") -> None:
    """Refuse five points that cannot be a face: coincident, or the eyes and mouth in a line.

    Raises
    ------
    HintError
    """
    p = np.stack([points[name] for name in HINT_NAMES])
    eyes = float(np.linalg.norm(p[1] - p[0]))
    if eyes <= 0:
        raise HintError(f"{where}: the two eyes are the same point")
    names = list(HINT_NAMES)
    gap = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(gap, np.inf)
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    if gap[i, j] < 0.05 * eyes:
        raise HintError(f"{where}: {names[i]} and {names[j]} are the same point (closer than "
                        "5 % of the eyes' distance); click five different places")
    mouth = 0.5 * (p[3] + p[4])
    x = (p[1] - p[0]) / eyes
    down = mouth - 0.5 * (p[0] + p[1])
    if np.linalg.norm(down - (down @ x) * x) < 0.2 * eyes:
        raise HintError(f"{where}: the mouth is in line with the eyes; the mouth corners must "
                        "be below the eyes")


def read_hints(path: str | Path) -> dict[str, np.ndarray]:
    """Read and check a hint file (:func:`parse_hints`).

    Raises
    ------
    HintError
        When the file is missing, unreadable, not JSON, or its content is not five points.
    """
    path = Path(path)
    if not path.is_file():
        raise HintError(f"{path}: no such hint file" if not path.exists()
                        else f"{path}: is not a file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise HintError(f"{path}: cannot be read ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise HintError(f"{path}: not JSON ({exc.msg} at line {exc.lineno}); a hint file is "
                        '{"right_eye": [x, y, z], ...}') from None
    return parse_hints(data, str(path))


def hints_json(points: dict[str, np.ndarray]) -> str:
    """A hint file's text for five points ``{name: (3,)}`` (what ``autofdp review`` writes)."""
    return json.dumps({name: [round(float(c), 7) for c in points[name]]
                       for name in HINT_NAMES}, indent=1) + "\n"
