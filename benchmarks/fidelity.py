"""docs/fidelity.png: ICT FaceKit's artist-made shapes beside the best FAP rendition of each.

    python ../shared/tools/eval_expressions.py NEUTRAL RIG ../shared/corpus/ict_expressions/\
ict_expressions.npz --json fit.json
    python benchmarks/fidelity.py NEUTRAL RIG fit.json [--out docs/fidelity.png]

The artist shapes are measurement material (``../shared``); nothing here is read by the
product. ``fit.json`` is the evaluation tool's output: per shape, the FAP values that bring the
rig closest to the artist's shape. Each row: the artist's shape, then autofdp playing those values,
both rendered by autofdp's renderer from the face's front, cropped to the face.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

SHAPES = ("jawOpen", "eyeBlink_L", "mouthSmile_L", "browInnerUp_L", "cheekPuff_L", "mouthPucker")
NPZ = HERE.parents[1] / "shared" / "corpus" / "ict_expressions" / "ict_expressions.npz"


def main() -> None:
    from PIL import Image, ImageDraw

    from autofdp.animate.deform import Deformer
    from autofdp.animate.video import face_camera
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import read_rig
    from autofdp.render.renderer import Renderer

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mesh")
    parser.add_argument("rig")
    parser.add_argument("fit", help="eval_expressions.py --json output")
    parser.add_argument("--out", default=str(HERE.parent / "docs" / "fidelity.png"))
    args = parser.parse_args()

    mesh = load_mesh(args.mesh)
    rig = read_rig(args.rig)
    fit = {row["shape"]: row for row in json.loads(Path(args.fit).read_text())}
    shapes = np.load(NPZ)
    deformer = Deformer(mesh.vertices, rig)
    size = 360
    camera = face_camera(mesh.vertices, rig, size, size, margin=0.75)
    tiles = []
    with Renderer(mesh, size, size) as renderer:
        for name in SHAPES:
            values = np.zeros((1, 69))
            for fap, value in fit[name]["faps"].items():
                values[0, int(fap)] = value
            artist = mesh.vertices + shapes[name].astype(float)
            ours = deformer.deform(values)[0]
            tiles.append((name, fit[name]["unexplained"], renderer.draw(artist, camera),
                          renderer.draw(ours, camera)))
    sheet = Image.new("RGB", (2 * size, len(tiles) * (size + 24)), "white")
    draw = ImageDraw.Draw(sheet)
    for row, (name, unexplained, artist, ours) in enumerate(tiles):
        y = row * (size + 24)
        sheet.paste(Image.fromarray(artist), (0, y + 24))
        sheet.paste(Image.fromarray(ours), (size, y + 24))
        draw.text((6, y + 5), f"{name}: ICT artists", fill="black")
        draw.text((size + 6, y + 5), f"autofdp, best FAPs ({unexplained * 100:.0f} % unexplained)",
                  fill="black")
    sheet.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
