"""Reviewing a rig: ``autofdp review``.

- :mod:`autofdp.review.model`: ``ReviewModel`` (edits, undo/redo, save, the FAP preview
  through the animation's ``Deformer``; no GUI).
- :mod:`autofdp.review.controller`: the key bindings and ``ReviewController`` (keys and clicks
  to model calls; no GUI).
- :mod:`autofdp.review.view`: what is drawn and picked: marker sizes and colours, pixel rays,
  ``SurfacePicker``, ``face_view`` (the opening view on the head).
- :mod:`autofdp.review.x11`: the window title through Xlib, the display check.
- :mod:`autofdp.review.window`: ``ReviewWindow`` and ``run_review`` (the Open3D window).
- :mod:`autofdp.review.hint_picker`: ``HintPicker`` (the five hints clicked, in order, undo,
  the hint file; no GUI); :mod:`autofdp.review.hint_window`: ``HintWindow``, ``pick_hints``
  (``autofdp review MESH --hints hints.json``).
"""
