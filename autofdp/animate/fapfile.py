"""Reading and writing MPEG-4 ASCII ``.fap`` files (the reference FBA encoder's text format).

The format, and every variant real files use, is described in
``../shared/mpeg4/fap_format.md``. In short::

    [# comment lines]
    <version> <name> <fps> <nframes>           header, once
    <68 mask flags 0/1>                        frame k: which FAPs follow
    <frame number> <values of masked FAPs>     FAP 1 = 4 fields, FAP 2 = 6 fields, others 1

The reader accepts every variant found in Xface, VREng and Greta files: CRLF line ends, tabs,
``#`` comment lines anywhere, version 2.0 or 2.1, header names containing spaces (or none),
69-token masks (Greta), FAP 1 as one field (Greta), frame numbers starting at 0 or 1, decimal
values, and a UTF-8 byte-order mark (what Windows editors write). Anything else malformed
raises :class:`autofdp.errors.FapFormatError` with a ``file:line`` message, and so do values no
face can take (:data:`MAX_FAPU`, :data:`MAX_AU`), a frame rate outside :data:`FPS_RANGE` and a
frame number beyond :data:`MAX_FRAME_NUMBER`: such a file is corrupt or in other units, and
playing it would write garbage (or fail half way, after the video was written).

Arrays are indexed by FAP number: column ``j`` of ``values`` and ``mask`` is FAP ``j``
(column 0 is unused, so ``values[:, 3]`` is open_jaw). Low-level values are in the FAP's own
unit, FAPU/1024 or 1e-5 rad (AU), exactly as in the file; see ``autofdp/data/fap_table.csv``.
"""

from __future__ import annotations

import codecs
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict

import numpy as np

from autofdp.errors import FapFormatError
from autofdp.io.output import write_atomic
from autofdp.resources import fap_table

logger = logging.getLogger(__name__)

#: Number of FAPs in a mask line (FAP 1..68).
N_FAPS = 68
#: Width of the per-FAP arrays: column j is FAP j, column 0 unused.
N_COLUMNS = N_FAPS + 1
#: Names of the FAP 1 (viseme) fields, in file order.
VISEME_FIELDS = ("select1", "select2", "blend", "def")
#: Names of the FAP 2 (expression) fields, in file order.
EXPRESSION_FIELDS = ("select1", "intensity1", "select2", "intensity2", "init_face", "def")
#: Inclusive ranges of the FAP 1 fields (visage ``set_ve_ranges``; fap_format.md section 4.1).
VISEME_RANGES = ((0, 14), (0, 14), (0, 63), (0, 1))
#: Inclusive ranges of the FAP 2 fields (fap_format.md section 4.2).
EXPRESSION_RANGES = ((0, 6), (0, 63), (0, 6), (0, 63), (0, 1), (0, 1))
#: Policies for the value of a FAP that a frame does not transmit.
UNMASKED_POLICIES = ("hold", "zero")
#: The version written by :func:`write_fap` (the one visage's encoder writes, and most files use).
WRITE_VERSION = "2.1"
#: Largest magnitude of a FAP value in FAPU (FAPU = X0 / 1024): ten times the unit's reference
#: distance (10 ES0, 10 MNS0...). No face moves that far; the real Xface, VREng and Greta files
#: stay within 1,080 (VREng eyes.fap's eyelids), the bundled demo within 1,024.
MAX_FAPU = 10 * 1024
#: Largest magnitude of an angle FAP in AU (1e-5 rad): one full turn. The real files stay within
#: 56,298 (0.56 rad, VREng jag.fap's head yaw).
MAX_AU = round(2 * math.pi * 1e5)
#: Frame rates accepted (frames per second). Real files use 2 to 25; far outside, glTF's
#: float32 keyframe times underflow to 0 (fps 1e300) or overflow to infinity (fps 1e-300).
FPS_RANGE = (0.001, 1000.0)
#: Largest magnitude of a frame number (2**31 - 1: at 25 fps, 2.7 years).
MAX_FRAME_NUMBER = 2**31 - 1

