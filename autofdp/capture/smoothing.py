"""The One Euro filter (Casiez, Roussel, Vogel 2012) over FAP channels, gaps respected.

A low-pass whose cutoff rises with the signal's speed: at rest it removes the landmark jitter
(cutoff ``min_cutoff``), in a fast move such as a blink it opens up (``+ beta * |speed|``) so
the move keeps its depth and timing. Values are filtered in reference units (FAPU values / 1024,
angles in radians) so one ``beta`` fits every FAP. A frame without a face breaks the signal:
the filter restarts on the next frame that has one, rather than gliding across the gap.
"""

from __future__ import annotations

import math

import numpy as np

#: Defaults: a 1.5 Hz cutoff at rest; ``beta`` 0.8 per reference unit/s (a blink, about one
#: IRISD0 in 0.1 s, lifts the cutoff past 8 Hz: at 25 frames/s it then passes almost untouched);
#: the speed itself is smoothed at 1 Hz.
MIN_CUTOFF = 1.5
BETA = 0.8
D_CUTOFF = 1.0


def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray:
    tau = 1.0 / (2 * math.pi * np.asarray(cutoff, float))
    return 1.0 / (1.0 + tau / dt)


def one_euro(
    values: np.ndarray,
    valid: np.ndarray,
    fps: float,
    *,
    min_cutoff: float | np.ndarray = MIN_CUTOFF,
    beta: float | np.ndarray = BETA,
    d_cutoff: float = D_CUTOFF,
) -> np.ndarray:
    """Filter each column of ``values (f, c)`` (reference units) over the frames ``valid (f,)``.

    Parameters
    ----------
    values : (f, c) float
        One channel per column; rows where ``valid`` is False are ignored (returned as is).
    valid : (f,) bool
        Frames that carry a measurement; the filter restarts after each gap.
    fps : float
        Frames per second (> 0).
    min_cutoff, beta : float or (c,) float
        Cutoff at rest (Hz) and its rise per unit of speed (per reference unit/s), per column.
    d_cutoff : float
        Cutoff of the speed estimate, Hz.

    Returns
    -------
    (f, c) float
    """
    values = np.asarray(values, float)
    out = values.copy()
    dt = 1.0 / float(fps)
    a_d = _alpha(d_cutoff, dt)
    prev = None
    speed = np.zeros(values.shape[1])
    for k in range(len(values)):
        if not valid[k]:
            prev = None
            continue
        x = values[k]
        if prev is None:
            prev, speed = x.copy(), np.zeros_like(x)
            out[k] = x
            continue
        speed = a_d * (x - prev) / dt + (1 - a_d) * speed
        a = _alpha(min_cutoff + beta * np.abs(speed), dt)
        prev = a * x + (1 - a) * prev
        out[k] = prev
    return out
