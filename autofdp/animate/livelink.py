"""Live Link Face CSV takes (Epic's iPhone app: ARKit weights per frame) in and out.

The file, as the app exports it::

    Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,...,TongueOut,HeadYaw,HeadPitch,
        HeadRoll,LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll
    00:12:34:07.136,61,0.0312,...

- ``Timecode`` is ``HH:MM:SS:FF.mmm``: frame ``FF`` of the second at the timecode's rate, plus a
  sub-frame ``.mmm`` in thousandths of a frame. The rate is not written anywhere: it is the
  smallest common timecode rate (:data:`TIMECODE_RATES`) above every ``FF`` of the take (a take
  that stays within one second, where ``FF`` never wraps, is taken at Live Link Face's default,
  60, with a warning). The take's frame rate is then one frame per median step between rows.
- ``BlendShapeCount`` is 61 (52 ARKit shapes + 9 angles).
- The 52 ARKit weights in [0, 1], named as ARKit's with the first letter capitalised, in the
  app's own order (:data:`LIVE_LINK_COLUMNS`: JawRight before JawLeft, MouthRight before
  MouthLeft; unlike Apple's documentation's order).
- Head and eye angles, in **radians**, and **mirrored against the weights**: the LeftEye*
  columns belong to the eye of the EyeLook*Right weights (and RightEye* to *Left), and yaw and
  roll turn the other way than the face frame of the weights (x = the face's own left as the
  weights name it, y up, z out of the face; yaw about y, pitch about x, roll about z,
  right-handed, MPEG-4's frame too): a look toward the weights' Left has a negative yaw, a look
  down a positive pitch (:data:`ANGLE_COLUMNS`). So HeadYaw/HeadPitch/HeadRoll -> FAPs 49/48/50
  as ``-yaw, pitch, -roll``; LeftEyeYaw/LeftEyePitch -> FAPs 24/26 (the r_ eyeball) as ``-yaw,
  pitch`` and RightEye* -> 23/25, in AU (1e-5 rad). MPEG-4 has no eyeball roll: those two columns
  are dropped (a warning when they are not zero).

  Where this comes from (the app's own code and a statement of its units are not public):

  * **Real Live Link Face takes** (``alexdjulin/LiveLinkFace-CSV-Retarget-For-Motionbuilder``
    ``anim/alex_rom_3.csv``, ``anim/S07-001.csv``, ``csv/facial.csv``; ``DaVinkie/thesis-master``
    ``notebooks/arkit/livelink_data/.../MySlate_23_Vislabs_iPhone_raw.csv``). In every one an
    eye angle is about 0.6 x its eyeLook weight: LeftEyeYaw -0.124 with EyeLookInRight 0.21
    and RightEyeYaw -0.060 with EyeLookOutLeft 0.10 (S07), -0.061 with EyeLookInRight 0.10
    (MySlate_23), -0.615 / -0.577 with EyeLookInRight 1.05 / EyeLookOutLeft 0.99 (an extreme
    look in facial.csv); pitch +0.17 with EyeLookDown 0.28 and -0.17 with EyeLookUp 0.38. The
    pairing (LeftEye* with the *Right weights) is the only one with one ratio in all takes; a
    look toward the weights' Left (EyeLookOutLeft + EyeLookInRight) has negative yaws; a look
    down positive pitches. 0.6 per unit weight is 34 degrees if radians -- an extreme sideways
    look at 0.6, the eye's real range -- but 108 degrees if the unit were half-turns.
  * **Epic's ARKit face support for Unreal** (``AppleARKitFaceMeshConversion.h``,
    ``ToBlendShapeMap``: the 61-value map whose count is the CSV's BlendShapeCount) swaps the
    Left/Right *weights* but not the eye *transforms* when the face is not mirrored (the
    default), and negates yaw and roll then: the mirror seen in the takes. It writes angles as
    ``FRotator degrees / 180`` ("Map the -180..180 range to -1..1"), which conflicts with the
    takes' magnitudes; the takes are what the app writes, so autofdp reads radians (a head or
    eye angle beyond a full turn is refused as a unit error).
  * Which physical side the weights name is not settled by either source (Epic's code says
    Apple's names are mirrored and it mirrors them back); autofdp takes the weights' names as
    the face's own side, as ``arkit.csv`` does, and reads the angles consistently with them.

Gaze. Live Link Face sends the gaze twice, as the eyeLook* weights and as the eye angles; when the
eye angles are not all zero they drive the eyeballs (they are measured angles) and the eyeLook*
weights keep only their eyelid part; otherwise the eyeLook* weights give the eyeballs too, through
``arkit.csv``. Written back, the eyeLook* weights are fitted from FAPs 23-26 like any other shape
and the eye angles are FAPs 23-26.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.animate.arkit import ARKIT_NAMES, EYE_FAPS, arkit_matrix, faps_to_weights
from autofdp.animate.fapstream import N_COLUMNS, FapStream
from autofdp.errors import AutofdpError
from autofdp.io.output import write_atomic

logger = logging.getLogger(__name__)

#: The angle columns after the 52 weights, the FAP each drives (None: MPEG-4 has none) and the
#: sign from the column's value to the FAP's: the angles are the mirror image of the weights
#: (module docstring), so the LeftEye* columns drive the r_ eyeball and yaw and roll flip.
ANGLE_COLUMNS = (
    ("HeadYaw", 49, -1), ("HeadPitch", 48, 1), ("HeadRoll", 50, -1),
    ("LeftEyeYaw", 24, -1), ("LeftEyePitch", 26, 1), ("LeftEyeRoll", None, 0),
    ("RightEyeYaw", 23, -1), ("RightEyePitch", 25, 1), ("RightEyeRoll", None, 0),
)
#: Live Link Face's blend-shape columns, in the app's order (its CSV export and its network
#: packet use this one; it differs from Apple's documentation in JawRight/JawLeft and
#: MouthRight/MouthLeft).
_APP_ORDER = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawRight", "jawLeft", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker",
    "mouthRight", "mouthLeft", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft",
    "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft",
    "mouthStretchRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper", "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft",
    "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft",
    "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff",
    "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
)
#: The whole header Live Link Face writes.
LIVE_LINK_COLUMNS = (("Timecode", "BlendShapeCount")
                     + tuple(n[0].upper() + n[1:] for n in _APP_ORDER)
                     + tuple(name for name, _, _ in ANGLE_COLUMNS))
#: Common timecode rates (frames per second of the FF field), smallest first.
TIMECODE_RATES = (24, 25, 30, 48, 50, 60, 100, 120)
#: Live Link Face's default capture rate, assumed for a take within one second.
DEFAULT_RATE = 60
_TIMECODE = re.compile(r"^\s*(\d+):(\d{1,2}):(\d{1,2})[:;](\d{1,3})(?:\.(\d+))?\s*$")
#: One radian in AU.
AU_PER_RADIAN = 1e5


class LiveLinkError(AutofdpError):
    """A malformed Live Link Face CSV; the message carries ``file:line``."""


@dataclass
class Take:
    """A Live Link Face take.

    Attributes
    ----------
    times : (f,) float64
        Seconds from the first row.
    fps : float
        Frames per second (one frame per median step between rows).
    timecode_rate : int
        The rate of the ``FF`` field.
    start : str
        The first row's timecode, as written.
    weights : (f, 52) float64
        ARKit weights in :data:`autofdp.animate.arkit.ARKIT_NAMES` order (Apple's).
    angles : (f, 9) float64
        Radians, in :data:`ANGLE_COLUMNS` order.
    """

    times: np.ndarray
    fps: float
    timecode_rate: int
    start: str
    weights: np.ndarray
    angles: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(len(self.times))


def is_live_link(path: str | os.PathLike[str]) -> bool:
    """True when the file's first line is a Live Link Face header (``Timecode,BlendShapeCount``).

    Only the first 4 KiB are read; a missing or unreadable file is False (the reader says why).
    """
    try:
        with open(path, "rb") as handle:
            head = handle.read(4096)
    except OSError:
        return False
    first = head.decode("utf-8", "replace").lstrip("\ufeff").splitlines()[:1]
    cells = [c.strip().lower() for c in first[0].split(",")] if first else []
    return cells[:2] == ["timecode", "blendshapecount"]


def read_live_link(path: str | os.PathLike[str]) -> Take:
    """Read a Live Link Face CSV.

    Columns are found by name (any order, names compared without case); every one of
    :data:`LIVE_LINK_COLUMNS` but ``BlendShapeCount`` must be there.

    Raises
    ------
    LiveLinkError
        ``file:line: what; expected ...`` for a missing file or column, a bad timecode or
        number, a weight outside [-0.01, 1.01] (ARKit's range, with its float noise), a row of
        the wrong length, or no rows.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise LiveLinkError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise LiveLinkError(f"{path}: not a text file; expected a Live Link Face CSV") from None
    rows = [(k + 1, row) for k, row in enumerate(csv.reader(io.StringIO(text))) if any(
        cell.strip() for cell in row)]
    if not rows:
        raise LiveLinkError(f"{path}: empty; expected a Live Link Face CSV with a "
                            "Timecode,BlendShapeCount,... header")
    _, header = rows[0]
    index = {name.strip().lower(): k for k, name in enumerate(header)}
    needed = [c for c in LIVE_LINK_COLUMNS if c != "BlendShapeCount"]
    missing = [c for c in needed if c.lower() not in index]
    if missing:
        raise LiveLinkError(f"{path}:1: header lacks {', '.join(missing[:4])}"
                            f"{' ...' if len(missing) > 4 else ''}; expected Live Link "
                            "Face's columns (Timecode, BlendShapeCount, the 52 ARKit names "
                            "capitalised, HeadYaw ... RightEyeRoll)")
    if len(rows) < 2:
        raise LiveLinkError(f"{path}: has a header but no frames")
    weight_cols = [index[name.lower()] for name in ARKIT_NAMES]
    angle_cols = [index[name.lower()] for name, _, _ in ANGLE_COLUMNS]
    codes, numbers = [], []
    for line, row in rows[1:]:
        if len(row) < len(header):
            raise LiveLinkError(f"{path}:{line}: {len(row)} fields; expected {len(header)} "
                                "as in the header")
        codes.append((line, _parse_timecode(path, line, row[index['timecode']])))
        try:
            numbers.append([float(row[c]) for c in weight_cols + angle_cols])
        except ValueError:
            bad = next(row[c] for c in weight_cols + angle_cols if not _is_float(row[c]))
            raise LiveLinkError(f"{path}:{line}: {bad!r} is not a number; expected a weight "
                                "or an angle") from None
    values = np.asarray(numbers, np.float64)
    if not np.isfinite(values).all():
        line = rows[1 + int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])][0]
        raise LiveLinkError(f"{path}:{line}: NaN or infinite value; expected numbers")
    weights, angles = values[:, :52], values[:, 52:]
    bad = np.flatnonzero(((weights < -0.01) | (weights > 1.01)).any(axis=1))
    if bad.size:
        line = rows[1 + int(bad[0])][0]
        raise LiveLinkError(f"{path}:{line}: a blend-shape weight outside [0, 1]; ARKit "
                            "weights are 0-1")
    if np.abs(angles).max() > 2 * np.pi:
        line = rows[1 + int(np.flatnonzero((np.abs(angles) > 2 * np.pi).any(axis=1))[0])][0]
        raise LiveLinkError(f"{path}:{line}: an angle beyond a full turn; expected radians")
    rate, times = _times(path, codes)
    steps = np.diff(times)
    if steps.size and not np.median(steps) > 0:
        raise LiveLinkError(f"{path}: timecodes do not advance; expected one row per frame")
    fps = float(rate) if steps.size == 0 else _snap(1.0 / float(np.median(steps)), rate)
    return Take(times=times, fps=fps, timecode_rate=rate,
                start=rows[1][1][index["timecode"]].strip(),
                weights=np.clip(weights, 0.0, 1.0), angles=angles)


