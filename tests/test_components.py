"""connected_parts: two separate triangles strips and a lone vertex, with and without a subset."""

import numpy as np

from autofdp.geometry.components import connected_parts


def test_parts_are_numbered_by_smallest_vertex_whatever_the_face_order():
    faces = np.array([[4, 5, 6], [0, 1, 2], [1, 2, 3]])
    labels = connected_parts(faces, 8)  # vertex 7 is on no triangle
    assert labels.tolist() == [0, 0, 0, 0, 1, 1, 1, 2]
    assert connected_parts(faces[::-1], 8).tolist() == labels.tolist()


def test_within_joins_only_edges_between_kept_vertices():
    faces = np.array([[0, 1, 2], [1, 2, 3]])
    within = np.array([True, False, True, True])
    # 0-2 (edge 2-0 of the first triangle) and 2-3 join; 1 is left on its own
    assert connected_parts(faces, 4, within=within).tolist() == [0, 1, 0, 0]
