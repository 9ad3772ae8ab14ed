"""Writing ``.fap`` files (version 2.1, what visage's encoder writes) and summarising streams
(``autofdp fap-info``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TypedDict

import numpy as np

from autofdp.animate.fapstream import N_COLUMNS, FapStream, value_limit
from autofdp.io.output import write_atomic

logger = logging.getLogger(__name__)

#: The version written by :func:`write_fap` (the one visage's encoder writes, and most files use).
WRITE_VERSION = "2.1"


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
        unit, limit = value_limit(int(fap))
        if np.abs(stream.values[stream.mask[:, fap], fap]).max() > limit:
            raise ValueError(f"stream.values of FAP {fap} exceed {limit} {unit}, which "
                             "read_fap refuses")


def _format_number(value: float) -> str:
    """``12`` for integral values (what every real file has), else the shortest exact decimal."""
    value = float(value)
    return str(int(value)) if value.is_integer() else repr(value)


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