def _snap(fps: float, rate: int) -> float:
    """A measured frame rate, snapped to half, once or twice the timecode rate within 1 %.

    The sub-frame field jitters by a few thousandths of a frame from row to row (the capture's
    clock is not the timecode's), so the median step is a hair off the nominal rate.
    """
    for nominal in (rate / 2, rate, 2 * rate):
        if abs(fps - nominal) <= 0.01 * nominal:
            return float(nominal)
    return round(fps, 3)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _parse_timecode(path: Path, line: int, text: str) -> tuple[int, int, float]:
    """``HH:MM:SS:FF.mmm`` -> (whole seconds, FF, sub-frame in frames)."""
    match = _TIMECODE.match(text)
    if match is None:
        raise LiveLinkError(f"{path}:{line}: timecode {text!r}; expected HH:MM:SS:FF.mmm")
    h, m, s, ff, sub = match.groups()
    if int(m) > 59 or int(s) > 59:
        raise LiveLinkError(f"{path}:{line}: timecode {text!r} has minutes or seconds above 59")
    fraction = float(f"0.{sub}") if sub else 0.0
    return int(h) * 3600 + int(m) * 60 + int(s), int(ff), fraction


def _times(path: Path, codes: list[tuple[int, tuple[int, int, float]]]
           ) -> tuple[int, np.ndarray]:
    """The timecode rate and each row's time (s from the first row)."""
    seconds = np.array([c[1][0] for c in codes], np.float64)
    frames = np.array([c[1][1] + c[1][2] for c in codes], np.float64)
    top = int(max(c[1][1] for c in codes))
    if np.unique(seconds).size > 1:
        rate = next((r for r in TIMECODE_RATES if r > top), None)
        if rate is None:
            raise LiveLinkError(f"{path}: timecode frame {top} is above every common rate "
                                f"({TIMECODE_RATES[-1]} fps at most)")
    else:
        rate = next(r for r in TIMECODE_RATES if r >= DEFAULT_RATE and r > top)
        logger.warning("%s: the take is within one second, so its timecode rate cannot be "
                       "told; taken as %d fps", path, rate)
    times = seconds + frames / rate
    times -= times[0]
    if np.any(np.diff(times) < 0):
        line = codes[int(np.flatnonzero(np.diff(times) < 0)[0]) + 1][0]
        raise LiveLinkError(f"{path}:{line}: timecode goes back; expected rows in time order")
    return rate, times


