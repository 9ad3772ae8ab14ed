"""The other looks of an untextured mesh (render/shading.py) and when the labeller uses them.

The occlusion term must be dark in a cavity and light on the open surface; the bending term
negative in a crease; the labeller must try the looks only when the plain one fails or is
doubted (the corpus is labelled as before: README), and a head no look shows as a face must
still end in "no face found", never in a rig.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import labelled

from autofdp.errors import MeshError
from autofdp.label import labeller
from autofdp.render.shading import STYLES, ambient_occlusion, bending, style_colors


def _bowl() -> trimesh.Trimesh:
    """A flat grid with a deep round pit in its middle (an eye socket), +Z up."""
    x, y = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    r = np.hypot(x, y)
    z = np.where(r < 0.3, -0.6 * np.cos(np.pi * r / 0.6), 0.0)
    ids = np.arange(41 * 41).reshape(41, 41)
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, :-1], ids[1:, 1:]
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                            np.stack([a, d, c], -1).reshape(-1, 3)])
    return trimesh.Trimesh(np.stack([x, y, z], -1).reshape(-1, 3), faces, process=False)


def test_occlusion_dark_in_a_pit_light_on_the_flat():
    mesh = _bowl()
    v = np.asarray(mesh.vertices)
    occlusion = ambient_occlusion(v, np.asarray(mesh.faces))
    r = np.hypot(v[:, 0], v[:, 1])
    # the pit's floor sees the sky only through its mouth (0.04 measured: a tenth of the sky at
    # most); the flat far from it sees all of it
    assert occlusion[r < 0.05].mean() < 0.2
    assert occlusion[r > 0.7].min() > 0.95
    assert ((occlusion >= 0) & (occlusion <= 1)).all()


def test_bending_negative_in_the_crease():
    mesh = _bowl()
    v = np.asarray(mesh.vertices)
    bend = bending(v, np.asarray(mesh.faces))
    r = np.hypot(v[:, 0], v[:, 1])
    # the pit's floor is a hollow (a crease seen from outside), its rim a ridge
    assert bend[r < 0.05].mean() < 0
    assert bend[(r > 0.27) & (r < 0.33)].mean() > 0
    assert np.abs(bend[r > 0.5]).max() < 0.05  # flat


def test_style_colors_shape_and_unknown_style():
    mesh = _bowl()
    for style in STYLES:
        rgb = style_colors(style, np.asarray(mesh.vertices), np.asarray(mesh.faces))
        assert rgb.shape == (len(mesh.vertices), 3) and (rgb >= 0).all() and (rgb <= 1).all()
    with pytest.raises(ValueError, match="style must be one of"):
        style_colors("toon", np.asarray(mesh.vertices), np.asarray(mesh.faces))


def test_a_face_the_detector_is_sure_of_keeps_the_plain_look():
    _, rig = labelled("fixture")
    assert not any("look" in n for n in rig["labelling"]["notes"]), rig["labelling"]["notes"]


def test_other_looks_only_when_the_plain_one_fails(monkeypatch):
    """The looks are tried in order after a failure, the first without doubt is kept, and when
    every look fails the plain look's error is raised."""
    from conftest import FIXTURE_FACE

    from autofdp.io.mesh import load_mesh

    mesh = load_mesh(FIXTURE_FACE)
    tried = []

    def fake(mesh, detector, options, stage, colors):
        tried.append(colors is not None)
        if len(tried) == 1:
            raise MeshError("plain: no face found")
        doubts = [] if len(tried) == 3 else [{"code": "views", "message": "m", "fdps": []}]
        return {"fdp": {"2.1": {"confidence": 0.6}}, "labelling": {"doubts": doubts, "notes": []}}

    monkeypatch.setattr(labeller, "_label_styled", fake)
    monkeypatch.setattr(labeller, "style_colors",
                        lambda style, v, f, occlusion: np.ones((len(v), 3)))
    rig = labeller.label_mesh(mesh)
    assert tried == [False, True, True]
    assert rig["labelling"]["doubts"] == [] and STYLES[1] in rig["labelling"]["notes"][0]

    tried.clear()

    def never(mesh, detector, options, stage, colors):
        tried.append(colors is not None)
        raise MeshError("plain: no face found" if len(tried) == 1 else "styled")

    monkeypatch.setattr(labeller, "_label_styled", never)
    with pytest.raises(MeshError, match="plain: no face found"):
        labeller.label_mesh(mesh)
    assert len(tried) == 1 + len(STYLES)
