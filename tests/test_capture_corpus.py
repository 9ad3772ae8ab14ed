"""Capture round trip on a corpus head: render known FAPs with autofdp's animate, capture them.

The ICT FaceKit head, labelled, plays ``fixtures/capture_clips.py``'s sides clip (one event at a
time) at 640 x 480, its eyeballs with a drawn iris (``capture_clips.render_clip``); the capture
must give each event on its own side and sign, the head's angles, the jaw and not the jaw
while the head turns, the smile, the brows, the outer brows not tilted by the turn, and the lids
(r 0.8). The figures for motion no one
here made (the corpus clip, three meshes) are ``benchmarks/bench_capture.py``'s.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from tests.conftest import REPO, labelled, needs_shared

sys.path.insert(0, str(REPO / "fixtures"))

pytestmark = needs_shared


@pytest.fixture(scope="module")
def ict_sides(tmp_path_factory):
    import capture_clips

    from autofdp.capture.take import capture_video
    from autofdp.workflow import add_animation_data

    mesh, labels = labelled("ict")
    rig = add_animation_data(mesh, dict(labels))
    stream = capture_clips.sides_stream()
    # drawn irises: the corpus eyeballs are plain, and the iris model reads a blink off the iris
    video = capture_clips.render_clip(mesh, rig, stream,
                                      tmp_path_factory.mktemp("capture") / "sides.mp4")
    return stream, capture_video(video).stream


def _r(a, b):
    return float(np.corrcoef(a, b)[0, 1])


def _event(name):
    import capture_clips

    for event, start, n in capture_clips.sides_events():
        if event == name:
            return slice(start, start + n)
    raise KeyError(name)


def test_head_yaw_pitch_roll(ict_sides):
    truth, take = ict_sides
    for fap in (48, 49, 50):
        assert _r(take.values[:, fap], truth.values[:, fap]) > 0.9, fap
    # yaw to the face's own left is positive, its peak (17 deg) within 30 %
    yaw = take.values[_event("head yaw left"), 49]
    assert abs(yaw.max() - 30000) < 0.3 * 30000
    assert take.values[_event("head pitch down"), 48].max() > 0.5 * 20000  # down is positive


def test_turning_the_head_does_not_open_the_jaw(ict_sides):
    truth, take = ict_sides
    jaw_peak = take.values[_event("jaw"), 3].max()
    assert _r(take.values[:, 3], truth.values[:, 3]) > 0.8
    for turn in ("head yaw left", "head pitch down", "head roll"):
        assert take.values[_event(turn), 3].max() < 0.25 * jaw_peak, turn


def test_smile_and_brows(ict_sides):
    truth, take = ict_sides
    for fap in (12, 59, 31, 32, 33, 34, 35, 36):
        assert _r(take.values[:, fap], truth.values[:, fap]) > 0.7, fap
    # the left smile and the left brow are read on the face's left
    assert take.values[_event("left smile"), 12].max() > 2 * take.values[_event("left smile"),
                                                                         13].max()
    left_brow = _event("left brow")
    # the model couples the brows: the left one reads higher, not alone
    assert take.values[left_brow, 31].max() > take.values[left_brow, 32].max()


def test_turning_the_head_does_not_tilt_the_outer_brows(ict_sides):
    # in a head turn the near side's outer brow read higher than the far side's (|35 - 36| up
    # to 16 on this clip while the brows rest, a sixth of the brows' raise of 102);
    # turn_balanced takes out what follows the yaw (3 left): a tenth of the raise is the bound
    _, take = ict_sides
    raise_peak = take.values[_event("brows"), 35:37].max()
    turn = _event("head yaw left")
    assert np.abs(take.values[turn, 35] - take.values[turn, 36]).max() < 0.1 * raise_peak


def test_blinks_on_their_own_side(ict_sides):
    _, take = ict_sides
    left, right = _event("left blink"), _event("right blink")
    assert take.values[left, 19].max() > take.values[left, 20].max()
    assert take.values[right, 20].max() > take.values[right, 19].max()


def test_lids_correlate(ict_sides):
    # the iris model's contour alone read 0.59 / 0.68 (a shut lid half open again); averaged
    # with the share of the iris the lids cover (autofdp/capture/iris_shade.py) 0.92 / 0.94
    # on the current rig
    truth, take = ict_sides
    for fap in (19, 20):
        assert _r(take.values[:, fap], truth.values[:, fap]) > 0.8


def test_the_videos_draw_brows_on_the_brows():
    # The corpus heads are bald skin; the round-trip videos draw brows along the rig's brow
    # points, as a camera sees a performer's (on the bald heads the landmark model moved a brow
    # as one piece with the inner brow). The drawn brow covers each brow point and none of the
    # eye's points below it.
    import capture_clips

    mesh, labels = labelled("ict")
    vertices = np.asarray(mesh.vertices, float)
    mask = capture_clips.brow_mask(vertices, labels)
    fdp = labels["fdp"]
    for brow in ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6"):
        assert mask[fdp[brow]["vertex"]], brow
    for eye in ("3.1", "3.2", "3.5", "3.6", "3.7", "3.8", "3.11", "3.12"):
        assert not mask[fdp[eye]["vertex"]], eye
    # a brow's band, not the forehead: a few hundred of ICT's 26,719 vertices
    assert 0 < mask.sum() < 0.05 * len(vertices)
