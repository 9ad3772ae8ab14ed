"""High-level FAPs: visemes (FAP 1) and expressions (FAP 2) as low-level FAP vectors.

MPEG-4 transmits a viseme or an expression as an index plus a blend or intensity and leaves
their shapes to the decoder. autofdp expresses every shape as a *profile*: a (69,) vector of
low-level FAP values (indexed by FAP number like :attr:`autofdp.animate.fapfile.FapStream.values`).
The bundled profiles are ``autofdp/data/expressions.csv`` (the six archetypal expressions; joy is
the profile of Jiang, Pu, Zhang 2005, the others come from Xface and VREng renditions, each row
citing its file and frame) and ``autofdp/data/visemes.csv`` (the 14 visemes; autofdp's own
articulatory approximation, not from the standard).

Blending rules (fap_format.md sections 4.1 and 4.2):

* expression = ``E[select1] * intensity1 / 63 + E[select2] * intensity2 / 63``
* viseme = ``V[select1] * blend / 63 + V[select2] * (1 - blend / 63)``

with select 0 meaning "none" (a zero profile).
"""

from __future__ import annotations

import csv
import logging
import math
import os
from pathlib import Path

import numpy as np

from autofdp.animate.fapstream import N_COLUMNS, N_FAPS, FapStream
from autofdp.errors import AutofdpError
from autofdp.resources import data_path

logger = logging.getLogger(__name__)

#: The largest ``select`` value of each kind of profile (ids run 1..max; 0 is "none").
MAX_ID = {"expression": 6, "viseme": 14}
#: The bundled profile table of each kind, in ``autofdp/data``.
BUNDLED = {"expression": "expressions.csv", "viseme": "visemes.csv"}
#: Full intensity / blend of FAP 1 and 2 fields.
FULL = 63.0


class ProfileError(AutofdpError):
    """A malformed profile CSV, or a stream selecting a profile the table does not define."""


def bundled_path(kind: str) -> Path:
    """Path of the bundled profile table of ``kind`` ("expression" or "viseme")."""
    _check_kind(kind)
    return data_path(BUNDLED[kind])


def load_profiles(
    path: str | os.PathLike[str] | None = None, *, kind: str = "expression"
) -> dict[int, np.ndarray]:
    """Read a profile table: low-level FAP values for each expression or viseme id.

    The file is CSV; lines starting with ``#`` and blank lines are skipped. The first other line
    is the header, which must name the columns ``<kind>, id, fap, value`` (``expression`` or
    ``viseme`` first); other columns, such as the bundled files' ``source``, are ignored. Each row
    gives one FAP of one profile; FAPs not listed are 0.

    Parameters
    ----------
    path : str, path-like or None
        The table; None reads the bundled one for ``kind``.
    kind : {"expression", "viseme"}
        Which table: ids 1-6 (joy, sadness, anger, fear, disgust, surprise) or 1-14.

    Returns
    -------
    dict of int to (69,) float64
        id -> profile indexed by FAP number (columns 0-2 are 0), values in each FAP's unit
        (FAPU/1024 or 1e-5 rad) at full intensity/blend (63). Only ids present in the file.

    Raises
    ------
    ProfileError
        If the file is missing or malformed; the message reads
        ``"{path}:{line}: ...; expected ..."``.
    """
    _check_kind(kind)
    path = bundled_path(kind) if path is None else Path(path)
    rows = _read_rows(path)
    if not rows:
        raise ProfileError(f"{path}:1: no header line; expected a CSV header '{kind},id,fap,value'")
    header_line, header = rows[0]
    columns = _header_columns(path, header_line, header, kind)

    profiles: dict[int, np.ndarray] = {}
    names: dict[int, str] = {}
    seen: dict[tuple[int, int], int] = {}  # (id, fap) -> line, to report duplicates
    for line, fields in rows[1:]:
        where = f"{path}:{line}"
        if len(fields) != len(header):
            raise ProfileError(
                f"{where}: row has {len(fields)} fields; expected {len(header)} like the header"
            )
        name = fields[columns[kind]].strip()
        pid = _parse_int(fields[columns["id"]], f"{where}: id", 1, MAX_ID[kind])
        fap = _parse_int(fields[columns["fap"]], f"{where}: fap", 3, N_FAPS)
        value = _parse_value(fields[columns["value"]], f"{where}: value")
        if names.setdefault(pid, name) != name:
            raise ProfileError(
                f"{where}: {kind} id {pid} is named {name!r} here but {names[pid]!r} above; "
                "expected one name per id"
            )
        if (pid, fap) in seen:
            raise ProfileError(
                f"{where}: FAP {fap} of {kind} {pid} is given twice (line {seen[pid, fap]}); "
                "expected one row per FAP"
            )
        seen[pid, fap] = line
        profiles.setdefault(pid, np.zeros(N_COLUMNS))[fap] = value
    if not profiles:
        raise ProfileError(
            f"{path}:{header_line}: no profile rows after the header; expected rows "
            f"'{kind},id,fap,value'"
        )
    logger.debug("read %d %s profiles from %s", len(profiles), kind, path)
    return profiles


