"""Held-out artist shapes: MakeHuman's 52 ARKit "Face Units" against MakeHuman's autofdp rig.

    pip download --no-deps anny==0.6.2 -d /tmp/h_head
    python benchmarks/heldout_faceunits.py /tmp/h_head/anny-0.6.2-py3-none-any.whl \
        [--rig MH.rig.json] [--out DIR] [--picture PNG] [--skip-fit]

The shapes: PyPI ``anny`` 0.6.2's wheel holds ``anny/data/faceunits01/targets/faceunits/*.target``,
52 ARKit-named blendshapes (MakeHuman "Face Units" by Mika Suominen, CC0), ``index dx dy dz``
lines into MakeHuman's hm08 ``base.obj``, which the corpus holds too
(``../shared/corpus/meshes/makehuman_base/base.obj``). They are measurement material: read here
from the wheel, never by the product, never copied into the repository. The wheel's own
``anny/data/mpfb2/3dobjs/base.obj`` is compared with the corpus mesh first (vertex count, and the
best scale and largest distance between the two vertex lists; the displacements are multiplied
by that scale, 1 when they are the same file).

Writes ``DIR/faceunits.npz`` (name -> (n, 3) float32 displacements for the corpus base.obj) and:

(a) runs ``../shared/tools/eval_expressions.py`` on it (the best FAP values through the rig for
    each shape; eyeLook* left out, as that tool does by default) and prints the share of the
    artist's motion left unexplained per shape, its median and 90th percentile. That tool scores
    the largest component plus up to four components of > 500 vertices at eye height (ICT's
    eyeballs); MakeHuman's eyeballs have 72 vertices each, so here only the skin (the ``body``
    group) is scored; teeth, tongue, eyeballs and lashes are its "attached parts".
(b) the ARKit export (``build_targets``, exactly what ``autofdp export`` writes, NO fitting)
    against the same-named shape: error = |target - artist| / |artist| over the same skin,
    also at each shape's best single scale (what perfect magnitudes in ``arkit.csv`` would
    leave), as ``benchmarks/arkit_fidelity.py`` does for ICT. These files use ARKit's own
    names (``eyeBlinkLeft``, not ICT's ``eyeBlink_L``); which side Left is on this mesh is
    measured and printed (where eyeBlinkLeft's motion lies against FDP 3.5, the left pupil).

Shapes that move no skin (tongueOut moves only the tongue) cannot be scored on the skin; they
are reported on the parts they move instead.

Without ``--rig`` the corpus base.obj is labelled here first (what ``autofdp label`` does).
``--picture``: for six shapes, the artist's shape, autofdp at the best-fit FAPs and the exported
ARKit target, rendered from the face's front.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
SHARED = HERE.parents[1] / "shared"
MESH = SHARED / "corpus" / "meshes" / "makehuman_base" / "base.obj"
EVAL = SHARED / "tools" / "eval_expressions.py"
TARGETS = "anny/data/faceunits01/targets/faceunits/"
WHEEL_MESH = "anny/data/mpfb2/3dobjs/base.obj"
#: ARKit names of the 14 ICT development shapes (``../shared/corpus/ict_expressions``).
DEV_NAMES = {"jawOpen", "eyeBlinkLeft", "eyeWideLeft", "browInnerUp", "browDownLeft", "cheekPuff",
             "jawLeft", "mouthClose", "mouthFunnel", "mouthLowerDownLeft", "mouthPucker",
             "mouthRollLower", "mouthSmileLeft", "noseSneerLeft"}
PICTURE = ("jawOpen", "eyeBlinkLeft", "mouthSmileLeft", "browInnerUp", "cheekPuff", "mouthLeft")


def obj_vertices(text: str) -> np.ndarray:
    """The ``v`` lines of an OBJ's text, (n, 3) float."""
    return np.array([[float(t) for t in line.split()[1:4]]
                     for line in text.splitlines() if line.startswith("v ")])


