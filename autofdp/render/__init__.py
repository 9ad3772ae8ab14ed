"""Pictures of a mesh: the headless renderer, exact ray casting, the labelling pictures.

- :mod:`autofdp.render.renderer`: ``Renderer`` (pyrender through EGL), ``Camera``,
  ``look_at``, ``framing_camera``.
- :mod:`autofdp.render.raycast`: ``RayCaster`` (Open3D), the surface under a pixel.
- :mod:`autofdp.render.overview`: ``draw_overview`` (every FDP marked and numbered).
- :mod:`autofdp.render.region_picture`: ``render_regions`` (the influence regions).

Below everything that labels or animates; above :mod:`autofdp.io`.
"""