def take_info(take: Take) -> tuple[dict, str]:
    """A JSON-ready summary of a take and its text (for ``autofdp fap-info``).

    The shapes listed are those that reach 0.05 in some frame (trackers never send exact 0s).
    """
    peak = take.weights.max(axis=0) if take.n_frames else np.zeros(52)
    shapes = [name for name, p in zip(ARKIT_NAMES, peak, strict=True) if p >= 0.05]
    reach = np.abs(take.angles).max(axis=0)
    moving = [name for (name, _, _), a in zip(ANGLE_COLUMNS, reach, strict=True) if a > 0]
    duration = take.n_frames / take.fps
    info = {"format": "live-link-face", "fps": take.fps, "timecode_rate": take.timecode_rate,
            "start": take.start, "frames": take.n_frames, "duration": duration,
            "shapes": shapes, "angles": moving}
    text = "\n".join([
        "format:   Live Link Face CSV (ARKit blend shapes)",
        f"frames:   {take.n_frames} at {take.fps:g} fps ({duration:.2f} s), timecode "
        f"{take.start} at {take.timecode_rate} fps",
        f"shapes:   {len(shapes)} of 52 reach 0.05: {', '.join(shapes) or '(none)'}",
        f"angles:   {', '.join(moving) or '(none)'}",
    ])
    return info, text