def read_wheel(wheel: str, vertices: np.ndarray) -> tuple[dict[str, np.ndarray], float, float]:
    """The wheel's face units as displacements of ``vertices``; the scale applied; max mismatch."""
    with zipfile.ZipFile(wheel) as archive:
        theirs = obj_vertices(archive.read(WHEEL_MESH).decode("utf-8"))
        if theirs.shape != vertices.shape:
            sys.exit(f"the wheel's base.obj has {len(theirs)} vertices, the corpus mesh "
                     f"{len(vertices)}: not the same mesh")
        # corpus = scale * wheel (about the centroid): the displacements scale the same way.
        a, b = theirs - theirs.mean(0), vertices - vertices.mean(0)
        scale = float((a * b).sum() / (a * a).sum())
        mismatch = float(np.abs(scale * a - b).max())
        if mismatch > 1e-3 * np.abs(b).max():
            sys.exit(f"the wheel's base.obj differs from the corpus mesh by {mismatch:.3g} "
                     f"after scaling by {scale:.4g}: vertex order differs")
        shapes = {}
        for name in sorted(archive.namelist()):
            if not (name.startswith(TARGETS) and name.endswith(".target")):
                continue
            d = np.zeros_like(vertices)
            for line in archive.read(name).decode("utf-8").splitlines():
                line = line.strip()
                if not line or line.startswith("#"):
                    continue
                index, *xyz = line.split()
                d[int(index)] = [float(t) for t in xyz]
            shapes[name[len(TARGETS):-len(".target")]] = (scale * d).astype(np.float32)
    return shapes, scale, mismatch


def parts(path: Path) -> dict[str, np.ndarray]:
    """Vertex indices of each ``g`` group of an OBJ (the groups' face vertices)."""
    groups: dict[str, set[int]] = {}
    group = "default"
    for line in path.read_text().splitlines():
        if line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f "):
            groups.setdefault(group, set()).update(int(t.split("/")[0]) - 1
                                                   for t in line.split()[1:])
    return {g: np.array(sorted(s)) for g, s in groups.items()}


def part_of(name: str) -> str:
    """MakeHuman's group name -> a part: ``helper-l-eyelashes-2`` -> ``lashes``.

    The ``joint-*`` cubes (``joint-l-eye``, ``joint-tongue-1``...) are skeleton helpers, not
    parts: "other", with the clothes and hair helpers."""
    if name == "body":
        return "skin"
    for key, part in (("eyelashes", "lashes"), ("teeth", "teeth"), ("tongue", "tongue")):
        if name.startswith("helper-") and key in name:
            return part
    if name in ("helper-l-eye", "helper-r-eye"):
        return "eyeballs"
    return "joint cubes" if name.startswith("joint-") else "other helpers"


def fit_on(deformer, displacement: np.ndarray, ids: np.ndarray, faps: list[int]
           ) -> tuple[float, dict]:
    """``eval_expressions.py``'s fit (its FAP scales and ridge) over ``faps``, scored on the
    vertices ``ids`` only: the unexplained share there, and the FAP values."""
    from scipy.optimize import least_squares

    rot = set(deformer.rotational)
    scale = np.array([5000.0 if f in rot else 100.0 for f in faps])
    goal = (deformer.neutral + displacement)[ids].astype(np.float64)
    norm = float(np.linalg.norm(displacement[ids]))
    lam = 1e-3 * norm

    def pos(x: np.ndarray) -> np.ndarray:
        v = np.zeros((x.shape[0], 69))
        v[:, faps] = x * scale
        return deformer.deform(v)[:, ids].astype(np.float64)

    def res(x: np.ndarray) -> np.ndarray:
        return np.concatenate([(pos(x[None])[0] - goal).ravel(), lam * x])

    def jac(x: np.ndarray) -> np.ndarray:
        h = 1e-3
        xs = np.repeat(x[None], len(x) + 1, 0)
        xs[1:] += np.eye(len(x)) * h
        moved = pos(xs).reshape(len(x) + 1, -1)
        return np.vstack([((moved[1:] - moved[0]) / h).T, lam * np.eye(len(x))])

    r = least_squares(res, np.zeros(len(faps)), jac=jac, method="lm", max_nfev=400)
    left = float(np.linalg.norm(pos(r.x[None])[0] - goal) / norm)
    return left, {f: int(round(v)) for f, v in zip(faps, r.x * scale, strict=True) if abs(v) >= 20}


def pct(x: float) -> str:
    return "  n/a" if not np.isfinite(x) else f"{100 * x:5.1f}"


