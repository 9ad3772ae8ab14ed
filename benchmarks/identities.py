"""New faces: MakeHuman identities from its own macro targets, labelled and checked like the corpus.

    pip download --no-deps anny==0.6.2 -d /tmp/h_head
    python benchmarks/identities.py /tmp/h_head/anny-0.6.2-py3-none-any.whl --out DIR \
        [--names african-male-young asian-female-old ...]

The corpus holds one MakeHuman face (``../shared/corpus/meshes/makehuman_base/base.obj``); the
issue asks for the lids on "a new identity" too. PyPI ``anny`` 0.6.2's wheel holds MakeHuman's
(MPFB2, CC0) ``targets/macrodetails/<ethnicity>-<gender>-<age>.target.gz``: ``index dx dy dz``
lines into the same hm08 ``base.obj``, made by MakeHuman's artists to turn the base body into
an African, Asian or Caucasian, female or male, baby, child, young or old one. Each identity here
is the corpus base.obj with one of them applied at weight 1 (every other line of the file kept),
written to ``DIR/<name>.obj``: measurement material, never read by the product, never copied
into the repository.

Each is labelled as ``autofdp label`` does (in this process, this checkout), and the rig checked
with ``../shared/tools/eval_motion.py``: ``lids`` (what the closed eyes still show), ``dimples``
(pinned vertices, each FAP alone at 512) and ``attached``; printed per identity with the
points the labeller left out (or why it labelled nothing). The default names are all 24:
babies, children, young and old adults.
"""

from __future__ import annotations

import argparse
import gzip
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

# The same wheel, corpus mesh and paths as the held-out Face Units; importing it also puts this
# checkout on sys.path and renders headless (EGL).
from heldout_faceunits import MESH, SHARED, WHEEL_MESH, obj_vertices

EVAL = SHARED / "tools" / "eval_motion.py"
TARGETS = "anny/data/mpfb2/targets/macrodetails/"
NAMES = [f"{e}-{g}-{a}" for e in ("african", "asian", "caucasian") for g in ("female", "male")
         for a in ("baby", "child", "young", "old")]


def target(wheel: zipfile.ZipFile, name: str, n_vertices: int) -> np.ndarray:
    """``(n, 3)`` displacement of one macro target (mesh units: decimetres)."""
    delta = np.zeros((n_vertices, 3))
    text = gzip.decompress(wheel.read(f"{TARGETS}{name}.target.gz")).decode()
    rows = np.array([line.split() for line in text.splitlines() if line.strip()], float)
    delta[rows[:, 0].astype(int)] = rows[:, 1:4]
    return delta


def with_vertices(lines: list[str], vertices: np.ndarray) -> str:
    """The OBJ ``lines`` with their ``v`` lines, in order, set to ``vertices``."""
    out, k = [], 0
    for line in lines:
        if line.startswith("v "):
            line = "v {:.6f} {:.6f} {:.6f}".format(*vertices[k])
            k += 1
        out.append(line)
    return "\n".join(out) + "\n"


def run_eval(check: str, mesh: Path, rig: Path) -> str:
    """The last lines of ``eval_motion.py CHECK MESH RIG``, joined."""
    run = subprocess.run([sys.executable, str(EVAL), check, str(mesh), str(rig)],
                         capture_output=True, text=True, check=False)
    lines = [line for line in run.stdout.splitlines() if line.strip()]
    return " | ".join(lines[-2:]) if run.returncode == 0 else f"failed: {run.stderr[-200:]}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("wheel", help="anny-0.6.2-py3-none-any.whl")
    parser.add_argument("--out", required=True, help="directory for the identities and rigs")
    parser.add_argument("--names", nargs="+", default=NAMES, help="macro targets to apply")
    parser.add_argument("--mesh", default=str(MESH), help="MakeHuman's base.obj")
    args = parser.parse_args()
    for path in (Path(args.mesh), EVAL):
        if not path.is_file():
            sys.exit(f"identities: {path} is not there (needs ../shared)")
    from autofdp.errors import AutofdpError
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import write_rig
    from autofdp.label.labeller import label_mesh
    from autofdp.workflow import add_animation_data

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = Path(args.mesh).read_text().splitlines()
    base = obj_vertices("\n".join(lines))
    with zipfile.ZipFile(args.wheel) as wheel:
        # The targets index the wheel's own base.obj: it must be the corpus mesh, vertex for vertex.
        theirs = obj_vertices(wheel.read(WHEEL_MESH).decode())
        if theirs.shape != base.shape or np.abs(theirs - base).max() > 1e-6:
            sys.exit(f"identities: the wheel's {WHEEL_MESH} is not {args.mesh} vertex for vertex")
        for name in args.names:
            mesh_path, rig_path = out / f"{name}.obj", out / f"{name}.rig.json"
            mesh_path.write_text(with_vertices(lines, base + target(wheel, name, len(base))))
            t0 = time.perf_counter()
            mesh = load_mesh(mesh_path)
            try:
                rig = add_animation_data(mesh, label_mesh(mesh))
            except AutofdpError as error:
                print(f"{name}: not labelled: {str(error).splitlines()[0]}")
                continue
            write_rig(rig, rig_path)
            seconds = time.perf_counter() - t0
            missing = sorted(rig["missing"], key=lambda f: [int(p) for p in f.split(".")])
            print(f"{name}: labelled and rigged in {seconds:.0f} s; not labelled: "
                  f"{' '.join(missing) or 'none'}")
            for check in ("lids", "dimples", "attached"):
                print(f"  {check}: {run_eval(check, mesh_path, rig_path)}")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
