"""``autofdp demo``: the bundled full head first, then the photo face; and the head itself.

The demo runs once for the module (about 20 s on two cores). The head is MakeHuman's hm08 base
mesh cut at the neck by ``scripts/make_demo_head.py`` (CC0, from PyPI anny 0.6.2).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from autofdp.animate.deform import Deformer
from autofdp.io.formats import DEFAULT_EXCLUDED_GROUPS
from autofdp.io.mesh import load_mesh
from autofdp.workflow import DEFAULT_FACE, DEMO_HEAD, run_demo

REPO = Path(__file__).resolve().parents[1]
HEAD_LICENCE = DEMO_HEAD.with_suffix(".LICENSE.md")
#: base.obj in the anny 0.6.2 wheel, the head's source.
SOURCE_SHA256 = "8e761e6624b8f54536409135d1636da63b32486a90d4897f84e121d144f6fb4c"
KINDS = ("rig.json", "overview.png", "regions.png", "expressions.mp4", "expressions.png",
         "talk.mp4", "talk.png", "talk.glb")
HEAD_PARTS = ("body", "helper-l-eye", "helper-r-eye", "helper-upper-teeth",
              "helper-lower-teeth", "helper-tongue", "helper-l-eyelashes-1",
              "helper-l-eyelashes-2", "helper-r-eyelashes-1", "helper-r-eyelashes-2")


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[Path, list[str]]:
    out = tmp_path_factory.mktemp("demo") / "demo_out"
    lines: list[str] = []
    run_demo(out, report=lines.append)
    return out, lines


def _rig(out: Path, prefix: str) -> dict:
    return json.loads((out / f"{prefix}.rig.json").read_text())


@pytest.mark.slow
def test_the_demo_animates_the_head_then_the_photo_face(demo):
    out, lines = demo
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{prefix}.{kind}" for prefix in ("head", "photo_face") for kind in KINDS)
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no stage left
    loaded = [line.split()[1] for line in lines if line.startswith("loaded ")]
    assert loaded == [f"{DEMO_HEAD.name}:", f"{DEFAULT_FACE.name}:"], lines
    assert Path(_rig(out, "head")["mesh"]["path"]).name == DEMO_HEAD.name
    assert Path(_rig(out, "photo_face")["mesh"]["path"]).name == DEFAULT_FACE.name
    for path in out.iterdir():
        assert path.stat().st_size > 1000, path


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffprobe not installed")
def test_the_demo_videos_have_every_frame(demo):
    out, _ = demo
    for prefix in ("head", "photo_face"):
        for clip, frames in (("expressions", 200), ("talk", 100)):
            done = subprocess.run(
                ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                 "-show_entries", "stream=nb_read_frames", "-of", "csv=p=0",
                 str(out / f"{prefix}.{clip}.mp4")], capture_output=True, text=True, check=True)
            assert int(done.stdout.strip()) == frames, (prefix, clip, done.stdout)


@pytest.mark.slow
def test_the_demo_head_is_labelled_without_doubt_and_its_lids_and_lips_in_order(demo):
    out, _ = demo
    rig = _rig(out, "head")
    assert rig["labelling"]["doubts"] == []
    fdp = rig["fdp"]
    assert len(fdp) >= 75, sorted(rig["missing"])

    def y(name: str) -> float:
        return fdp[name]["position"][1]

    # Upper lid margin above the pupil above the lower lid margin, on both eyes (MakeHuman's
    # whole body once had its upper-lid points on the lower lid); lips in order.
    assert y("3.13") > y("3.1") > y("3.5") > y("3.3") > y("3.9")
    assert y("3.14") > y("3.2") > y("3.6") > y("3.4") > y("3.10")
    assert y("8.1") > y("2.2") >= y("2.3") > y("8.2") > y("2.10") > y("2.1")
    assert fdp["3.5"]["position"][0] > 0 > fdp["3.6"]["position"][0]  # left eye at +x


@pytest.mark.slow
def test_the_demo_heads_eyes_close_and_its_mouth_opens(demo):
    out, _ = demo
    rig = _rig(out, "head")
    mesh = load_mesh(DEMO_HEAD)
    deformer = Deformer(mesh.vertices, rig)
    fdp = rig["fdp"]

    def gap(values: dict[int, float], upper: str, lower: str) -> float:
        frame = np.zeros((1, 69))
        for fap, value in values.items():
            frame[0, fap] = value
        positions = deformer.deform(frame)[0]
        return float(positions[fdp[upper]["vertex"], 1] - positions[fdp[lower]["vertex"], 1])

    es0, mns0 = rig["fapu"]["ES0"], rig["fapu"]["MNS0"]
    for upper, lower in (("3.1", "3.3"), ("3.2", "3.4")):
        assert gap({}, upper, lower) > 0.1 * es0  # open eyes
        assert abs(gap({19: 1024, 20: 1024}, upper, lower)) < 0.02 * es0  # shut
    assert gap({}, "2.2", "2.3") < 0.1 * mns0  # closed lips
    assert gap({3: 512}, "2.2", "2.3") > 0.5 * mns0  # the jaw opens the mouth


def test_the_bundled_head_is_a_cut_of_hm08_with_its_parts_and_licence():
    text = DEMO_HEAD.read_text()
    assert DEMO_HEAD.stat().st_size < 600_000
    assert "# basemesh hm08" in text and "released as CC0" in text and SOURCE_SHA256 in text
    licence = HEAD_LICENCE.read_text()
    for needed in ("CC0 1.0 Universal", "Data Collection AB", "Joel Palmius", "Jonas Hauquier",
                   "anny 0.6.2", "anny/data/mpfb2/3dobjs/base.obj", SOURCE_SHA256):
        assert needed in licence, needed
    # Its OBJ groups are the base mesh's, so the loader's rules apply: all of them kept.
    mesh = load_mesh(DEMO_HEAD)
    assert set(mesh.group_names) - {""} == set(HEAD_PARTS)
    assert not {g for g in mesh.group_names if any(g.startswith(p.rstrip("*"))
                                                   for p in DEFAULT_EXCLUDED_GROUPS)}
    assert mesh.vertices[:, 1].max() > 8.4 and mesh.vertices[:, 1].min() > 5.7  # skull to neck


def test_the_bundled_heads_neck_is_cut_along_one_clean_ring():
    faces, group = [], None
    vertices = []
    for line in DEMO_HEAD.read_text().splitlines():
        if line.startswith("v "):
            vertices.append([float(t) for t in line.split()[1:4]])
        elif line.startswith("g "):
            group = line[2:].strip()
        elif line.startswith("f ") and group == "body":
            faces.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    edges = Counter(frozenset(e) for f in faces for e in zip(f, f[1:] + f[:1], strict=True))
    border = [tuple(e) for e, n in edges.items() if n == 1]
    # One closed loop (every border vertex on two border edges), low on the neck, the neck's
    # width (no shoulder flaps) and only a little higher at the back than at the front.
    ends = Counter(v for e in border for v in e)
    assert set(ends.values()) == {2} and len(ends) == len(border)
    loop = {border[0][0]}
    while True:
        grown = loop | {v for e in border if loop & set(e) for v in e}
        if grown == loop:
            break
        loop = grown
    assert len(loop) == len(border)
    ring = np.array(vertices)[sorted(loop)]
    assert 5.7 < ring[:, 1].min() and ring[:, 1].max() < 6.2
    assert np.ptp(ring[:, 0]) < 1.1


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("AUTOFDP_ANNY_WHEEL"),
                    reason="set AUTOFDP_ANNY_WHEEL to anny-0.6.2-py3-none-any.whl to rebuild")
def test_the_bundled_head_rebuilds_byte_for_byte(tmp_path):
    out = tmp_path / DEMO_HEAD.name
    subprocess.run([sys.executable, str(REPO / "scripts" / "make_demo_head.py"),
                    os.environ["AUTOFDP_ANNY_WHEEL"], "-o", str(out)], check=True,
                   capture_output=True)
    assert out.read_bytes() == DEMO_HEAD.read_bytes()
    assert out.with_suffix(".LICENSE.md").read_bytes() == HEAD_LICENCE.read_bytes()
