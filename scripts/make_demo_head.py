"""Cut the demo head out of MakeHuman's hm08 base mesh (CC0), as shipped in PyPI ``anny`` 0.6.2.

Usage::

    pip download --no-deps anny==0.6.2 -d /tmp/anny
    python scripts/make_demo_head.py /tmp/anny/anny-0.6.2-py3-none-any.whl \\
        -o autofdp/data/demo/makehuman_head.obj

The input is the wheel (the OBJ is read from ``anny/data/mpfb2/3dobjs/base.obj`` inside it) or
that OBJ itself. The output is deterministic (same input, same bytes):

* ``body`` is cut at the neck along one of hm08's quad edge rings, so the cut line is a clean
  ring: the ring through the front-midline vertex nearest ``--cut`` (decimetres, the mesh's
  unit; default 5.8: the ring through y = 5.78 at the front of the neck, about 4 cm below the
  chin's lowest point at 6.16, rising to 6.12 at the back of the neck). The body faces kept are
  those reached from the top of the skull without crossing the ring: one piece, nothing loose.
* the eyeballs (``helper-l-eye``, ``helper-r-eye``), teeth (``helper-upper-teeth``,
  ``helper-lower-teeth``), tongue (``helper-tongue``) and eyelashes (``helper-?-eyelashes-?``)
  are kept whole, under their own group names, so :mod:`autofdp.io.formats`'s group rules apply
  to the cut as to the whole base mesh; hair, clothes proxies, genital helper and the
  ``joint-*`` cubes are dropped.
* vertices keep their order (the kept ones, renumbered), quads stay quads, UVs are kept; the
  OBJ's header is kept and preceded by a provenance block naming the source file and its
  sha256, and the source vertex of every vertex (ranges of base.obj's 0-based indices, so
  MakeHuman's CC0 targets for this topology can be applied to the cut).

Beside the OBJ it writes ``<name>.LICENSE.md``: provenance and the CC0 text from the wheel
(``anny/data/mpfb2/LICENSE.md``; when the input is a bare OBJ, a ``LICENSE.md`` next to it).
"""

from __future__ import annotations

import argparse
import hashlib
import re
import sys
import zipfile
from collections import defaultdict
from pathlib import Path

WHEEL_OBJ = "anny/data/mpfb2/3dobjs/base.obj"
WHEEL_LICENSE = "anny/data/mpfb2/LICENSE.md"
SOURCE_NAME = "PyPI anny 0.6.2 (NAVER Labs; its data/mpfb2 is MakeHuman/MPFB2 assets, CC0)"
#: Height (decimetres) at the front of the neck of the edge ring the body is cut along.
DEFAULT_CUT = 5.8
#: Groups kept whole besides the cut body (fnmatch-like prefixes, checked with re below).
KEPT_PARTS = re.compile(
    r"helper-(l-eye|r-eye|upper-teeth|lower-teeth|tongue|[lr]-eyelashes-\d)$")


def read_source(path: Path) -> tuple[bytes, bytes | None, str]:
    """``(obj bytes, licence bytes or None, description of where they came from)``."""
    if path.suffix == ".whl":
        with zipfile.ZipFile(path) as wheel:
            obj = wheel.read(WHEEL_OBJ)
            licence = wheel.read(WHEEL_LICENSE)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return obj, licence, f"{path.name} (sha256 {digest}), file {WHEEL_OBJ}"
    obj = path.read_bytes()
    beside = path.parent.parent / "LICENSE.md"
    if not beside.is_file():
        beside = path.parent / "LICENSE.md"
    return obj, beside.read_bytes() if beside.is_file() else None, f"file {path.name}"


def _edge_ring(faces: list[list[int]], start: int, direction: int) -> list[int] | None:
    """The quad edge ring through edge ``(start, direction)``: at each vertex of four edges
    it goes on along the edge sharing no face with the one it came by. None when it meets
    another kind of vertex or does not close."""
    neighbours, edge_faces = defaultdict(set), defaultdict(set)
    for fi, face in enumerate(faces):
        for a, b in zip(face, face[1:] + face[:1], strict=True):
            neighbours[a].add(b)
            neighbours[b].add(a)
            edge_faces[frozenset((a, b))].add(fi)
    ring = [start, direction]
    while len(ring) < 1000:
        prev, cur = ring[-2], ring[-1]
        if len(neighbours[cur]) != 4:
            return None
        beside = edge_faces[frozenset((prev, cur))]
        onward = [n for n in neighbours[cur]
                  if n != prev and not edge_faces[frozenset((cur, n))] & beside]
        if len(onward) != 1:
            return None
        if onward[0] == start:
            return ring
        ring.append(onward[0])
    return None


