"""Named blend-shape targets of a rigged face: ARKit's 52, the 15 Oculus visemes, the FAPs.

A target is the displacement of every vertex (file order, mesh units) from the neutral face
when one shape is at weight 1: the shape's FAP vector (``autofdp/data/arkit.csv``) played
through the rig by :class:`autofdp.animate.deform.Deformer`, rotations (jaw, eyeballs) included,
so a target is what the rig does, frozen into a morph target. The ``faps`` set is the GLB
animation's own: one target per translational FAP at value 1024 and the ``_sin`` / ``_vers``
pair of each rotation (:func:`autofdp.animate.gltf.build_morphs`).

Written as a GLB (:func:`autofdp.animate.gltf.build_target_glb`: names in
``mesh.extras.targetNames``, normals, the mesh's texture) or as one OBJ per target.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.animate.arkit import load_shapes
from autofdp.animate.deform import Deformer
from autofdp.animate.gltf import build_morphs
from autofdp.animate.objseq import format_obj, obj_topology
from autofdp.errors import AutofdpError

logger = logging.getLogger(__name__)

#: What ``--targets`` accepts, and the default.
TARGET_SETS = ("arkit", "visemes", "faps")
DEFAULT_SETS = ("arkit", "visemes")


@dataclass
class Targets:
    """Morph targets in file vertex order.

    Attributes
    ----------
    names : list of str
    displacements : (t, n, 3) float32
        Mesh units, per file vertex.
    """

    names: list[str]
    displacements: np.ndarray


def parse_sets(text: str) -> tuple[str, ...]:
    """``"arkit,visemes"`` -> ``("arkit", "visemes")``; unknown or repeated names are refused.

    Raises
    ------
    AutofdpError
        Naming the bad entry and what is accepted.
    """
    sets = tuple(part.strip().lower() for part in text.split(",") if part.strip())
    bad = [s for s in sets if s not in TARGET_SETS]
    if not sets or bad or len(set(sets)) != len(sets):
        raise AutofdpError(f"--targets {text!r}: give a comma-separated list of "
                           f"{', '.join(TARGET_SETS)} (each once)")
    return sets


def shape_values(sets: tuple[str, ...]) -> tuple[list[str], np.ndarray]:
    """Names and FAP vectors ``(t, 69)`` of the ``arkit`` and ``visemes`` shapes in ``sets``."""
    wanted = {"arkit": "arkit", "visemes": "oculus"}
    rows = [s for s in load_shapes() if any(s.set == wanted.get(k) for k in sets)]
    return [s.name for s in rows], np.stack([s.values for s in rows]) if rows else np.zeros(
        (0, 69))


def build_targets(neutral: np.ndarray, rig, sets: tuple[str, ...] = DEFAULT_SETS) -> Targets:
    """The targets of ``sets`` (in :data:`TARGET_SETS` order) for a rigged mesh.

    Parameters
    ----------
    neutral : (n, 3) float
        File-order neutral positions.
    rig : mapping
        The rig (its FaceDefTables and rotations).
    sets : tuple of str
        Any of :data:`TARGET_SETS`.
    """
    deformer = Deformer(neutral, rig)
    names: list[str] = []
    parts: list[np.ndarray] = []
    shaped = tuple(s for s in TARGET_SETS if s in sets and s != "faps")
    if shaped:
        shape_names, values = shape_values(shaped)
        moved = deformer.deform(values) - deformer.neutral[None]
        names += shape_names
        parts.append(moved.astype(np.float32))
    if "faps" in sets:
        morphs = build_morphs(deformer, np.zeros((1, 69)), np.arange(deformer.n))
        names += morphs.names
        parts.append(np.stack(morphs.targets).astype(np.float32))
    deltas = np.concatenate(parts)
    empty = [name for name, d in zip(names, deltas, strict=True) if not np.any(d)]
    if empty:
        logger.info("targets that move nothing on this rig: %s", ", ".join(empty))
    return Targets(names, deltas)


def write_obj_targets(folder: str | os.PathLike[str], mesh, neutral: np.ndarray,
                      targets: Targets) -> list[Path]:
    """One OBJ per target in ``folder`` (which exists): ``<name>.obj``, the file's faces and UVs.

    The caller stages the folder (:class:`autofdp.io.output.StagedOutputs`).
    """
    folder = Path(folder)
    uv_text, face_text = obj_topology(mesh)
    written = []
    for name, delta in zip(targets.names, targets.displacements, strict=True):
        path = folder / f"{name}.obj"
        path.write_text(format_obj(neutral + delta, uv_text, face_text, f"autofdp target {name}"),
                        encoding="utf-8")
        written.append(path)
    return written
