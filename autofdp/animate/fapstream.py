"""The FAP stream: the frames of a ``.fap`` file as arrays, and the limits of their values.

Arrays are indexed by FAP number: column ``j`` of ``values`` and ``mask`` is FAP ``j``
(column 0 is unused, so ``values[:, 3]`` is open_jaw). Low-level values are in the FAP's own
unit, FAPU/1024 or 1e-5 rad (AU), exactly as in the file; see ``autofdp/data/fap_table.csv``.
The file format itself is :mod:`autofdp.animate.fapfile`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from autofdp.resources import fap_table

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
#: Largest magnitude of a FAP value in FAPU (FAPU = X0 / 1024): ten times the unit's reference
#: distance (10 ES0, 10 MNS0...). No face moves that far; the real Xface, VREng and Greta files
#: stay within 1,080 (VREng eyes.fap's eyelids), the bundled demo within 1,024.
MAX_FAPU = 10 * 1024
#: Largest magnitude of an angle FAP in AU (1e-5 rad): one full turn. The real files stay within
#: 56,298 (0.56 rad, VREng jag.fap's head yaw).
MAX_AU = round(2 * math.pi * 1e5)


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


def value_limit(fap: int) -> tuple[str, int]:
    """(unit, largest magnitude) of a low-level FAP's value: :data:`MAX_AU` or :data:`MAX_FAPU`."""
    unit = fap_table()[fap]["unit"]
    return (unit, MAX_AU) if unit == "AU" else (f"{unit} FAPU", MAX_FAPU)


@cache
def lip_pairs() -> tuple[tuple[int, int], ...]:
    """``(inner, outer)`` FAP pairs: a lip FAP of Table C-1 and its ``_o`` twin (4/51 ... 13/60)."""
    by_name = {row["name"]: fap for fap, row in fap_table().items()}
    return tuple((fap, by_name[f"{name}_o"]) for name, fap in sorted(by_name.items(),
                                                                        key=lambda kv: kv[1])
                 if f"{name}_o" in by_name)


def fill_lip_pairs(values: np.ndarray, mask: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Give an inner or outer lip FAP its twin's values where the stream never transmits it.

    Real files drive one contour only (VREng's anger, fear, joy, sad and surprise send the outer
    lip 51-60 and never the inner 4-13); played as they are, the outer lip moves and the inner
    one stays, and the lip tears apart along the mouth. Xface's player copies a pair's value
    into the FAP not set (``FapFile::adjustFAPs``, ../shared/mpeg4/fap_table_NOTES.md); here a
    FAP takes its twin's values only when the whole stream never transmits it, so a file that
    sends the inner lip at 0 on purpose, or stops sending it (held), keeps what it says.

    Parameters
    ----------
    values : (f, 69) float
        FAP values indexed by FAP number.
    mask : (f, 69) bool
        True where a frame transmits a FAP.

    Returns
    -------
    values : (f, 69) float64
        A copy with the missing twins filled.
    mask : (f, 69) bool
        A copy in which a filled FAP is transmitted where its twin is.
    filled : list of int
        The FAPs filled, ascending.
    """
    values = np.array(values, dtype=np.float64)
    mask = np.array(mask, dtype=bool)
    sent = mask.any(axis=0)
    filled = []
    for inner, outer in lip_pairs():
        for fap, twin in ((inner, outer), (outer, inner)):
            if not sent[fap] and sent[twin]:
                values[:, fap] = values[:, twin]
                mask[:, fap] = mask[:, twin]
                filled.append(fap)
    return values, mask, sorted(filled)