def take_to_stream(take: Take, name: str = "live_link") -> FapStream:
    """A take as a FAP stream: weights through ``arkit.csv``, angles to FAPs 48-50 and 23-26.

    FAP values are rounded to whole units (1/1024 of a FAPU distance, 1e-5 rad), as .fap files
    write them: a weight moves by less than 1/300 at that rounding.
    """
    values = take.weights @ arkit_matrix()
    eyes = [col for col, (_, fap, _) in enumerate(ANGLE_COLUMNS) if fap in EYE_FAPS]
    use_eyes = bool(np.any(take.angles[:, eyes] != 0))
    for col, (column, fap, sign) in enumerate(ANGLE_COLUMNS):
        if fap is None:
            if np.any(take.angles[:, col] != 0):
                logger.warning("%s is not played: MPEG-4 has no eyeball roll", column)
        elif fap not in EYE_FAPS or use_eyes:
            values[:, fap] = sign * take.angles[:, col] * AU_PER_RADIAN
    used = np.zeros(N_COLUMNS, bool)
    used[np.flatnonzero(np.abs(arkit_matrix()).sum(axis=0))] = True
    used[[fap for _, fap, _ in ANGLE_COLUMNS if fap is not None]] = True
    mask = np.repeat(used[None], take.n_frames, axis=0)
    frames = np.round(take.times * take.fps).astype(np.int64)
    return FapStream(version="2.1", name=name, fps=take.fps, frame_numbers=frames,
                     values=np.where(mask, np.round(values), 0.0), mask=mask,
                     viseme=np.full((take.n_frames, 4), -1, np.int64),
                     expression=np.full((take.n_frames, 6), -1, np.int64))


