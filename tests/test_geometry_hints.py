"""Five hints from the shape (autofdp/label/geometry_hints.py), on synthetic heads.

The heads are spheres with a face pushed into them (two sockets, a mouth groove, a nose),
turned and moved so that nothing lines up with the file's axes: the plane of symmetry, the
facing direction and the face's own left and right must come from the shape alone.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from autofdp.geometry.normals import vertex_normals
from autofdp.label import geometry_hints as gh
from autofdp.render.raycast import SurfaceCaster
from autofdp.render.shading import ambient_occlusion

#: Face frame of the synthetic head: x the face's left, y up, z the way it looks.
EYES = np.array([[-0.4, 0.3, 0.87], [0.4, 0.3, 0.87]])  # right, left (directions)
NOSE = np.array([0.0, -0.05, 1.0])
MOUTH = np.array([0.0, -0.7, 0.72])


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _bump(directions, centre, width, height, stretch=(1.0, 1.0, 1.0)):
    """A Gaussian bump (height < 0: a dent) on the unit sphere's ``directions (n, 3)``."""
    d = (directions - _unit(centre)) / np.asarray(stretch)
    return height * np.exp(-np.sum(d**2, axis=1) / (2 * width**2))


SOCKET_WIDTH, SOCKET_DEPTH, NOSE_HEIGHT = 0.1, 0.3, 0.12


def _made(direction: np.ndarray) -> np.ndarray:
    """The surface point of the head (face frame) in ``direction``, found on the mesh."""
    vertices, _ = _head()
    d = np.asarray(trimesh.creation.icosphere(subdivisions=4).vertices)  # before the shaping
    return vertices[np.argmax(d @ _unit(direction))]