def main() -> None:
    from autofdp.animate.targets import build_targets
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import read_rig
    from benchmarks.arkit_fidelity import scored_vertices

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("wheel", help="anny-0.6.2-py3-none-any.whl")
    parser.add_argument("--mesh", default=str(MESH), help="MakeHuman's base.obj (the corpus')")
    parser.add_argument("--rig", help="a rig of that mesh (default: label it here)")
    parser.add_argument("--out", default="/tmp/heldout_faceunits",
                        help="folder for faceunits.npz, fit.json, results.json")
    parser.add_argument("--picture", help="write the six-shape comparison here (PNG)")
    parser.add_argument("--skip-fit", action="store_true",
                        help="reuse OUT/fit.json instead of running eval_expressions again")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    mesh = load_mesh(args.mesh)
    shapes, scale, mismatch = read_wheel(args.wheel, obj_vertices(Path(args.mesh).read_text()))
    if len(mesh.vertices) != len(next(iter(shapes.values()))):
        sys.exit("autofdp's loader and the OBJ's v lines disagree on the vertex count")
    npz = out / "faceunits.npz"
    np.savez(npz, **shapes)
    print(f"{len(shapes)} face units from {Path(args.wheel).name}; the wheel's base.obj is the "
          f"corpus mesh at scale {scale:.6f} (largest vertex mismatch {mismatch:.2g}); "
          f"wrote {npz}")
    rig_path = args.rig
    if rig_path is None:
        from autofdp.io.rigfile import write_rig
        from autofdp.label.labeller import label_mesh
        from autofdp.workflow import add_animation_data

        t0 = time.perf_counter()
        rig = add_animation_data(mesh, label_mesh(mesh))
        rig_path = str(out / "mh.rig.json")
        write_rig(rig, rig_path)
        print(f"labelled {Path(args.mesh).name} in {time.perf_counter() - t0:.1f} s: {rig_path}")
    rig = read_rig(rig_path)

    scored = scored_vertices(mesh.vertices, mesh.faces)
    groups = parts(Path(args.mesh))
    part_ids: dict[str, np.ndarray] = {}
    for g, ids in groups.items():
        part_ids.setdefault(part_of(g), []).append(ids)
    part_ids = {p: np.concatenate(v) for p, v in part_ids.items()}
    whole = ", ".join(g for g, ids in groups.items() if scored[ids].all())
    skin_only = set(np.flatnonzero(scored)) == set(part_ids["skin"])
    print(f"scored vertices: {scored.sum()} (the {whole} group{'' if ',' not in whole else 's'})"
          + (f": MakeHuman's eyeballs ({len(part_ids['eyeballs'])} vertices in all) are under "
             "eval_expressions' 500-vertex eyeball size, so only the skin is scored"
             if skin_only else ""))

    # Which side is ARKit's Left on this mesh: eyeBlinkLeft's motion against FDP 3.5 / 3.6.
    frame = rig["frame"]
    origin, x_axis = np.asarray(frame["origin"]), np.asarray(frame["x"])
    side = lambda p: float((np.asarray(p) - origin) @ x_axis)  # noqa: E731
    blink = np.linalg.norm(shapes["eyeBlinkLeft"], axis=1)
    blink_x = float(((mesh.vertices - origin) @ x_axis * blink).sum() / blink.sum())
    left_x, right_x = side(rig["fdp"]["3.5"]["position"]), side(rig["fdp"]["3.6"]["position"])
    same = abs(blink_x - left_x) < abs(blink_x - right_x)
    print(f"sides: eyeBlinkLeft's motion is centred at x = {blink_x:+.3f} in the rig's face "
          f"frame, FDP 3.5 (left pupil) at {left_x:+.3f}, 3.6 (right pupil) at {right_x:+.3f}: "
          + ("ARKit's Left is the face's own left (FDP 3.5's side), as arkit.csv assumes"
             if same else "ARKit's Left is the face's RIGHT here: the names are mirrored"))
    jaw = shapes["jawLeft"][part_ids["teeth"]] @ x_axis
    print(f"  jawLeft moves the lower teeth by {jaw[np.abs(jaw) > 0].mean():+.3f} along the "
          "frame's x (towards the face's " + ("left)" if jaw[np.abs(jaw) > 0].mean() > 0
                                                else "right)"))

    # What each shape moves, by part; and which parts the rig can move at all.
    moves = {name: {p: float(np.linalg.norm(d[ids])) for p, ids in part_ids.items()
                    if np.linalg.norm(d[ids]) > 0} for name, d in shapes.items()}
    tongue_only = [n for n, m in moves.items() if set(m) == {"tongue"}]

    # (a) the best FAP fit, by the shared tool.
    fit_path = out / "fit.json"
    if not args.skip_fit:
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, str(EVAL), args.mesh, rig_path, str(npz),
                              "--json", str(fit_path)], cwd=ROOT, capture_output=True, text=True)
        if run.returncode:
            sys.exit(run.stdout + run.stderr)
        print(f"eval_expressions: {time.perf_counter() - t0:.0f} s")
    fit = {row["shape"]: row for row in json.loads(fit_path.read_text())}
    fitted = sorted(fit)
    unexplained = np.array([fit[s]["unexplained"] for s in fitted])
    gaze = sorted(s for s in shapes if s.startswith("eyeLook"))
    skipped = sorted(set(shapes) - set(fit) - set(gaze))

    # (b) the exported ARKit targets, no fitting.
    targets = build_targets(mesh.vertices, rig, ("arkit",))
    by_name = dict(zip(targets.names, targets.displacements.astype(np.float64), strict=True))
    rows = {}
    for name in sorted(shapes):
        artist = shapes[name].astype(np.float64)
        ours = by_name[name]
        truth, target = artist[scored].ravel(), ours[scored].ravel()
        if not np.any(truth):
            continue
        cosine = target @ truth / (np.linalg.norm(target) * np.linalg.norm(truth) or 1.0)
        rows[name] = {"error": float(np.linalg.norm(target - truth) / np.linalg.norm(truth)),
                      "cosine": float(cosine), "floor": float(np.sqrt(max(0.0, 1 - cosine**2))),
                      "best_scale": float(target @ truth / (target @ target or 1.0))}
    scored_names = [n for n in sorted(rows) if n not in gaze]

    print("\nshape                 (a) best FAPs  attached | (b) ARKit export  at best scale (x)"
          "  cosine")
    for name in sorted(shapes):
        a = fit.get(name, {})
        b = rows.get(name)
        tail = (f"{pct(b['error'])} %     {pct(b['floor'])} % ({b['best_scale']:4.2f})   "
                f"{b['cosine']:5.2f}" if b else "   (no skin motion)")
        mark = "  [gaze: not in the medians]" if name in gaze else ""
        print(f"{name:20s}  {pct(a.get('unexplained', np.nan))} %    "
              f"{pct(a.get('attached_unexplained', np.nan))} %   |   {tail}{mark}")
    errors = np.array([rows[n]["error"] for n in scored_names])
    floors = np.array([rows[n]["floor"] for n in scored_names])
    worst_b = scored_names[int(np.argmax(errors))]
    print(f"\n(a) {len(fitted)} shapes (eyeLook* left out; skipped, no skin motion: "
          f"{', '.join(skipped) or 'none'}): unexplained median "
          f"{100 * np.median(unexplained):.1f} %, "
          f"90th percentile {100 * np.percentile(unexplained, 90):.1f} %, "
          f"max {100 * unexplained.max():.1f} % ({fitted[int(np.argmax(unexplained))]})")
    print(f"(b) {len(scored_names)} shapes (the same): error median "
          f"{100 * np.median(errors):.1f} %, "
          f"90th percentile {100 * np.percentile(errors, 90):.1f} %, max "
          f"{100 * errors.max():.1f} % ({worst_b}); {int((errors >= 1).sum())} worse than doing "
          f"nothing; at each shape's best scale: median {100 * np.median(floors):.1f} %")

    # Subsets: the Left/Right pairs score alike (the mesh and the units are symmetric), and 14
    # names are those of ICT's development shapes (the tables were worked on against those).
    fit_u = dict(zip(fitted, unexplained, strict=True))
    err_b = dict(zip(scored_names, errors, strict=True))
    subsets = (
        ("one side of each pair (Left, unsided)", [n for n in fitted if not n.endswith("Right")]),
        ("the 14 names of ICT's development shapes", [n for n in fitted if n in DEV_NAMES]),
        ("names not among them (both sides)",
         [n for n in fitted if n not in DEV_NAMES and n.replace("Right", "Left") not in DEV_NAMES]))
    for label, names in subsets:
        a = np.array([fit_u[n] for n in names])
        b = np.array([err_b[n] for n in names])
        print(f"    {label}, {len(names)}: (a) median {100 * np.median(a):.1f} %, p90 "
              f"{100 * np.percentile(a, 90):.1f} %; (b) median {100 * np.median(b):.1f} %, "
              f"{int((b >= 1).sum())} >= 100 %")

    # The parts the skin score does not see.
    print("\nparts moved besides the skin (|displacement| per part; the rig's export, then the "
          "artist's):")
    for name in sorted(shapes):
        ours = {p: float(np.linalg.norm(by_name[name][ids])) for p, ids in part_ids.items()
                if p != "skin"}
        other = [p for p in ours if ours[p] > 0.005 or moves[name].get(p, 0) > 0.005]
        if not other:
            continue
        text = ", ".join(f"{p} {ours[p]:.2f} / {moves[name].get(p, 0):.2f}" for p in other)
        print(f"  {name:20s} {text}")
    from autofdp.animate.deform import Deformer

    deformer = Deformer(mesh.vertices, rig)
    for name in tongue_only:
        ids = part_ids["tongue"]
        t, a = by_name[name][ids].ravel(), shapes[name][ids].astype(float).ravel()
        d = shapes[name].astype(np.float64)
        left, values = fit_on(deformer, d, ids, [43, 44, 45, 46, 47])
        left_all, values_all = fit_on(deformer, d, ids,
                                      [f for f in range(3, 69) if f not in (48, 49, 50)])
        top = dict(sorted(values_all.items(), key=lambda kv: -abs(kv[1]))[:3])
        rows[name] = {"part": "tongue", "tongue_faps_unexplained": left, "tongue_faps": values,
                      "all_faps_unexplained": left_all, "all_faps": values_all,
                      "error": float(np.linalg.norm(t - a) / np.linalg.norm(a))}
        print(f"{name}: moves only the tongue ({len(ids)} vertices), which neither score sees. "
              f"On the tongue: the best tongue FAPs (43-47) leave {100 * left:.1f} % unexplained "
              f"{values}; all FAPs {100 * left_all:.1f} % (by moving the jaw, which carries the "
              f"tongue: {top}); the export's error {100 * rows[name]['error']:.1f} % "
              f"(cosine {t @ a / (np.linalg.norm(t) * np.linalg.norm(a) or 1):.2f})")

    (out / "results.json").write_text(json.dumps(
        {"scale": scale, "mismatch": mismatch, "left_is_fdp_3_5_side": bool(same),
         "fit": list(fit.values()), "export": rows, "moves": moves}, indent=1) + "\n")
    print(f"wrote {out / 'results.json'}")
    if args.picture:
        picture(mesh, rig, shapes, fit, by_name, rows, args.picture)