def values_to_take(values: np.ndarray, frame_numbers: np.ndarray, fps: float) -> Take:
    """Low-level FAP values ``(f, 69)`` -> a take: ARKit weights fitted, angles copied.

    The weights are :func:`autofdp.animate.arkit.faps_to_weights`; the head and eye angles are
    FAPs 48-50 and 23-26 in radians, mirrored as Live Link Face writes them
    (:data:`ANGLE_COLUMNS`); the eye roll columns are 0.
    """
    values = np.asarray(values, np.float64)
    weights, _ = faps_to_weights(values)
    angles = np.zeros((len(values), len(ANGLE_COLUMNS)))
    for col, (_, fap, sign) in enumerate(ANGLE_COLUMNS):
        if fap is not None:
            angles[:, col] = sign * values[:, fap] / AU_PER_RADIAN
    numbers = np.asarray(frame_numbers, np.float64)
    times = (numbers - numbers[0]) / fps if len(numbers) else numbers
    return Take(times=times, fps=float(fps), timecode_rate=_timecode_rate(fps),
                start=format_timecode(0.0, _timecode_rate(fps)), weights=weights, angles=angles)


def _timecode_rate(fps: float) -> int:
    """The timecode rate for a take of ``fps``: the common rate nearest it."""
    return min(TIMECODE_RATES, key=lambda r: abs(r - fps))


def format_timecode(seconds: float, rate: int) -> str:
    """``HH:MM:SS:FF.mmm`` of a time in seconds at timecode rate ``rate``."""
    thousandths = int(round(seconds * rate * 1000))
    frames, sub = divmod(thousandths, 1000)
    whole, ff = divmod(frames, rate)
    h, rest = divmod(whole, 3600)
    m, s = divmod(rest, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.{sub:03d}"


def format_live_link(take: Take) -> str:
    """The CSV text of a take, columns in :data:`LIVE_LINK_COLUMNS` order."""
    order = [ARKIT_NAMES.index(n) for n in _APP_ORDER]
    lines = [",".join(LIVE_LINK_COLUMNS)]
    for k in range(take.n_frames):
        cells = [format_timecode(float(take.times[k]), take.timecode_rate), "61"]
        cells += [f"{w:.8f}".rstrip("0").rstrip(".") or "0" for w in take.weights[k, order]]
        cells += [f"{a:.8f}".rstrip("0").rstrip(".") or "0" for a in take.angles[k]]
        lines.append(",".join(c if c != "-0" else "0" for c in cells))
    return "\n".join(lines) + "\n"


def write_live_link(take: Take, path: str | os.PathLike[str]) -> Path:
    """Write a take as a Live Link Face CSV, atomically."""
    return write_atomic(path, format_live_link(take))
