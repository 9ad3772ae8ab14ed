"""docs/arkit.png: a few exported ARKit / Oculus targets on two corpus meshes.

    python benchmarks/arkit_picture.py ICT.obj ICT.rig.json MAKEHUMAN.obj MAKEHUMAN.rig.json \
[--out docs/arkit.png]

Each row is one mesh: its neutral face, then the targets ``autofdp export`` writes for
:data:`SHAPES` (the rig playing ``autofdp/data/arkit.csv``), rendered by autofdp's renderer from
the face's front, cropped to the face.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

SHAPES = ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "browInnerUp", "mouthPucker",
          "viseme_aa")


def main() -> None:
    from PIL import Image, ImageDraw

    from autofdp.animate.targets import build_targets
    from autofdp.animate.video import face_camera
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import read_rig
    from autofdp.render.renderer import Renderer

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pairs", nargs="+", help="MESH RIG [MESH RIG ...]")
    parser.add_argument("--out", default=str(HERE.parent / "docs" / "arkit.png"))
    args = parser.parse_args()
    size, band = 240, 20
    rows = []
    for mesh_path, rig_path in zip(args.pairs[::2], args.pairs[1::2], strict=True):
        mesh = load_mesh(mesh_path)
        rig = read_rig(rig_path)
        targets = build_targets(mesh.vertices, rig, ("arkit", "visemes"))
        by_name = dict(zip(targets.names, targets.displacements, strict=True))
        camera = face_camera(mesh.vertices, rig, size, size, margin=0.75)
        with Renderer(mesh, size, size) as renderer:
            tiles = [("neutral", renderer.draw(mesh.vertices, camera))]
            tiles += [(name, renderer.draw(mesh.vertices + by_name[name], camera))
                      for name in SHAPES]
        rows.append((Path(mesh_path).stem, tiles))
    columns = 1 + len(SHAPES)
    sheet = Image.new("RGB", (columns * size, len(rows) * (size + band)), "white")
    draw = ImageDraw.Draw(sheet)
    for r, (stem, tiles) in enumerate(rows):
        y = r * (size + band)
        for c, (name, image) in enumerate(tiles):
            sheet.paste(Image.fromarray(image), (c * size, y + band))
            draw.text((c * size + 4, y + 4), f"{stem}: {name}" if c == 0 else name,
                      fill="black")
    sheet.save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