_HEADER_FORM = "'<version> <name> <fps> <nframes>'"
_MASK_FORM = f"{N_FAPS} flags 0/1 (one per FAP 1-{N_FAPS})"


@dataclass
class FapStream:
    """A sequence of FAP frames as read from, or written to, a ``.fap`` file.

    Attributes
    ----------
    version : str
        The header's version token as written (``"2.0"``, ``"2.1"``); both are read alike.
    name : str
        The header's free-text name (may contain spaces, may be empty); ignored by players.
    fps : float
        Frames per second from the header (> 0).
    frame_numbers : (f,) int64
        The frame number that starts each value line, as in the file (0- or 1-based, possibly
        with gaps). Frames are played in file order; a frame's time is ``frame_number / fps``.
    values : (f, 69) float64
        Low-level FAP values indexed by FAP number, in FAPU/1024 units or 1e-5 rad (AU), as in
        the file. Columns 0, 1 and 2 are always 0 (FAP 1 and 2 live in ``viseme`` and
        ``expression``). Entries of FAPs a frame does not transmit are filled by the reader's
        ``unmasked`` policy.
    mask : (f, 69) bool
        True where the frame transmits that FAP (column 0 always False).
    viseme : (f, 4) int64
        FAP 1 fields ``select1, select2, blend, def`` (see :data:`VISEME_FIELDS`); -1 in frames
        where FAP 1 is not transmitted.
    expression : (f, 6) int64
        FAP 2 fields ``select1, intensity1, select2, intensity2, init_face, def``
        (see :data:`EXPRESSION_FIELDS`); -1 in frames where FAP 2 is not transmitted.
    """

    version: str
    name: str
    fps: float
    frame_numbers: np.ndarray
    values: np.ndarray
    mask: np.ndarray
    viseme: np.ndarray
    expression: np.ndarray

    @property
    def n_frames(self) -> int:
        """Number of frames (mask/value line pairs)."""
        return int(self.frame_numbers.shape[0])

    @property
    def duration(self) -> float:
        """Playing time in seconds: ``n_frames / fps`` (each frame is shown for ``1 / fps``)."""
        return self.n_frames / self.fps

    @property
    def faps_used(self) -> list[int]:
        """Sorted FAP numbers (1-68) transmitted in at least one frame."""
        return [int(j) for j in np.flatnonzero(self.mask.any(axis=0))]


# ----------------------------------------------------------------------------------------------
# Reading