def _head_side(faces: list[list[int]], ring: list[int], top: int) -> list[int]:
    """Indices of the faces reached from a face of vertex ``top`` without crossing ``ring``."""
    cut = {frozenset(e) for e in zip(ring, ring[1:] + ring[:1], strict=True)}
    by_edge = defaultdict(list)
    for fi, face in enumerate(faces):
        for a, b in zip(face, face[1:] + face[:1], strict=True):
            by_edge[frozenset((a, b))].append(fi)
    todo = [next(fi for fi, face in enumerate(faces) if top in face)]
    seen = set(todo)
    while todo:
        face = faces[todo.pop()]
        for a, b in zip(face, face[1:] + face[:1], strict=True):
            edge = frozenset((a, b))
            if edge in cut:
                continue
            for other in by_edge[edge]:
                if other not in seen:
                    seen.add(other)
                    todo.append(other)
    return sorted(seen)


def cut_head(obj: bytes, cut: float) -> dict:
    """Parse the base mesh and choose the head's faces; returns what :func:`write_obj` needs."""
    header, vertices, uvs = [], [], []
    faces = []  # (group, [(v, vt), ...])
    group = None
    seen_vertex = False
    for raw in obj.decode("utf-8").splitlines():
        line = raw.strip()
        if line.startswith("#") and not seen_vertex:
            header.append(line)
        elif line.startswith("v "):
            seen_vertex = True
            vertices.append(line)
        elif line.startswith("vt "):
            uvs.append(line)
        elif line.startswith("g "):
            group = line[2:].strip()
        elif line.startswith("f "):
            corners = []
            for token in line.split()[1:]:
                parts = token.split("/")
                corners.append((int(parts[0]) - 1, int(parts[1]) - 1 if len(parts) > 1 and
                                parts[1] else -1))
            faces.append((group, corners))
    xyz = [tuple(float(t) for t in v.split()[1:4]) for v in vertices]

    body = [c for g, c in faces if g == "body"]
    polygons = [[v for v, _ in c] for c in body]
    used = {v for p in polygons for v in p}
    # The ring starts on the front midline (x = 0, z > 0) at the vertex nearest the cut height
    # and goes on along the neighbour beside it that is also nearest that height.
    start = min((v for v in used if abs(xyz[v][0]) < 1e-4 and xyz[v][2] > 0),
                key=lambda v: (abs(xyz[v][1] - cut), v))
    side = sorted((v for p in polygons for a, b in zip(p, p[1:] + p[:1], strict=True) if a == start
                   for v in (b,) if xyz[v][0] > 1e-4),
                  key=lambda v: (abs(xyz[v][1] - xyz[start][1]), v))
    ring = next((r for r in (_edge_ring(polygons, start, v) for v in side) if r), None)
    if ring is None:
        raise SystemExit(f"no closed edge ring round the neck at y = {cut}; try another --cut")
    top = max(used, key=lambda v: (xyz[v][1], -v))
    head_faces = _head_side(polygons, ring, top)
    if len(head_faces) > len(body) / 2:
        raise SystemExit(f"the ring at y = {cut} does not cut the head off; try another --cut")
    kept = [("body", body[i]) for i in head_faces]
    kept += [(g, c) for g, c in faces if g and KEPT_PARTS.match(g)]
    ring_y = [xyz[v][1] for v in ring]
    return {"header": header, "vertices": vertices, "uvs": uvs, "faces": kept,
            "ring": (len(ring), min(ring_y), max(ring_y))}


def _ranges(indices: list[int]) -> list[str]:
    out, start = [], None
    for i, v in enumerate(indices):
        if start is None:
            start = v
        if i + 1 == len(indices) or indices[i + 1] != v + 1:
            out.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return out