def expand_highlevel(
    stream: FapStream,
    *,
    expressions: dict[int, np.ndarray] | None = None,
    visemes: dict[int, np.ndarray] | None = None,
) -> np.ndarray:
    """Low-level FAP values of every frame with FAP 1 (viseme) and FAP 2 (expression) applied.

    For each frame, the high-level contribution is the expression blend
    ``E[s1] * i1 / 63 + E[s2] * i2 / 63`` plus the viseme blend
    ``V[s1] * b / 63 + V[s2] * (1 - b / 63)``, taken only in frames that transmit FAP 2 / FAP 1.
    It is added to the stream's values of the FAPs the frame does *not* transmit (their values
    come from the reader's ``unmasked`` policy: held or zero). A low-level FAP the frame
    transmits explicitly keeps its transmitted value: the sender chose that number for that
    frame, so it wins over a generic profile (a sender overriding the jaw of a viseme, say).
    Xface instead skips all low-level FAPs in a frame with FAP 1 or 2; we keep both, which
    loses nothing when a sender transmits only one kind.

    Parameters
    ----------
    stream : FapStream
        The frames (see :mod:`autofdp.animate.fapfile`).
    expressions, visemes : dict of int to (69,) float, optional
        Profiles as returned by :func:`load_profiles`; None loads the bundled ones (only when
        the stream uses FAP 2 / FAP 1).

    Returns
    -------
    (f, 69) float64
        Low-level values indexed by FAP number (columns 0-2 are 0), in each FAP's unit.

    Raises
    ------
    ProfileError
        If a frame selects an id the profiles do not define, or a profile is not (69,).
    """
    contribution = np.zeros_like(stream.values, dtype=np.float64)
    expression = np.asarray(stream.expression, dtype=np.float64)
    has_expression = expression[:, 0] >= 0
    if has_expression.any():
        if expressions is None:
            expressions = load_profiles(kind="expression")
        e = expression[has_expression]
        table = _profile_table(expressions, "expression", e[:, [0, 2]], stream, has_expression)
        contribution[has_expression] += (
            table[e[:, 0].astype(int)] * (e[:, 1:2] / FULL)
            + table[e[:, 2].astype(int)] * (e[:, 3:4] / FULL)
        )
    viseme = np.asarray(stream.viseme, dtype=np.float64)
    has_viseme = viseme[:, 0] >= 0
    if has_viseme.any():
        if visemes is None:
            visemes = load_profiles(kind="viseme")
        v = viseme[has_viseme]
        table = _profile_table(visemes, "viseme", v[:, [0, 1]], stream, has_viseme)
        blend = v[:, 2:3] / FULL
        contribution[has_viseme] += (
            table[v[:, 0].astype(int)] * blend + table[v[:, 1].astype(int)] * (1.0 - blend)
        )
    contribution[:, :3] = 0.0  # FAP 1/2 have no value column
    return np.where(stream.mask, stream.values, stream.values + contribution)