def read_fap(path: str | os.PathLike[str], *, unmasked: str = "hold") -> FapStream:
    """Read an MPEG-4 ASCII ``.fap`` file.

    Parameters
    ----------
    path : str or path-like
        The ``.fap`` file.
    unmasked : {"hold", "zero"}
        Value given to a low-level FAP in a frame that does not transmit it.
        ``"hold"`` (default) keeps the last transmitted value (0 before the first one);
        ``"zero"`` sets it to 0, as the Xface and visage players do. The default is "hold"
        because it is closest to the MPEG-4 intent: a FAP that is not transmitted keeps its
        previous value (fap_format.md section 3 and its summary table; VREng's ``Bap::parse``
        behaves so too). The note flags this as unverified against the ISO text.

    Returns
    -------
    FapStream
        The frames in file order.

    Raises
    ------
    autofdp.errors.FapFormatError
        If the file is missing, a directory, empty or malformed; the message reads
        ``"{path}:{line}: {what was wrong}; expected {what}"``.
    ValueError
        If ``unmasked`` is not one of :data:`UNMASKED_POLICIES`.
    """
    if unmasked not in UNMASKED_POLICIES:
        raise ValueError(f"unmasked must be one of {UNMASKED_POLICIES}, got {unmasked!r}")
    path = Path(path)
    text = _read_text(path)
    lines = _content_lines(text)
    if not lines:
        raise FapFormatError(
            f"{path}:1: file is empty (no header line); expected a header {_HEADER_FORM}"
        )
    header_line, header_tokens = lines[0]
    version, name, fps, n_declared = _parse_header(path, header_line, header_tokens)

    body = lines[1:]
    frames: list[_Frame] = []
    for k in range(0, len(body), 2):
        mask_line, mask_tokens = body[k]
        if len(frames) == n_declared:
            raise FapFormatError(
                f"{path}:{mask_line}: frame {n_declared + 1} starts here but the header "
                f"(line {header_line}) declares {n_declared} frames; expected exactly "
                f"{n_declared} mask/value line pairs"
            )
        mask = _parse_mask(path, mask_line, mask_tokens)
        if k + 1 == len(body):
            raise FapFormatError(
                f"{path}:{mask_line}: the file ends after this mask line; expected a value "
                "line (frame number and the masked FAP values) after it"
            )
        value_line, value_tokens = body[k + 1]
        frames.append(_parse_value_line(path, value_line, value_tokens, mask))
    if len(frames) < n_declared:
        last_line = max(1, len(text.splitlines()))
        raise FapFormatError(
            f"{path}:{last_line}: the file ends after {len(frames)} frames but the header "
            f"(line {header_line}) declares {n_declared}; expected {n_declared} mask/value "
            "line pairs"
        )

    stream = _assemble(version, name, fps, frames, unmasked)
    if stream.n_frames > 1 and np.any(np.diff(stream.frame_numbers) != 1):
        # visage's encoder allows skipped or repeated frame numbers; we play in file order.
        logger.info("%s: frame numbers are not consecutive; frames are played in file order", path)
    logger.debug(
        "read %s: version %s, %d frames at %g fps, FAPs %s",
        path, version, stream.n_frames, fps, stream.faps_used,
    )
    return stream


@dataclass
class _Frame:
    """One parsed mask/value line pair (internal)."""

    number: int
    mask: np.ndarray  # (69,) bool
    values: np.ndarray  # (69,) float64, NaN where not transmitted
    viseme: np.ndarray  # (4,) int64, -1 if absent
    expression: np.ndarray  # (6,) int64, -1 if absent


