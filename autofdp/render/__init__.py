"""Pictures of a mesh: the headless renderer, exact ray casting, the labelling pictures.

- :mod:`autofdp.render.camera`: ``Camera`` (projection, pixel rays), ``look_at``,
  ``framing_camera``: plain numpy.
- :mod:`autofdp.render.renderer`: ``Renderer`` (one mesh redrawn with new vertices),
  ``VIDEO_SETTINGS``, the lights and materials.
- :mod:`autofdp.render.gl`: pyrender's GL internals as the renderer uses them: the EGL
  import and context lifetime, shaders with literal light loops, MSAA samples, FXAA.
- :mod:`autofdp.render.raycast`: ``SurfaceCaster`` (Open3D), the surface under a pixel.
- :mod:`autofdp.render.overview`: ``draw_overview`` (every FDP marked and numbered).
- :mod:`autofdp.render.region_picture`: ``render_regions`` (the influence regions).

Below everything that labels or animates; above :mod:`autofdp.io`.
"""
