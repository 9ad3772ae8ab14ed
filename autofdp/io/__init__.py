"""Files in and out: the user's mesh, the rig file, outputs that never half-exist.

- :mod:`autofdp.io.mesh`: ``load_mesh`` -> ``FaceMesh`` (file-order vertices, the seam-split
  render mesh, the texture), ``check_surface`` (soups welded, duplicates dropped),
  ``input_files`` (every file loading reads); the names below re-exported from it. Loading is
  split by concept: :mod:`autofdp.io.formats` (the formats, what a reader returns),
  :mod:`autofdp.io.obj` (the OBJ/MTL reader), :mod:`autofdp.io.trimesh_reader` (PLY, STL, OFF,
  glTF), :mod:`autofdp.io.texture` (texture discovery, the v flip), :mod:`autofdp.io.surface`
  (``check_surface``, ``SurfaceCheck``), :mod:`autofdp.io.orientation`
  (``orientation_matrix``, ``axis_orientations``).
- :mod:`autofdp.io.rigfile`: ``read_rig``, ``write_rig``, ``validate_rig``,
  ``check_mesh_matches``, ``topology_sha256``.
- :mod:`autofdp.io.output`: ``write_atomic``, ``staged_dir``, ``StagedOutputs``,
  ``check_output_paths``.

Imports nothing above :mod:`autofdp.errors` and :mod:`autofdp.resources`.
"""
