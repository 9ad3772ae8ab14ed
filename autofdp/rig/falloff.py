"""How a region's weight falls off with distance, and the smooth fade the barriers use."""

from __future__ import annotations

import numpy as np

FALLOFFS = ("linear", "cosine")
#: Chosen by the seam measurement in the module docstring.
DEFAULT_FALLOFF = "cosine"


def smoothstep(t: np.ndarray) -> np.ndarray:
    """``3t^2 - 2t^3`` of ``t`` clipped to [0, 1]: a fade with zero slope at both ends."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def falloff_weights(distances: np.ndarray, d_max: float, falloff: str) -> np.ndarray:
    """Weights from distances.

    Parameters
    ----------
    distances : (k,) float
        Distances to the FDP, mesh units.
    d_max : float
        The largest distance in the set (weight 0 there).
    falloff : str
        ``"linear"`` (``1 - D/D_max``, the paper) or ``"cosine"`` (``(1 + cos(pi D/D_max))/2``).

    Returns
    -------
    (k,) float64
        In [0, 1].
    """
    if falloff not in FALLOFFS:
        raise ValueError(f"falloff must be one of {FALLOFFS}, got {falloff!r}")
    t = np.clip(np.asarray(distances, float) / d_max, 0.0, 1.0) if d_max > 0 else \
        np.zeros(np.shape(distances))
    if falloff == "linear":
        return 1.0 - t
    return 0.5 * (1.0 + np.cos(np.pi * t))