def _head(face: bool = True, subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A sphere (radius 1, face frame) with sockets, a mouth groove and a nose on it."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    d = np.asarray(sphere.vertices, float)
    # An egg, narrower than tall, fuller at the back and the top: x = 0 is its only mirror.
    r = 1.0 - 0.12 * d[:, 2] + 0.08 * d[:, 1]
    if face:
        for eye in EYES:
            r += _bump(d, eye, SOCKET_WIDTH, -SOCKET_DEPTH)
        r += _bump(d, NOSE, 0.1, NOSE_HEIGHT)
        r += _bump(d, MOUTH, 0.05, -0.2, stretch=(4.0, 1.0, 1.0))  # wide: a slit
    return d * r[:, None] * np.array([0.85, 1.1, 1.0]), np.asarray(sphere.faces, np.int64)


#: Where the heads are put: turned about a slanted axis, moved off the origin.
TURN = Rotation.from_rotvec([0.5, -1.1, 0.7]).as_matrix()
SHIFT = np.array([3.0, -1.0, 2.0])


def _placed(points):
    return np.asarray(points) @ TURN.T + SHIFT


def test_symmetry_plane_of_a_turned_mirrored_head():
    """The plane found is the face's x = 0, turned and moved (within a degree and 1 % of the
    head's size: the ICP's matches are to the nearest sample, spaced about 4 % apart)."""
    vertices, faces = _head()
    plane = gh.symmetry_plane(_placed(vertices), faces)
    normal = TURN @ np.array([1.0, 0.0, 0.0])
    assert abs(plane.normal @ normal) > np.cos(np.radians(1.0))
    assert abs(plane.signed(SHIFT[None])[0]) < 0.01 * 2
    assert plane.gap < 0.01


def test_symmetry_plane_refuses_a_lopsided_candidate():
    """Started square to the face's y axis (not a mirror plane of the face), the ICP's gap
    stays large: the candidates are ranked by it, so the true plane wins."""
    vertices, faces = _head()
    samples = gh.surface_samples(vertices, faces)
    from scipy.spatial import cKDTree

    tree = cKDTree(samples)
    wrong = gh.refine_plane(samples, gh.Plane(np.array([0.0, 1.0, 0.0]), 0.0), tree,
                            iterations=0)
    right = gh.refine_plane(samples, gh.Plane(np.array([1.0, 0.0, 0.0]), 0.0), tree)
    assert right.gap < 0.2 * wrong.gap


def test_nose_tip_of_a_sphere_with_a_bump():
    vertices, _ = _head()
    plane = gh.Plane(np.array([1.0, 0.0, 0.0]), 0.0)
    layout = gh.FaceLayout(up=np.array([0.0, 1.0, 0.0]), forward=np.array([0.0, 0.0, 1.0]),
                           left=np.array([1.0, 0.0, 0.0]))
    tip = gh.nose_tip(vertices, plane, layout, EYES, MOUTH[None].repeat(2, 0))
    expected = _made(NOSE)
    assert np.linalg.norm(tip - expected) < 0.05  # the bump's apex, to a vertex's spacing


def test_mouth_corners_are_the_slit_ends_mirrored():
    x = np.linspace(-0.3, 0.32, 32)  # a slit, a little lopsided
    points = np.stack([x, -0.6 + 0.02 * np.cos(9 * x), np.full_like(x, 0.8)], axis=1)
    cluster = gh.Cluster(np.arange(len(x)), points.mean(axis=0), 0.5)
    corners = gh.mouth_corners(points, cluster, gh.Plane(np.array([1.0, 0.0, 0.0]), 0.0))
    assert corners[0, 0] == pytest.approx(-corners[1, 0])
    assert 0.27 < corners[1, 0] < 0.32 and corners[0, 0] < 0


@pytest.fixture(scope="module")
def turned_head():
    vertices, faces = _head()
    placed = _placed(vertices)
    return placed, faces, ambient_occlusion(placed, faces)


def test_five_points_of_a_turned_head_from_its_shape(turned_head):
    """Eyes in their sockets (right and left the face's own), the nose's apex, the mouth's ends.

    The eyes within 0.25 eye distances of the sockets' bottoms: inside the dents (0.35 eye
    distances in radius at two widths); the occlusion darkens their upper, outer walls more
    than their bottoms, which pulls the found middles up and out by 0.2."""
    vertices, faces, openness = turned_head
    found = gh.geometric_hint_candidates(vertices, faces, vertex_normals(vertices, faces),
                                         openness, SurfaceCaster(vertices, faces))
    assert found, "no face found on the synthetic head"
    hints = found[0]
    to_face = (np.stack([hints[n] for n in gh.HINT_ORDER]) - SHIFT) @ TURN
    es = np.linalg.norm(to_face[1] - to_face[0])
    eyes_made = np.stack([_made(e) for e in EYES])
    assert np.linalg.norm(to_face[:2] - eyes_made, axis=1).max() < 0.25 * es, to_face[:2]
    assert np.linalg.norm(to_face[2] - _made(NOSE)) < 0.1 * es
    assert to_face[3, 0] < -0.1 < 0.1 < to_face[4, 0]  # the face's right, then its left
    # At the slit's height (its ends curve down with the egg: 0.17 eye distances).
    assert np.all(np.abs(to_face[3:, 1] - _made(MOUTH)[1]) < 0.2 * es)


def test_no_face_on_a_plain_sphere():
    """No sockets, no mouth: nothing to call a face (the labeller then says no face found)."""
    vertices, faces = _head(face=False, subdivisions=3)
    placed = _placed(vertices)
    found = gh.geometric_hint_candidates(placed, faces, vertex_normals(placed, faces),
                                         ambient_occlusion(placed, faces),
                                         SurfaceCaster(placed, faces))
    assert found == []


def _cluster(points):
    points = np.asarray(points, float)
    return points, gh.Cluster(np.arange(len(points)), points.mean(axis=0), 0.5)


def test_pocket_pairs_mirror_unevenly_cut_pockets_and_nothing_else():
    """Two pockets cut unevenly by the threshold (one's mirror image overlaps the other, the
    centroids do not mirror) pair; a lone dent, a one-vertex speck and a cluster crossing the
    plane do not."""
    plane = gh.Plane(np.array([1.0, 0.0, 0.0]), 0.0)
    grid = np.array([[x, y, 0.0] for x in (0.2, 0.25, 0.3) for y in (0.0, 0.05, 0.1)])
    right = grid * [-1, 1, 1]  # the full pocket on the face's right
    left = grid[grid[:, 1] < 0.08]  # its mirror, missing its top row
    lone = grid + [0.0, 1.0, 0.0]  # no mirror partner
    speck = np.array([[-0.2, 1.0, 0.0]])  # mirrors `lone` but is one vertex
    crossing = np.array([[x, -0.5, 0.0] for x in (-0.1, 0.0, 0.1)])
    parts = [right, left, lone, speck, crossing]
    vertices = np.vstack(parts)
    starts = np.cumsum([0] + [len(p) for p in parts])
    clusters = [gh.Cluster(np.arange(a, b), vertices[a:b].mean(axis=0), 0.5)
                for a, b in zip(starts[:-1], starts[1:], strict=True)]
    assert gh.pocket_pairs(vertices, clusters, plane, es=1.0) == [(0, 1)]
    assert gh.pocket_pairs(vertices, clusters, plane, es=1.0, exclude=(1,)) == []


def test_pocket_corners_are_the_pockets_bottom_back_ends_mirrored():
    """A pocket's corner is its vertex farthest down and back (the slit's end under the
    upper lip); the two corners mirror each other across the plane."""
    plane = gh.Plane(np.array([1.0, 0.0, 0.0]), 0.0)
    layout = gh.FaceLayout(up=np.array([0.0, 1.0, 0.0]), forward=np.array([0.0, 0.0, 1.0]),
                           left=np.array([1.0, 0.0, 0.0]))
    # A triangular pocket on the side of a snout: its bottom runs forward from the corner.
    pocket = np.array([[0.30, -0.50, 0.40], [0.28, -0.52, 0.60], [0.32, -0.30, 0.38],
                       [0.30, -0.40, 0.50]])
    right, a = _cluster(pocket * [-1, 1, 1])
    left, b = _cluster(pocket[[0, 2, 3]] + [0.01, 0.0, 0.0])  # cut unevenly, a little off
    vertices = np.vstack([right, left])
    b = gh.Cluster(b.vertices + len(right), b.centroid, b.darkness)
    corners = gh.pocket_corners(vertices, (b, a), plane, layout)
    assert corners[0, 0] < 0 < corners[1, 0]
    assert corners[0, 0] == pytest.approx(-corners[1, 0])
    # The right pocket's bottom-back vertex (-0.30, -0.50, 0.40), averaged with the left's
    # (0.31, -0.50, 0.40) mirrored; not the lowest vertex (-0.28, -0.52, 0.60), in front.
    assert corners[0] == pytest.approx([-0.305, -0.50, 0.40])


def test_a_snout_gape_behind_the_nose_tip_is_a_mouth_and_a_neck_crease_is_not():
    """Mouth corners behind the nose tip at about its height are a snout's gape (the bison's:
    0.29 ES below the tip, 1.03 behind it); below it by more than GAPE_DROP they are not (the
    goat's neck crease, 1.1-1.4 below), nor in front of it."""
    layout = gh.FaceLayout(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                           np.array([1.0, 0.0, 0.0]))
    tip = np.array([0.0, 0.0, 1.0])
    assert gh._snout_gape(tip, np.array([0.0, -0.29, 1.0 - 1.03]), layout, 1.0)
    assert not gh._snout_gape(tip, np.array([0.0, -1.1, 1.0 - 0.3]), layout, 1.0)
    assert not gh._snout_gape(tip, np.array([0.0, -0.2, 1.2]), layout, 1.0)
