"""autofdp benchmarks: prints a table of measured figures; ``--json FILE`` writes them.

    python benchmarks/run.py [--json figures.json] [--quick]

Sections: labelling time per corpus mesh (target: ICT head <= 5 s), regions and FaceDefTables
(ICT <= 2 s, a 300k-vertex copy <= 20 s), deformation frames/s against the memory bound
(>= 2,000 frames/s, within 3x of the bound), the ARKit GLB export (seconds, MB) and rendering
at 640x480 (>= 25 frames/s), all on the real ICT rig. Speed targets live here, not in timed
tests. Needs ../shared for the corpus.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SHARED = HERE.parents[1] / "shared" / "corpus" / "meshes"
CORPUS = {
    "ict": SHARED / "ict_facekit" / "generic_neutral_mesh.obj",
    "canonical": SHARED / "mediapipe_canonical" / "canonical_face_model.obj",
    "lee_perry_smith": SHARED / "lee_perry_smith" / "LeePerrySmith.glb",
    "makehuman": SHARED / "makehuman_base" / "base.obj",
    "fixture": HERE.parent / "autofdp" / "data" / "demo" / "astronaut_face.obj",
}


def labelling() -> tuple[dict[str, float], dict]:
    """Seconds to load and label each mesh (best of 2), and the ICT mesh + rig for later."""
    from autofdp.io.mesh import load_mesh
    from autofdp.label.labeller import label_mesh

    figures: dict[str, float] = {}
    keep = {}
    for name, path in CORPUS.items():
        if not path.is_file():
            continue
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            mesh = load_mesh(path)
            rig = label_mesh(mesh)
            times.append(time.perf_counter() - t0)
        figures[f"label_{name}_s"] = min(times)
        figures[f"label_{name}_vertices"] = len(mesh.vertices)
        keep[name] = (mesh, rig)
    if "ict" in keep:
        # --auto-orient: the 24 axis orientations, then the turns that square the face up.
        from autofdp.label.labeller import LabelOptions

        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            label_mesh(keep["ict"][0], LabelOptions(auto_orient=True))
            times.append(time.perf_counter() - t0)
        figures["label_ict_auto_orient_s"] = min(times)
    return figures, keep


def animation_data_time(mesh, rig: dict) -> tuple[float, dict]:
    from autofdp.rig.assemble import animation_data

    t0 = time.perf_counter()
    data = animation_data(mesh.vertices, mesh.faces, rig)
    return time.perf_counter() - t0, {**rig, **data}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--quick", action="store_true", help="skip the subdivided ICT (~20 s)")
    args = parser.parse_args(argv)
    figures: dict[str, float | str] = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    }
    label_figures, labelled = labelling()
    figures.update(label_figures)

    if "ict" in labelled:
        mesh, rig = labelled["ict"]
        seconds, full = animation_data_time(mesh, rig)
        figures["regions_ict_real_rig_s"] = seconds
        import bench_animate

        figures.update({f"animate_{k}": v for k, v in bench_animate.run(mesh, full).items()})
        import bench_export

        figures.update({f"export_{k}": v for k, v in bench_export.run(mesh, full).items()})
        import bench_render

        figures.update({f"render_{k}": v for k, v in bench_render.run().items()})
        import bench_capture

        # capture: the ICT round trips and frames/s at 640x480 (target >= 30)
        for key, value in bench_capture.round_trip_figures(["ict"]).items():
            figures[f"capture_{key}"] = value
    import bench_regions

    # --quick: without the 420k-vertex subdivided ICT (~20 s)
    figures.update({f"regions_{k}": v for k, v in bench_regions.run(fine=not args.quick).items()})

    width = max(len(k) for k in figures)
    for key, value in figures.items():
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {shown}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
