"""The rig: what each FAP moves, from the labelled FDPs.

- :mod:`autofdp.geometry.geodesic`: ``GeodesicSolver`` (distances over the surface, with cuts).
- :mod:`autofdp.rig.regions`: ``RegionBuilder``, ``animation_data`` (influence regions,
  lip and eyelid barriers, FaceDefTables and rotations, serialised into the rig).
- :mod:`autofdp.rig.facedeftable`: the paper's per-vertex motion factors.
- :mod:`autofdp.rig.rotations`: eyeballs, head and jaw as rotations.
"""