def _read_text(path: Path) -> str:
    """The file's text; missing files, directories and unreadable files are FapFormatErrors."""
    if path.is_dir():
        raise FapFormatError(f"{path}: is a directory; expected a .fap file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FapFormatError(f"{path}: no such file; expected an existing .fap file") from None
    except OSError as exc:
        raise FapFormatError(
            f"{path}: cannot be read ({exc.strerror}); expected a readable .fap file"
        ) from exc
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise FapFormatError(
            f"{path}:1: the file is UTF-16 text; expected ASCII or UTF-8 (save it as UTF-8)"
        )
    # A UTF-8 byte-order mark (Notepad, Excel exports) is not part of the header's version.
    data = data.removeprefix(codecs.BOM_UTF8)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        # The name field is free text (Xface writes Windows paths); Latin-1 decodes any byte,
        # and only the name can contain non-ASCII characters in a valid file.
        return data.decode("latin-1")


def _content_lines(text: str) -> list[tuple[int, list[str]]]:
    """(1-based line number, tokens) of every line that is not blank or a ``#`` comment.

    ``str.splitlines`` handles LF, CRLF and CR; ``str.split()`` splits on any whitespace, so
    tab-separated lines (VREng ``jag.fap``) tokenise like space-separated ones. The reference
    reader skips leading blanks before testing for ``#``; so do we.
    """
    lines = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            lines.append((number, stripped.split()))
    return lines


def _parse_header(
    path: Path, line: int, tokens: list[str]
) -> tuple[str, str, float, int]:
    """(version, name, fps, nframes) from the header tokens.

    fps and nframes are the last two tokens because Greta's names contain spaces.
    """
    where = f"{path}:{line}"
    if len(tokens) < 3:
        raise FapFormatError(
            f"{where}: header has {len(tokens)} token(s) {' '.join(tokens)!r}; expected "
            f"{_HEADER_FORM}"
        )
    if len(tokens) >= N_FAPS and set(tokens) <= {"0", "1"}:
        raise FapFormatError(
            f"{where}: the first line is a mask line ({len(tokens)} flags), the header is missing; "
            f"expected a header {_HEADER_FORM} first"
        )
    version, fps_token, frames_token = tokens[0], tokens[-2], tokens[-1]
    _parse_float(version, f"{where}: header version", "a number such as 2.1")
    fps = _parse_float(fps_token, f"{where}: header fps", "a positive frame rate")
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise FapFormatError(
            f"{where}: header fps is {fps_token}; expected a positive frame rate from "
            f"{FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} (real files use 2-25)"
        )
    n_frames = _parse_int(frames_token, f"{where}: header frame count", "an integer >= 0")
    if n_frames < 0:
        raise FapFormatError(
            f"{where}: header frame count is {frames_token}; expected an integer >= 0"
        )
    return version, " ".join(tokens[1:-2]), fps, n_frames


def _parse_mask(path: Path, line: int, tokens: list[str]) -> np.ndarray:
    """(69,) bool mask from a mask line; column j is FAP j, column 0 False.

    Greta writes 69 flags (slots 1..69 of a 70-slot array); the 69th is always 0, so flags past
    the 68th are accepted only when they are 0.
    """
    where = f"{path}:{line}"
    if len(tokens) < N_FAPS:
        raise FapFormatError(
            f"{where}: mask line has {len(tokens)} tokens; expected {_MASK_FORM}"
        )
    for position, token in enumerate(tokens, start=1):
        if token not in ("0", "1"):
            raise FapFormatError(
                f"{where}: mask token {position} is {token!r}; expected 0 or 1 "
                f"(a mask line is {_MASK_FORM})"
            )
        if position > N_FAPS and token != "0":
            raise FapFormatError(
                f"{where}: mask token {position} is {token} but there are only {N_FAPS} FAPs; "
                f"expected 0 beyond token {N_FAPS} (Greta writes a 69th flag, always 0)"
            )
    mask = np.zeros(N_COLUMNS, dtype=bool)
    mask[1:] = np.array(tokens[:N_FAPS]) == "1"
    return mask


def _parse_value_line(path: Path, line: int, tokens: list[str], mask: np.ndarray) -> _Frame:
    """One frame's values from a value line, given the preceding mask (69,) bool."""
    where = f"{path}:{line}"
    n_low = int(mask[3:].sum())
    viseme_width = 4 if mask[1] else 0
    expression_width = 6 if mask[2] else 0
    width = 1 + viseme_width + expression_width + n_low
    # Greta writes FAP 1 as one field; the token count is the only reliable way to tell
    # (fap_format.md section 4.1), and the two widths differ by 3 so there is no ambiguity.
    if mask[1] and len(tokens) == width - 3:
        viseme_width = 1
        width -= 3
    if len(tokens) != width:
        parts = ["1 frame number"]
        if mask[1]:
            parts.append("4 for FAP 1 (or 1, Greta's form)")
        if mask[2]:
            parts.append("6 for FAP 2")
        parts.append(f"{n_low} low-level values")
        raise FapFormatError(
            f"{where}: value line has {len(tokens)} tokens; expected {width} "
            f"({' + '.join(parts)}) for the {int(mask.sum())} FAPs masked on the line before"
        )

    number = _parse_int(tokens[0], f"{where}: frame number", "an integer")
    if abs(number) > MAX_FRAME_NUMBER:
        raise FapFormatError(
            f"{where}: frame number is {tokens[0]}; expected an integer of at most "
            f"{MAX_FRAME_NUMBER} (frames are numbered from 0 or 1)"
        )
    position = 1
    viseme = np.full(len(VISEME_FIELDS), -1, dtype=np.int64)
    if viseme_width:
        fields = _parse_fields(
            tokens[position:position + viseme_width], where, "FAP 1 (viseme)",
            VISEME_FIELDS, VISEME_RANGES,
        )
        # Greta's single field is viseme_select1; it means "this viseme alone":
        # no second viseme, blend 63 (= 100 % of select1), def 0.
        viseme[:] = fields if viseme_width == 4 else (fields[0], 0, 63, 0)
        position += viseme_width
    expression = np.full(len(EXPRESSION_FIELDS), -1, dtype=np.int64)
    if expression_width:
        expression[:] = _parse_fields(
            tokens[position:position + 6], where, "FAP 2 (expression)",
            EXPRESSION_FIELDS, EXPRESSION_RANGES,
        )
        position += 6

    values = np.full(N_COLUMNS, np.nan)
    values[:3] = 0.0
    low_faps = np.flatnonzero(mask[3:]) + 3
    for fap, token in zip(low_faps, tokens[position:], strict=True):
        value = _parse_float(token, f"{where}: value of FAP {fap}", "a number")
        unit, limit = _value_limit(int(fap))
        if abs(value) > limit:
            raise FapFormatError(
                f"{where}: value of FAP {fap} ({fap_table()[int(fap)]['name']}) is {token}, "
                f"no face moves that far; expected at most {limit} {unit} either way (real "
                "files stay within a few thousand): is the file corrupt or in other units?"
            )
        values[fap] = value
    return _Frame(number, mask, values, viseme, expression)


def _value_limit(fap: int) -> tuple[str, int]:
    """(unit, largest magnitude) of a low-level FAP's value: :data:`MAX_AU` or :data:`MAX_FAPU`."""
    unit = fap_table()[fap]["unit"]
    return (unit, MAX_AU) if unit == "AU" else (f"{unit} FAPU", MAX_FAPU)


def _parse_fields(
    tokens: list[str],
    where: str,
    what: str,
    names: tuple[str, ...],
    ranges: tuple[tuple[int, int], ...],
) -> list[int]:
    """Integer fields of FAP 1 or 2, each checked against its inclusive range."""
    fields = []
    for token, name, (low, high) in zip(tokens, names, ranges, strict=False):
        value = _parse_int(token, f"{where}: {what} {name}", f"an integer {low}-{high}")
        if not low <= value <= high:
            raise FapFormatError(
                f"{where}: {what} {name} is {token}; expected an integer {low}-{high}"
            )
        fields.append(value)
    return fields


def _parse_float(token: str, what: str, expected: str) -> float:
    """A finite float; ``what`` is the message prefix ``"{path}:{line}: <field>"``."""
    try:
        value = float(token)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise FapFormatError(f"{what} is {token!r}, not a number; expected {expected}")
    return value


def _parse_int(token: str, what: str, expected: str) -> int:
    """An integer; integral decimals such as ``3.0`` are accepted (Xface reads with atof)."""
    value = _parse_float(token, what, expected)
    if not value.is_integer():
        raise FapFormatError(f"{what} is {token!r}, not an integer; expected {expected}")
    return int(value)


def _assemble(
    version: str, name: str, fps: float, frames: list[_Frame], unmasked: str
) -> FapStream:
    """Stack parsed frames into a FapStream, filling untransmitted values by the policy."""
    n = len(frames)
    mask = np.array([f.mask for f in frames], dtype=bool).reshape(n, N_COLUMNS)
    raw = np.array([f.values for f in frames], dtype=np.float64).reshape(n, N_COLUMNS)
    low_mask = mask.copy()
    low_mask[:, :3] = False  # FAP 1 and 2 have no value column; columns 0-2 stay 0
    return FapStream(
        version=version,
        name=name,
        fps=fps,
        frame_numbers=np.array([f.number for f in frames], dtype=np.int64),
        values=_fill_unmasked(raw, low_mask, unmasked),
        mask=mask,
        viseme=np.array([f.viseme for f in frames], dtype=np.int64).reshape(n, 4),
        expression=np.array([f.expression for f in frames], dtype=np.int64).reshape(n, 6),
    )


def _fill_unmasked(raw: np.ndarray, mask: np.ndarray, policy: str) -> np.ndarray:
    """Values (f, 69) with untransmitted entries filled by ``policy``.

    Parameters
    ----------
    raw : (f, 69) float64
        Transmitted values; anything where ``mask`` is False.
    mask : (f, 69) bool
        True where transmitted.
    policy : {"hold", "zero"}
        "hold": the last transmitted value of that FAP (0 before any); "zero": 0.
    """
    if policy == "zero":
        return np.where(mask, raw, 0.0)
    rows = np.arange(raw.shape[0])[:, None]
    # Index of the most recent transmitting frame for every (frame, FAP), -1 before the first.
    last = np.maximum.accumulate(np.where(mask, rows, -1), axis=0)
    held = np.take_along_axis(raw, np.maximum(last, 0), axis=0)
    return np.where(last >= 0, held, 0.0)


# ----------------------------------------------------------------------------------------------
# Writing


def write_fap(stream: FapStream, path: str | os.PathLike[str]) -> None:
    """Write a stream as a version 2.1 ``.fap`` file, atomically.

    The header is ``2.1 <name> <fps> <frames>`` (spaces in the name become ``_`` so that
    single-token readers such as Xface can read it); each frame is a mask line of 68 flags and
    a value line: the frame number, FAP 1 as 4 fields, FAP 2 as 6 fields, then the masked
    low-level values. Integral values are written as integers.

    The text goes to a temporary file in the target directory, then ``os.replace`` moves it
    into place, so a reader never sees a half-written file and a failure leaves nothing behind.

    Parameters
    ----------
    stream : FapStream
        The frames; ``viseme``/``expression`` must be set (not -1) where FAP 1/2 are masked.
    path : str or path-like
        The output file; it is replaced if it exists.

    Raises
    ------
    autofdp.errors.OutputError
        If the file cannot be written (missing or read-only directory, path is a directory...).
    ValueError
        If the stream's arrays are inconsistent (a programming error, not a user one).
    """
    path = Path(path)
    text = format_fap(stream)
    write_atomic(path, text)
    logger.debug("wrote %s: %d frames", path, stream.n_frames)


def format_fap(stream: FapStream) -> str:
    """The ``.fap`` text :func:`write_fap` writes, as one string (ends with a newline)."""
    _check_stream(stream)
    name = "_".join(stream.name.split()) or "unnamed"  # a missing name would shift Xface's tokens
    lines = [f"{WRITE_VERSION} {name} {_format_number(stream.fps)} {stream.n_frames}"]
    for k in range(stream.n_frames):
        mask = stream.mask[k]
        lines.append(" ".join("1" if m else "0" for m in mask[1:]))
        fields = [str(int(stream.frame_numbers[k]))]
        if mask[1]:
            fields += [str(int(v)) for v in stream.viseme[k]]
        if mask[2]:
            fields += [str(int(v)) for v in stream.expression[k]]
        fields += [_format_number(v) for v in stream.values[k, 3:][mask[3:]]]
        lines.append(" ".join(fields))
    return "\n".join(lines) + "\n"


def _check_stream(stream: FapStream) -> None:
    """Raise ValueError naming the first inconsistent array of ``stream``."""
    f = stream.n_frames
    shapes = {
        "values": (stream.values, (f, N_COLUMNS)),
        "mask": (stream.mask, (f, N_COLUMNS)),
        "viseme": (stream.viseme, (f, 4)),
        "expression": (stream.expression, (f, 6)),
    }
    for name, (array, shape) in shapes.items():
        if np.shape(array) != shape:
            raise ValueError(f"stream.{name} must be {shape} for {f} frames, got {np.shape(array)}")
    if not stream.fps > 0:
        raise ValueError(f"stream.fps must be positive, got {stream.fps}")
    if stream.mask[:, 0].any():
        raise ValueError("stream.mask column 0 must be False (there is no FAP 0)")
    if np.any(stream.mask[:, 1] & (stream.viseme < 0).any(axis=1)):
        raise ValueError("stream.viseme has -1 fields in a frame where FAP 1 is masked")
    if np.any(stream.mask[:, 2] & (stream.expression < 0).any(axis=1)):
        raise ValueError("stream.expression has -1 fields in a frame where FAP 2 is masked")
    if not np.isfinite(stream.values[stream.mask]).all():
        raise ValueError("stream.values has NaN or infinite values where masked")
    for fap in np.flatnonzero(stream.mask[:, 3:].any(axis=0)) + 3:
        unit, limit = _value_limit(int(fap))
        if np.abs(stream.values[stream.mask[:, fap], fap]).max() > limit:
            raise ValueError(f"stream.values of FAP {fap} exceed {limit} {unit}, which "
                             "read_fap refuses")


def _format_number(value: float) -> str:
    """``12`` for integral values (what every real file has), else the shortest exact decimal."""
    value = float(value)
    return str(int(value)) if value.is_integer() else repr(value)


# ----------------------------------------------------------------------------------------------
# Summaries and construction


class FapInfo(TypedDict):
    """The JSON summary :func:`fap_info` returns."""

    version: str
    name: str
    fps: float
    frames: int
    duration: float  # seconds
    faps: list[int]  # FAP numbers transmitted in any frame, sorted


def fap_info(stream: FapStream) -> FapInfo:
    """A JSON-ready summary of a stream (for ``autofdp fap-info``).

    Returns
    -------
    FapInfo
        ``version`` (str), ``name`` (str), ``fps`` (float), ``frames`` (int),
        ``duration`` (float, seconds), ``faps`` (list of int, FAP numbers used).
    """
    return {
        "version": stream.version,
        "name": stream.name,
        "fps": float(stream.fps),
        "frames": stream.n_frames,
        "duration": float(stream.duration),
        "faps": stream.faps_used,
    }


def format_info(info: FapInfo) -> str:
    """Human-readable lines for a :func:`fap_info` dict (no trailing newline)."""
    faps = info["faps"]
    return "\n".join([
        f"version:  {info['version']}",
        f"name:     {info['name'] or '(none)'}",
        f"frames:   {info['frames']} at {_format_number(info['fps'])} fps "
        f"({info['duration']:.2f} s)",
        f"FAPs:     {_format_ranges(faps) or '(none)'} ({len(faps)} in all)",
    ])


def _format_ranges(numbers: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    runs: list[list[int]] = []
    for n in sorted(numbers):
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def frames_from_profile(
    values: dict[int, float], n_frames: int = 1, fps: float = 25
) -> FapStream:
    """A stream of ``n_frames`` identical frames transmitting the given low-level FAPs.

    Parameters
    ----------
    values : dict of int to float
        FAP number (3-68) -> value in that FAP's unit (FAPU/1024 or 1e-5 rad).
    n_frames : int
        Number of frames (>= 1), numbered from 0.
    fps : float
        Frame rate (> 0).

    Returns
    -------
    FapStream
        Version 2.1, name ``"profile"``; only the given FAPs are masked.

    Raises
    ------
    ValueError
        If a FAP number is outside 3-68, a value is not finite, or n_frames/fps are invalid.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    row = np.zeros(N_COLUMNS)
    row_mask = np.zeros(N_COLUMNS, dtype=bool)
    for fap, value in values.items():
        if not 3 <= fap <= N_FAPS:
            raise ValueError(
                f"FAP numbers must be low-level (3-{N_FAPS}), got {fap}; "
                "FAP 1/2 go in a stream's viseme/expression arrays"
            )
        if not math.isfinite(value):
            raise ValueError(f"value of FAP {fap} must be finite, got {value}")
        row[fap] = value
        row_mask[fap] = True
    return FapStream(
        version=WRITE_VERSION,
        name="profile",
        fps=float(fps),
        frame_numbers=np.arange(n_frames, dtype=np.int64),
        values=np.tile(row, (n_frames, 1)),
        mask=np.tile(row_mask, (n_frames, 1)),
        viseme=np.full((n_frames, 4), -1, dtype=np.int64),
        expression=np.full((n_frames, 6), -1, dtype=np.int64),
    )
