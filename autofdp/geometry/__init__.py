"""Geometry on plain arrays, shared by every stage: normals, connected parts, geodesics.

- :mod:`autofdp.geometry.normals`: ``vertex_normals`` and ``NormalOperator`` (the same sum,
  precomputed for a renderer that needs normals every frame).
- :mod:`autofdp.geometry.components`: ``connected_parts`` (which part each vertex is on).
- :mod:`autofdp.geometry.geodesic`: ``GeodesicSolver`` (distances over the surface, with cuts).

Imports nothing of autofdp above :mod:`autofdp.errors`.
"""