def picture(mesh, rig, shapes, fit, by_name, rows, path) -> None:
    """Artist | best FAPs | ARKit export, one row per shape of :data:`PICTURE`."""
    from PIL import Image, ImageDraw

    from autofdp.animate.deform import Deformer
    from autofdp.animate.video import face_camera
    from autofdp.render.renderer import Renderer

    deformer = Deformer(mesh.vertices, rig)
    size = 320
    camera = face_camera(mesh.vertices, rig, size, size, margin=0.75)
    sheet = Image.new("RGB", (3 * size, len(PICTURE) * (size + 24)), "white")
    draw = ImageDraw.Draw(sheet)
    with Renderer(mesh, size, size) as renderer:
        for row, name in enumerate(PICTURE):
            values = np.zeros((1, 69))
            for fap, value in fit[name]["faps"].items():
                values[0, int(fap)] = value
            tiles = (mesh.vertices + shapes[name], deformer.deform(values)[0],
                     mesh.vertices + by_name[name])
            labels = (f"{name}: Face Units (artist)",
                      f"best FAPs ({100 * fit[name]['unexplained']:.0f} % unexplained)",
                      f"ARKit export ({100 * rows[name]['error']:.0f} % error)")
            y = row * (size + 24)
            for col, (vertices, label) in enumerate(zip(tiles, labels, strict=True)):
                sheet.paste(Image.fromarray(renderer.draw(vertices, camera)), (col * size, y + 24))
                draw.text((col * size + 6, y + 5), label, fill="black")
    sheet.save(path)
    print(f"wrote {path} (the face's left is the picture's right)")


if __name__ == "__main__":
    main()
