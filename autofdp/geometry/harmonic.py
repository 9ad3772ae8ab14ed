"""Harmonic fill: the smoothest field over a surface graph that takes given values where fixed.

A weight field that must be 1 on one contour (the lower lip) and 0 on another (the upper lip)
and meet given values farther out is, at its smoothest, the solution of Laplace's equation with
those values as Dirichlet conditions: no bumps, no creases, and between two contours that meet
(the mouth corners) it passes through one half. Solved once per field with a sparse direct solve
of the graph Laplacian (edge weights ``1 / length``) restricted to the free vertices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve


def harmonic_fill(graph: sp.csr_matrix, values: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Values at the ``free`` vertices that make the field harmonic; the others kept.

    Parameters
    ----------
    graph : (n, n) sparse
        Symmetric edge graph, edge lengths as data (e.g. ``GeodesicSolver.graph``; a cut's
        removed edges are not crossed, so the field may jump across the cut).
    values : (n,) float
        The field: its values at fixed vertices are the boundary conditions; those at free
        vertices are ignored.
    free : (n,) bool
        Vertices to solve for.

    Returns
    -------
    (n,) float64
        ``values`` with the free vertices replaced by the harmonic fill. A free vertex with no
        path to a fixed one keeps its value from ``values``.
    """
    values = np.asarray(values, np.float64).copy()
    free = np.asarray(free, bool)
    if not free.any():
        return values
    g = sp.csr_matrix(graph, dtype=np.float64)
    g.data = 1.0 / np.maximum(g.data, 1e-300)
    fixed = ~free
    # A free island touching no fixed vertex has no unique solution: leave it alone.
    sub = g[free][:, free]
    _, part = csgraph.connected_components(sub, directed=False)
    to_fixed = np.asarray(g[free][:, fixed].sum(axis=1)).ravel() > 0
    anchored = np.zeros(part.max() + 1 if len(part) else 0, bool)
    anchored[part[to_fixed]] = True
    solve = np.flatnonzero(free)[anchored[part]]
    if len(solve) == 0:
        return values
    keep = np.zeros(len(values), bool)
    keep[solve] = True
    others = ~keep
    degree = np.asarray(g[solve].sum(axis=1)).ravel()
    a = sp.diags(degree) - g[solve][:, solve]
    b = g[solve][:, others] @ values[others]
    values[solve] = spsolve(a.tocsc(), b)
    return values