def _profile_table(
    profiles: dict[int, np.ndarray],
    kind: str,
    selected: np.ndarray,
    stream: FapStream,
    rows: np.ndarray,
) -> np.ndarray:
    """(max_id + 1, 69) table with row 0 = neutral (zeros), checking every selected id exists.

    ``selected`` (k, 2) are the select1/select2 values of the frames where ``rows`` (f,) is True.
    """
    table = np.zeros((MAX_ID[kind] + 1, N_COLUMNS))
    for pid, profile in profiles.items():
        profile = np.asarray(profile, dtype=np.float64)
        if profile.shape != (N_COLUMNS,):
            raise ProfileError(f"{kind} profile {pid} must be ({N_COLUMNS},), got {profile.shape}")
        if not 1 <= pid <= MAX_ID[kind]:
            raise ProfileError(f"{kind} profile id {pid} is outside 1-{MAX_ID[kind]}")
        table[pid] = profile
    used = {int(s) for s in np.unique(selected)} - {0}
    missing = sorted(used - set(profiles))
    if missing:
        frames = stream.frame_numbers[rows]
        first = frames[np.flatnonzero((selected == missing[0]).any(axis=1))[0]]
        raise ProfileError(
            f"frame {first} of the stream selects {kind} {missing[0]}, which the profiles do not "
            f"define (they define {sorted(profiles)}); expected a profile for every selected "
            f"{kind} (missing: {missing})"
        )
    return table


def _check_kind(kind: str) -> None:
    if kind not in MAX_ID:
        raise ValueError(f"kind must be one of {sorted(MAX_ID)}, got {kind!r}")


def _read_rows(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, CSV fields) of the non-comment, non-blank lines of ``path``."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"{path}: no such file; expected a profile CSV") from None
    except IsADirectoryError:
        raise ProfileError(f"{path}: is a directory; expected a profile CSV") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: cannot be read ({exc}); expected a UTF-8 CSV file") from exc
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            rows.append((number, next(csv.reader([line]))))
    return rows


def _header_columns(path: Path, line: int, header: list[str], kind: str) -> dict[str, int]:
    """Column index of each required field, by name."""
    names = [h.strip() for h in header]
    required = (kind, "id", "fap", "value")
    missing = [r for r in required if r not in names]
    if missing:
        raise ProfileError(
            f"{path}:{line}: header {','.join(names)!r} lacks {', '.join(missing)}; expected "
            f"columns '{','.join(required)}' (others are ignored)"
        )
    return {r: names.index(r) for r in required}


def _parse_int(token: str, what: str, low: int, high: int) -> int:
    try:
        value = int(token.strip())
    except ValueError:
        raise ProfileError(
            f"{what} is {token!r}, not an integer; expected an integer {low}-{high}"
        ) from None
    if not low <= value <= high:
        raise ProfileError(f"{what} is {value}; expected an integer {low}-{high}")
    return value


def _parse_value(token: str, what: str) -> float:
    try:
        value = float(token.strip())
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ProfileError(f"{what} is {token!r}, not a number; expected a finite number")
    return value


#: Names of the expression ids (FAP 2 expression_select), as in the bundled table.
EXPRESSION_IDS = {"joy": 1, "sadness": 2, "anger": 3, "fear": 4, "disgust": 5, "surprise": 6}


def expression_sequence(
    names: list[str], *, fps: float = 25.0, seconds: float = 2.0
) -> FapStream:
    """A stream that shows each expression in turn through FAP 2 (high-level) only.

    Each expression eases in over the first third of its slot, holds at full intensity (63)
    and eases out over the last third, so every slot starts and ends at the neutral face.

    Parameters
    ----------
    names : list of str
        Expression names (``EXPRESSION_IDS``), e.g. ``["joy", "anger"]``.
    fps : float
        Frame rate, frames/s.
    seconds : float
        Length of each expression's slot, s.

    Raises
    ------
    ValueError
        For an unknown expression name.
    """
    unknown = [n for n in names if n not in EXPRESSION_IDS]
    if unknown:
        raise ValueError(f"unknown expressions {unknown}; choose from {sorted(EXPRESSION_IDS)}")
    per = max(3, int(round(seconds * fps)))
    t = np.arange(per) / (per - 1)
    ramp = np.clip(np.minimum(t, 1 - t) * 3, 0, 1)
    intensity = np.round(FULL * (0.5 - 0.5 * np.cos(np.pi * ramp))).astype(int)
    frames = per * len(names)
    expression = np.zeros((frames, 6), int)
    for k, name in enumerate(names):
        expression[k * per:(k + 1) * per, 0] = EXPRESSION_IDS[name]
        expression[k * per:(k + 1) * per, 1] = intensity
    mask = np.zeros((frames, N_COLUMNS), bool)
    mask[:, 2] = True
    return FapStream(version="2.1", name="expressions_" + "_".join(names), fps=float(fps),
                     frame_numbers=np.arange(frames), values=np.zeros((frames, N_COLUMNS)),
                     mask=mask, viseme=np.full((frames, 4), -1), expression=expression)
