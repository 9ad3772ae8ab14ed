"""The mouth's slit read from a probe across it (autofdp/label/lip_line.py)."""

from __future__ import annotations

import numpy as np

from autofdp.label import lip_line


def test_hull_gap_is_zero_on_a_convex_profile_and_deep_in_a_notch():
    s = np.linspace(-1.0, 1.0, 21)
    dome = 1.0 - s**2
    assert np.allclose(lip_line.upper_hull_gap(s, dome), 0.0, atol=1e-12)
    notch = dome - 0.3 * np.exp(-((s - 0.2) / 0.05) ** 2)
    gap = lip_line.upper_hull_gap(s, notch)
    assert np.argmax(gap) == np.argmin(np.abs(s - 0.2))
    assert gap.max() > 0.25


def test_probe_reads_the_slit_middle_and_its_lips_above_and_below():
    """A slit 0.04 wide at +0.02 across: the middle there, the inner edges on either side of
    it, the outer ones beyond them (positions in ES0 with es = 1)."""
    s = np.linspace(-0.1, 0.1, 41)
    gap = np.where(np.abs(s - 0.02) <= 0.02, 0.05, 0.0) + np.where(
        np.abs(s - 0.02) <= 0.03, 0.004, 0.0)
    probe = lip_line.read_probe(s, gap, 1.0)
    assert probe is not None
    assert abs(probe.centre - 0.02) <= 0.02
    upper, lower = probe.inner
    assert lower < probe.centre <= upper or lower <= probe.centre < upper
    assert probe.outer[0] >= upper and probe.outer[1] <= lower
    assert lip_line.read_probe(s, np.zeros_like(s), 1.0) is None  # no slit: no reading


def test_first_break_is_the_first_step_back_beyond_the_limit():
    """Steps forward and small steps back are no break; a miss after a hit is one."""
    assert lip_line.first_break(np.array([0.5, 0.45, 0.5, 0.3]), 0.25) is None
    assert lip_line.first_break(np.array([0.5, 0.0, 0.2, -0.3]), 0.25) == 1
    assert lip_line.first_break(np.array([0.5, 0.4, -np.inf, -np.inf]), 0.25) == 2


def test_jaw_front_is_below_the_upper_lip_within_its_depth_of_the_frontmost():
    """A profile like the Wuson bison's midline seen from in front (ES0): the muzzle (0.5),
    the gape (the rays go in), the lower jaw's front leaning forward to 0.36 and back, then
    the dewlap far behind: the jaw's front is the rays within JAW_FRONT_DEPTH of 0.36."""
    depths = np.array([0.53, -0.34, -0.13, 0.11, 0.28, 0.34, 0.36, 0.32, 0.28, 0.14, -0.6])
    assert lip_line.jaw_front(depths, 0.25) == (4, 8)
    # No break below the upper lip (a face's lower lip under its upper one): no jaw front.
    assert lip_line.jaw_front(np.array([0.5, 0.45, 0.4, 0.3]), 0.25) is None
    # Nothing hit below the break.
    assert lip_line.jaw_front(np.array([0.5, -np.inf, -np.inf]), 0.25) is None
