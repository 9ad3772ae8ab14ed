"""The ear beside a broad neck (:func:`autofdp.label.head_points.ear_bump`).

The ear search looks at how far out sideways the head is on a grid of rays beside and behind
the eyes (rows up the head, columns forward). On a human head the ear is the outermost part;
on a whole animal's body the neck and shoulders reach farther out, below and behind the ears
(the Wuson bison: 1.36-1.5 ES0 against its ears' 1.28), and the ear is the bump that stands
out on its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from autofdp.label.head_points import EAR_DEPTH, ear_bump


def _side(ny: int = 40, nz: int = 50) -> np.ndarray:
    """A head's side 1.0 out (ES0) with an ear: a dome 0.3 high, rows 25-31, columns 30-36."""
    rows, cols = np.mgrid[0:ny, 0:nz]
    ear = 0.3 - 0.02 * ((rows - 28) ** 2 + (cols - 33) ** 2)
    return 1.0 + np.clip(ear, 0.0, None)


def test_the_outermost_part_is_the_ear_on_a_head():
    side = _side()
    bump = ear_bump(side)
    assert bump is not None and bump[28, 33] and bump.sum() < 30
    assert side[bump].min() >= side.max() - EAR_DEPTH


def test_the_ear_beside_a_broader_neck():
    """A neck rising toward the grid's lower back corner to 1.5 ES0 (beyond the ear's 1.3):
    the outermost part is the neck, reaching the grid's edges; the ear is found, not the neck
    (without the rule, the outermost part was taken: the bison's ears on its shoulders)."""
    side = _side()
    rows, cols = np.mgrid[0:40, 0:50]
    neck = 1.5 - 0.02 * (rows + cols)
    side = np.maximum(side, neck)
    assert side.max() > 1.45 and side[28, 33] == 1.3
    bump = ear_bump(side)
    assert bump is not None and bump[28, 33], "the ear"
    assert not bump[0, :].any() and not bump[:, 0].any(), "not the neck"


def test_no_bump_on_a_neck_alone():
    """Only a neck rising out of the grid's edges and a flat side: no ear."""
    rows, cols = np.mgrid[0:40, 0:50]
    side = np.maximum(1.0, 1.5 - 0.02 * (rows + cols))
    assert ear_bump(side) is None


def test_skull_points_on_a_whole_body_go_onto_the_head():
    """Rays that met a body's back beyond the head (its hump 4.2, its back end 6.4 ES0 from
    the pupils, ES0 = 1): 11.6 is missing (the head joins the body), 11.4 is the head's top
    straight above the ears (where the ray down at the ears' depth meets it)."""
    from autofdp.label.fdp_map import FdpEstimate
    from autofdp.label.head_points import _skull_on_head

    pupils = np.zeros(3)
    ears = {"10.1": FdpEstimate(np.array([1.2, 0.3, -1.0]), 0.35, "geometry"),
            "10.2": FdpEstimate(np.array([-1.2, 0.3, -1.2]), 0.35, "geometry")}
    casts = []

    def cast(origins, direction):
        casts.append(origins)
        return np.array([[0.0, 0.9, origins[0, 2]]]), np.zeros(1, bool)

    missing: dict[str, str] = {}
    vertices = np.array([[0.0, 1.5, -4.0], [0.0, -2.0, -6.4]])
    top, back = _skull_on_head(cast, np.array([[0.0, 1.1, -4.0]]), np.array([[0.0, 0.0, -6.4]]),
                               pupils, ears, missing, vertices, 1.0)
    assert np.isnan(back).all() and "joins a body" in missing["11.6"]
    assert top[0] == pytest.approx([0.0, 0.9, -1.1]) and "11.4" not in missing
    # A head whose points are on it is left alone (no ray cast).
    casts.clear()
    kept = _skull_on_head(cast, np.array([[0.0, 2.0, -1.2]]), np.array([[0.0, 0.0, -2.7]]),
                          pupils, ears, {}, vertices, 1.0)
    assert not casts and kept[0][0, 1] == 2.0 and kept[1][0, 2] == -2.7


def test_the_spine_pivot_without_ears_is_below_the_eyes():
    """A skull without ears (rays from the side meet nothing): 7.1 is 1.5 ES0 below the eyes
    and 1.3 ES0 behind the outer eye corners. The skull points' loop once reused the name of
    the labelled points, so the pivot was placed 1.5 ES0 below the frame's origin instead."""
    from autofdp.label.head_points import head_points

    centre, radius = np.array([0.0, 0.8, -1.2]), 1.3

    def cast(origins: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays against a sphere (the skull); sideways rays miss (no ears)."""
        d = direction / np.linalg.norm(direction)
        oc = origins - centre
        b = oc @ d
        disc = b ** 2 - ((oc ** 2).sum(1) - radius ** 2)
        t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
        hits = origins + t[:, None] * d
        if abs(d[0]) > 0.5:
            hits[:] = np.nan
        return hits, np.zeros(len(origins), bool)

    u, w = np.mgrid[0:40, 0:80]
    theta, phi = np.pi * (u.ravel() + 0.5) / 40, 2 * np.pi * w.ravel() / 80
    v = centre + radius * np.stack(
        [np.sin(theta) * np.cos(phi), np.cos(theta), np.sin(theta) * np.sin(phi)], axis=1)
    eyes = {"3.5": np.array([0.5, 0.9, 0.0]), "3.6": np.array([-0.5, 0.9, 0.0]),
            "3.7": np.array([0.8, 0.9, 0.0])}
    found, missing = head_points(v, np.zeros(len(v), bool), eyes, 1.0, cast)
    assert "10.5" in missing and "11.4" in found
    assert found["7.1"].point == pytest.approx([0.0, 0.9 - 1.5, -1.3])
