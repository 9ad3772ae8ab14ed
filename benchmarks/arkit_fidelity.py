"""How close are the exported ARKit targets of a labelled ICT head to ICT's artists' shapes?

    python benchmarks/arkit_fidelity.py [--rig ICT.rig.json] [--json out.json]

Without ``--rig`` the ICT head (``../shared/corpus/meshes/ict_facekit``) is labelled here first.
Each ARKit target is the rig playing ``autofdp/data/arkit.csv``'s FAP values for that shape at
weight 1 (exactly what ``autofdp export`` writes), with NO fitting; it is compared with the ICT
artists' shape of the same name (``../shared/corpus/ict_expressions``, measurement material the
product never reads): error = |target - artist| / |artist| over the skin and the eyeballs (the
components ``../shared/tools/eval_expressions.py`` scores). 100 % is what the neutral face
(doing nothing) scores.

Names: ICT's ``_L`` / ``_R`` are the face's own left / right, ARKit's Left / Right. ARKit's
browInnerUp and cheekPuff are both sides, while the development set holds only ICT's ``_L``
half: the artist's shape for them is ``_L`` plus its mirror image (``_L``'s displacement of each
vertex's mirror twin across the face's midplane, x negated in the rig's face frame), which is
ICT's ``_R`` as far as the head is symmetric (the mirror twins are reported: median and maximum
distance between a vertex's mirror image and its twin).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
SHARED = HERE.parents[1] / "shared"
MESH = SHARED / "corpus" / "meshes" / "ict_facekit" / "generic_neutral_mesh.obj"
NPZ = SHARED / "corpus" / "ict_expressions" / "ict_expressions.npz"
#: ICT shapes that are one side of an ARKit shape for both sides.
BOTH_SIDES = {"browInnerUp_L": "browInnerUp", "cheekPuff_L": "cheekPuff"}


def arkit_name(ict: str) -> str:
    """ICT FaceKit's name -> ARKit's: ``eyeBlink_L`` -> ``eyeBlinkLeft``."""
    if ict in BOTH_SIDES:
        return BOTH_SIDES[ict]
    return ict.replace("_L", "Left").replace("_R", "Right")


def scored_vertices(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Skin + the four eyeball shells, as ``eval_expressions.py`` selects them (bool, (n,))."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    graph = sp.coo_matrix((np.ones(faces.size), (faces.ravel(), np.roll(faces, 1, 1).ravel())),
                          shape=(n, n))
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label)
    skin = int(np.argmax(sizes))
    centres = np.array([vertices[label == c].mean(0) for c in range(len(sizes))])
    eyes = [c for c in np.argsort(-sizes) if c != skin and sizes[c] > 500
            and centres[c][1] > centres[skin][1]][:4]
    return np.isin(label, [skin] + eyes)


def mirrored(displacement: np.ndarray, vertices: np.ndarray, frame: dict
             ) -> tuple[np.ndarray, float, float]:
    """The mirror image of a one-sided shape, and the twins' median / max mismatch (mesh units)."""
    from scipy.spatial import cKDTree

    origin, x = np.asarray(frame["origin"]), np.asarray(frame["x"])
    reflect = np.eye(3) - 2 * np.outer(x, x)
    images = (vertices - origin) @ reflect + origin
    distance, twin = cKDTree(vertices).query(images)
    return displacement[twin] @ reflect, float(np.median(distance)), float(distance.max())


def main() -> None:
    from autofdp.animate.targets import build_targets
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import read_rig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", help="a rig of the ICT head (default: label it here)")
    parser.add_argument("--json", help="write the per-shape figures here")
    args = parser.parse_args()
    if not NPZ.is_file() or not MESH.is_file():
        sys.exit(f"needs the shared corpus at {SHARED}")
    mesh = load_mesh(MESH)
    if args.rig:
        rig = read_rig(args.rig)
    else:
        from autofdp.label.labeller import label_mesh
        from autofdp.workflow import add_animation_data

        t0 = time.perf_counter()
        rig = add_animation_data(mesh, label_mesh(mesh))
        print(f"labelled the ICT head in {time.perf_counter() - t0:.1f} s")
    targets = build_targets(mesh.vertices, rig, ("arkit",))
    by_name = dict(zip(targets.names, targets.displacements.astype(np.float64), strict=True))
    shapes = np.load(NPZ)
    scored = scored_vertices(mesh.vertices, mesh.faces)
    rows = []
    for ict in sorted(shapes.files):
        artist = shapes[ict].astype(np.float64)
        note = ""
        if ict in BOTH_SIDES:
            other, median, worst = mirrored(artist, mesh.vertices, rig["frame"])
            artist = artist + other
            note = (f"artist = {ict} + its mirror (twins {median:.2g} / {worst:.2g} "
                    "median / max apart)")
        name = arkit_name(ict)
        target, truth = by_name[name][scored].ravel(), artist[scored].ravel()
        error = np.linalg.norm(target - truth) / np.linalg.norm(truth)
        # Diagnostics, not used anywhere: how well the target's direction matches, and the error
        # it would have at the best single scale (what no choice of magnitude in arkit.csv could
        # beat with these FAPs on this rig) with that scale.
        cosine = target @ truth / (np.linalg.norm(target) * np.linalg.norm(truth))
        scale = target @ truth / (target @ target)
        rows.append({"ict": ict, "arkit": name, "error": float(error), "cosine": float(cosine),
                     "floor": float(np.sqrt(1 - cosine**2)), "best_scale": float(scale),
                     "note": note})
        print(f"{ict:18s} -> {name:20s} error {100 * error:6.1f} %   cosine {cosine:4.2f}, "
              f"at the best scale ({scale:4.2f}x) {100 * np.sqrt(1 - cosine**2):5.1f} %  {note}")
    errors = np.array([r["error"] for r in rows])
    print(f"{len(rows)} shapes: median {100 * np.median(errors):.1f} %, "
          f"max {100 * errors.max():.1f} % ({rows[int(np.argmax(errors))]['arkit']}); "
          f"target: median <= 60 %, every shape < 100 %; at each shape's best scale: median "
          f"{100 * np.median([r['floor'] for r in rows]):.1f} %")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
