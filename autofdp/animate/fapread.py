"""Reading MPEG-4 ASCII ``.fap`` files into a :class:`~autofdp.animate.fapstream.FapStream`.

Every variant real files use is accepted (see :mod:`autofdp.animate.fapfile`); anything else
malformed, and values, frame rates or frame numbers no real file has, raise
:class:`autofdp.errors.FapFormatError` with a ``file:line`` message.
"""

from __future__ import annotations

import codecs
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.animate.fapstream import (
    EXPRESSION_FIELDS,
    EXPRESSION_RANGES,
    N_COLUMNS,
    N_FAPS,
    VISEME_FIELDS,
    VISEME_RANGES,
    FapStream,
    value_limit,
)
from autofdp.errors import FapFormatError
from autofdp.resources import fap_table

logger = logging.getLogger(__name__)

#: Policies for the value of a FAP that a frame does not transmit.
UNMASKED_POLICIES = ("hold", "zero")
#: Frame rates accepted (frames per second). Real files use 2 to 25; far outside, glTF's
#: float32 keyframe times underflow to 0 (fps 1e300) or overflow to infinity (fps 1e-300).
FPS_RANGE = (0.001, 1000.0)
#: Largest magnitude of a frame number (2**31 - 1: at 25 fps, 2.7 years).
MAX_FRAME_NUMBER = 2**31 - 1

_HEADER_FORM = "'<version> <name> <fps> <nframes>'"
_MASK_FORM = f"{N_FAPS} flags 0/1 (one per FAP 1-{N_FAPS})"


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
        unit, limit = value_limit(int(fap))
        if abs(value) > limit:
            raise FapFormatError(
                f"{where}: value of FAP {fap} ({fap_table()[int(fap)]['name']}) is {token}, "
                f"no face moves that far; expected at most {limit} {unit} either way (real "
                "files stay within a few thousand): is the file corrupt or in other units?"
            )
        values[fap] = value
    return _Frame(number, mask, values, viseme, expression)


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
