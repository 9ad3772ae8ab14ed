"""UV seams sewn back for the regions (autofdp/geometry/seams.py)."""

from __future__ import annotations

import numpy as np
from conftest import labelled, needs_shared

from autofdp.geometry.seams import sewn_seams


def grid(nx: int, ny: int, x0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat (nx+1) x (ny+1) vertex grid of unit squares from x = x0, two triangles each."""
    xs, ys = np.meshgrid(np.arange(nx + 1) + x0, np.arange(ny + 1), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1).astype(float)
    idx = np.arange(v.shape[0]).reshape(nx + 1, ny + 1)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def test_an_island_cut_out_of_a_surface_is_sewn_back():
    # A 6x6 sheet with a 2x2 island in its middle stored apart (its border vertices written
    # twice, as a textured file does at a UV seam).
    v, f = grid(6, 6)
    idx = np.arange(len(v)).reshape(7, 7)
    island = np.zeros((6, 6), bool)
    island[2:4, 2:4] = True
    cells = np.concatenate([island.ravel(), island.ravel()])  # two triangles per cell
    copies = np.unique(f[cells])
    new_ids = np.arange(len(v), len(v) + len(copies))
    remap = np.arange(len(v))
    remap[copies] = new_ids
    v2 = np.concatenate([v, v[copies]])
    f2 = np.concatenate([f[~cells], remap[f[cells]]])
    rep = sewn_seams(v2, f2)
    # Every copy stands for its original (the border) and the island's inside is its own.
    border = idx[2:5, 2:5].ravel()
    border = border[~np.isin(border, [idx[3, 3]])]
    assert (rep[remap[border]] == rep[border]).all()
    # The island's inner vertex is not on a border: it keeps its own id (the sheet's old copy
    # of it is unused).
    assert rep[remap[idx[3, 3]]] == remap[idx[3, 3]]
    assert len(np.unique(rep)) == len(v) + 1


def test_a_strip_lying_along_another_part_stays_apart():
    # A lash-like strip whose one long border coincides with a sheet's border, the other not:
    # half its border is shared, so it is not an island of the sheet.
    sheet_v, sheet_f = grid(8, 3)
    strip_v, strip_f = grid(8, 1)
    strip_v[:, 1] -= 1.0  # its top row on the sheet's bottom row (y = 0)
    strip_v[:, 2] += np.where(strip_v[:, 1] < -0.5, 0.3, 0.0)  # its bottom row in the air
    v = np.concatenate([sheet_v, strip_v])
    f = np.concatenate([sheet_f, strip_f + len(sheet_v)])
    rep = sewn_seams(v, f)
    assert (rep == np.arange(len(v))).all()


@needs_shared
def test_lee_perry_smith_regions_cross_its_uv_seams_and_ict_lashes_stay_apart():
    from autofdp.geometry.components import connected_parts
    from autofdp.rig.regions import RegionBuilder

    mesh, rig = labelled("lps")
    islands = connected_parts(mesh.faces, len(mesh.vertices))
    assert islands.max() > 5  # the scan is stored as UV islands
    builder = RegionBuilder(mesh.vertices, mesh.faces, rig)
    # One skin: the islands are sewn, so the cheek's region reaches into several of them.
    assert (builder.labels == builder.skin).mean() > 0.99
    cheek = builder.build("5.3")
    assert len(np.unique(islands[cheek.vertices])) >= 2
    # ICT's lash strips and eye films lie on each other and on the lids: not sewn.
    mesh, rig = labelled("ict")
    assert (sewn_seams(mesh.vertices, mesh.faces) == np.arange(len(mesh.vertices))).all()
