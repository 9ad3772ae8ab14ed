"""Labelling: a mesh -> its MPEG-4 feature points, face frame and FAPU.

``label_mesh(mesh, LabelOptions) -> rig dict`` is the entry point (re-exported here from
:mod:`autofdp.label.labeller`, which only calls the stages below, in this order):

- :mod:`autofdp.label.scene`: ``LabelScene`` (the oriented surface, its renderer, caster, parts).
- :mod:`autofdp.label.orient`: the 24 axis orientations (``--auto-orient``), the face in a view.
- :mod:`autofdp.label.frontal`: the camera turned until it sees the face head-on.
- :mod:`autofdp.label.views`: landmarks in the seven views around it.
- :mod:`autofdp.label.backproject`: landmarks of several views -> surface points, consensus.
- :mod:`autofdp.label.eyes`: open, shut or surfaced-over eyes (when to estimate the pupils).
- :mod:`autofdp.label.fdp_map`: landmarks -> FDPs (``autofdp/data/fdp_landmarks.csv``), why an
  FDP is missing.
- :mod:`autofdp.label.refine`: the geometry where it is sharper (nose tip, 9.15, jaw, chin),
  with :mod:`autofdp.label.openings` (eye and lip openings) and :mod:`autofdp.label.lips` (the
  lip slit or valley).
- :mod:`autofdp.label.head_points`: ears, skull, the head pivot.
- :mod:`autofdp.label.mouth`: what is behind the lips, the tongue points.
- :mod:`autofdp.label.to_rig`: each FDP's vertex, the rig dict in mesh coordinates.
"""

from autofdp.label.labeller import LabelOptions, label_mesh

__all__ = ["LabelOptions", "label_mesh"]
