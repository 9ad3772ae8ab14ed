"""Labelling: a mesh -> its MPEG-4 feature points, face frame and FAPU.

- :mod:`autofdp.label.labeller`: ``label_mesh(mesh, LabelOptions)`` -> the rig's labels
  (orientation search, frontalisation, the seven views, assembly).
- :mod:`autofdp.label.scene`: ``LabelScene`` (the surface the labeller works on, its parts).
- :mod:`autofdp.label.backproject`: landmarks of several views -> surface points.
- :mod:`autofdp.label.fdp_map`: landmarks -> FDPs (``autofdp/data/fdp_landmarks.csv``).
- :mod:`autofdp.label.refine`: the geometry where it is sharper (openings, lips, chin).
- :mod:`autofdp.label.head_points`: ears, skull, the head pivot.
- :mod:`autofdp.label.mouth`: the tongue points.
"""
