"""Mesh orientation: the rotation of ``--up``/``--front``, the 24 axis orientations.
"""

from __future__ import annotations

import itertools

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def orientation_matrix(up: str, front: str) -> np.ndarray:
    """Rotation taking a mesh's own up/front axes to the canonical +Y up, +Z front.

    Parameters
    ----------
    up, front : str
        Axis names ``+x -x +y -y +z -z`` (``x``, ``y``, ``z`` mean ``+``), case-insensitive.

    Returns
    -------
    np.ndarray
        ``(3, 3) float64`` proper rotation ``R`` with ``canonical = R @ mesh_point``:
        ``R @ up = +Y``, ``R @ front = +Z``.

    Raises
    ------
    ValueError
        For an unknown axis name or parallel ``up`` and ``front``.
    """
    u = _axis_vector(up)
    f = _axis_vector(front)
    if abs(float(u @ f)) > 0.5:
        raise ValueError(
            f"up {up!r} and front {front!r} are parallel; front must be perpendicular to up "
            "(e.g. --up +y --front +z)"
        )
    # rows of R are the mesh-space directions of canonical x, y, z; x = y cross z keeps det +1
    return np.vstack([np.cross(u, f), u, f])


def axis_orientations() -> np.ndarray:
    """All 24 proper axis-aligned rotations (signed permutations with det +1).

    Returns
    -------
    np.ndarray
        ``(24, 3, 3) float64``, the identity first, then a fixed order.
    """
    rotations = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            matrix = np.zeros((3, 3))
            matrix[[0, 1, 2], perm] = signs
            if np.linalg.det(matrix) > 0:
                rotations.append(matrix)
    # permutations() starts with (0, 1, 2) and product() with (+, +, +): identity comes first
    return np.stack(rotations)


def _axis_vector(name: str) -> np.ndarray:
    """Unit vector ``(3,) float64`` for ``+x``...``-z`` (bare ``x`` means ``+x``)."""
    text = str(name).strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    letter = text.lstrip("+-")
    if letter not in _AXES or len(text) - len(letter) > 1:
        raise ValueError(f"unknown axis {name!r}; use one of +x -x +y -y +z -z")
    vector = np.zeros(3)
    vector[_AXES[letter]] = sign
    return vector