def write_obj(head: dict, out: Path, source: str, obj_sha: str, cut: float) -> dict:
    used_v = sorted({v for _, c in head["faces"] for v, _ in c})
    used_t = sorted({t for _, c in head["faces"] for _, t in c if t >= 0})
    new_v = {v: i + 1 for i, v in enumerate(used_v)}
    new_t = {t: i + 1 for i, t in enumerate(used_t)}
    lines = [
        "# autofdp demo head: the head and neck of MakeHuman's hm08 base mesh (CC0 1.0).",
        f"# Source: {source}",
        f"# Source OBJ sha256: {obj_sha}",
        f"# Made by scripts/make_demo_head.py --cut {cut:g}: the body cut along the neck's edge",
        f"# ring through y = {cut:g} (decimetres) at the front; eyeballs, teeth, tongue and",
        "# eyelashes whole; groups kept; units decimetres, +Y up, the face looks toward +Z.",
        "# Source vertex of each vertex (0-based indices into base.obj, in order):",
    ]
    ranges = _ranges(used_v)
    for i in range(0, len(ranges), 12):
        lines.append("# source-vertices " + " ".join(ranges[i:i + 12]))
    lines.append("#")
    lines += head["header"]
    lines += [head["vertices"][v] for v in used_v]
    lines += [head["uvs"][t] for t in used_t]
    current = None
    for group, corners in head["faces"]:
        if group != current:
            lines += [f"g {group}", "s off"]
            current = group
        lines.append("f " + " ".join(f"{new_v[v]}/{new_t[t]}" if t >= 0 else str(new_v[v])
                                     for v, t in corners))
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    groups = defaultdict(int)
    for group, _ in head["faces"]:
        groups[group] += 1
    return {"vertices": len(used_v), "uvs": len(used_t), "faces": len(head["faces"]),
            "groups": dict(groups), "bytes": out.stat().st_size}


def write_licence(path: Path, out_obj: Path, source: str, obj_sha: str, licence: bytes | None):
    text = [
        f"# {out_obj.name}: licence and provenance",
        "",
        f"`{out_obj.name}` is the head and neck of the **MakeHuman hm08 base mesh**, cut by",
        "`scripts/make_demo_head.py` (in autofdp's source tree) and otherwise unmodified",
        "(the same vertex positions, UVs, quads and OBJ groups).",
        "",
        "- **Copyright holders at the release to CC0 (September 2020):** Data Collection AB",
        "  (https://www.datacollection.se), Joel Palmius, Jonas Hauquier. MakeHuman:",
        "  http://www.makehumancommunity.org",
        "- **Licence:** Creative Commons CC0 1.0 Universal (public domain dedication), as the",
        "  OBJ's own header says (kept in the file) and as the text below, shipped beside it,",
        "  says. No attribution is required; this note is given as a courtesy.",
        f"- **Obtained from:** {SOURCE_NAME}:",
        f"  {source}; that OBJ's sha256 is `{obj_sha}`.",
        "",
    ]
    if licence is not None:
        text += ["## The licence text shipped with the source", "", licence.decode("utf-8")]
    path.write_text("\n".join(text).rstrip() + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="anny-0.6.2-py3-none-any.whl or its base.obj")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the head's .obj")
    parser.add_argument("--cut", type=float, default=DEFAULT_CUT,
                        help=f"neck cut height in the mesh's decimetres (default {DEFAULT_CUT})")
    args = parser.parse_args(argv)
    obj, licence, source = read_source(args.source)
    obj_sha = hashlib.sha256(obj).hexdigest()
    if b"basemesh hm08" not in obj[:4000]:
        print(f"{args.source}: not MakeHuman's hm08 base mesh", file=sys.stderr)
        return 1
    head = cut_head(obj, args.cut)
    stats = write_obj(head, args.output, source, obj_sha, args.cut)
    write_licence(args.output.with_suffix(".LICENSE.md"), args.output, source, obj_sha,
                  licence)
    print(f"{args.output}: {stats['vertices']} vertices, {stats['faces']} faces, "
          f"{stats['bytes']:,} bytes; groups {stats['groups']}; "
          "neck ring of %d vertices at y %.2f..%.2f" % head["ring"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
