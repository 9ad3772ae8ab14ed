"""Animation: FAP streams -> moving meshes, and every output made from them.

- :mod:`autofdp.animate.fapfile`: ``read_fap``, ``write_fap``, ``FapStream``, ``fap_info``
  (gathered from :mod:`~autofdp.animate.fapstream`, the stream and its limits,
  :mod:`~autofdp.animate.fapread`, the reader, and :mod:`~autofdp.animate.fapwrite`, the
  writer and the summary).
- :mod:`autofdp.animate.highlevel`: FAP 1/2 (visemes, expressions) as low-level FAPs.
- :mod:`autofdp.animate.deform`: ``Deformer(neutral, rig)`` -> vertex positions per frame.
- :mod:`autofdp.animate.animation`: ``animate(mesh, rig, stream, video=..., glb=...)``.
- :mod:`autofdp.animate.video`, :mod:`~autofdp.animate.gltf`, :mod:`~autofdp.animate.objseq`,
  :mod:`~autofdp.animate.sheet`, :mod:`~autofdp.animate.player`: the outputs.
"""
