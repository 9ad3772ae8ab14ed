"""Benchmark of ``autofdp export``: seconds and file size of the ARKit + viseme GLB.

    python benchmarks/bench_export.py MESH RIG      # or from benchmarks/run.py (the ICT rig)

Times (best of 3, in process, the mesh and rig already loaded): the 67 targets played through
the rig (:func:`autofdp.animate.targets.build_targets`), then the GLB with its normals
(:func:`autofdp.animate.gltf.build_target_glb`); sizes of the GLB with sparse morph targets
(what ``export`` writes) and with every vertex of every target (``sparse=False``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _best(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run(mesh, rig: dict) -> dict[str, float]:
    """Figures for one labelled mesh (``rig``: the rig file's dict, tables included)."""
    from autofdp.animate.gltf import build_target_glb
    from autofdp.animate.targets import build_targets

    targets_s, targets = _best(lambda: build_targets(mesh.vertices, rig))
    glb_s, data = _best(lambda: build_target_glb(mesh, targets.names, targets.displacements))
    dense = build_target_glb(mesh, targets.names, targets.displacements, sparse=False)
    return {"targets": float(len(targets.names)), "targets_s": targets_s, "glb_s": glb_s,
            "glb_mb": len(data) / 1e6, "glb_dense_mb": len(dense) / 1e6}


def main(argv: list[str]) -> int:
    from autofdp.workflow import load_mesh_and_rig

    mesh, rig = load_mesh_and_rig(Path(argv[0]), Path(argv[1]))
    for key, value in run(mesh, rig).items():
        print(f"export_{key:<14} {value:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
