"""Reviewing a rig: ``autofdp review``.

- :mod:`autofdp.review.model`: ``ReviewModel`` (edits, undo/redo, save; no GUI).
- :mod:`autofdp.review.window`: ``run_review`` (the Open3D window over the model).
"""
