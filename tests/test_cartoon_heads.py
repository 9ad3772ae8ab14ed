"""Stylized human heads: cartoon proportions warped onto corpus heads label without doubts.

The warp (``fixtures/cartoon_heads.py``: eyes twice as big, a narrower chin drawn up, a bigger
cranium) moves the head's labelled points too, so the labelling of the cartoon is checked
against where the original labels went, in % of the cartoon's ES0.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import REPO, corpus_path, labelled, needs_shared

from autofdp.cli import main

sys.path.insert(0, str(REPO / "fixtures"))
from cartoon_heads import cartoon_warp, write_warped_obj  # noqa: E402

#: Eyes twice as big as the head's own: a cartoon's.
EYES = 2.0


@needs_shared
@pytest.mark.parametrize("name", ["makehuman", "ict"])
def test_a_cartoon_of_a_corpus_head_labels_where_its_points_went(tmp_path, name):
    import json

    mesh, rig = labelled(name)
    out = write_warped_obj(corpus_path(name), cartoon_warp(mesh.vertices, rig, EYES),
                           tmp_path / "c.obj")
    rig_path = tmp_path / "c.rig.json"
    assert main(["label", str(out), "-o", str(rig_path), "--no-regions", "-q"]) == 0
    cartoon = json.loads(rig_path.read_text())
    assert cartoon["labelling"]["doubts"] == []
    ids = sorted(set(rig["fdp"]) & set(cartoon["fdp"]))
    before = np.array([rig["fdp"][i]["position"] for i in ids])
    expected = cartoon_warp(before, rig, EYES)
    found = np.array([cartoon["fdp"][i]["position"] for i in ids])
    es0 = cartoon["fapu"]["ES0"]
    error = np.linalg.norm(found - expected, axis=1) / es0
    # The labelling's accuracy on the human head is a median of about 2 % of ES0 (README): the
    # cartoon's median within 5 % (measured 2.5 %).
    assert np.median(error) < 0.05, np.median(error)
    # The eyes' points follow the eyes' growth: nearer where the warp put them than where they
    # were (measured 0.083 against 0.147 ES0; points left where they were would be 0.155 from
    # the warped ones and 0 from their old places).
    eyes = [k for k, i in enumerate(ids) if i.startswith("3.")]
    unwarped = np.linalg.norm(found - before, axis=1) / es0
    assert np.median(error[eyes]) < 0.7 * np.median(unwarped[eyes])
