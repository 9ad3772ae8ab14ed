"""Shared test fixtures: the corpus in ../shared (skipped cleanly when absent) and labelled rigs.

Labelling a mesh takes a few seconds, so each corpus mesh is labelled once per session.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from autofdp.animate.fapstream import N_COLUMNS, FapStream

# Headless rendering for every test process (pyrender reads this when first imported).
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
MESHES = SHARED / "corpus" / "meshes"
FAPS = SHARED / "corpus" / "fap"
FIXTURE_FACE = REPO / "autofdp" / "data" / "demo" / "astronaut_face.obj"
#: The demo's full head (package data, always there).
DEMO_HEAD = REPO / "autofdp" / "data" / "demo" / "makehuman_head.obj"

CORPUS = {
    "ict": MESHES / "ict_facekit" / "generic_neutral_mesh.obj",
    "canonical": MESHES / "mediapipe_canonical" / "canonical_face_model.obj",
    "iris": MESHES / "mediapipe_canonical" / "face_model_with_iris.obj",
    "head": DEMO_HEAD,
    "lps": MESHES / "lee_perry_smith" / "LeePerrySmith.glb",
    "makehuman": MESHES / "makehuman_base" / "base.obj",
}

needs_shared = pytest.mark.skipif(
    not SHARED.is_dir(), reason=f"the shared corpus is not at {SHARED}"
)


def corpus_path(name: str) -> Path:
    """Path of a corpus mesh; skips the test when the corpus is absent."""
    path = CORPUS[name]
    if not path.is_file():
        pytest.skip(f"corpus mesh {path} is not available")
    return path


_cache: dict[str, tuple] = {}


def labelled(name: str):
    """(FaceMesh, rig) of a corpus mesh or ``"fixture"``, labelled once per session."""
    from autofdp.io.mesh import load_mesh
    from autofdp.label.labeller import label_mesh

    if name not in _cache:
        path = FIXTURE_FACE if name == "fixture" else corpus_path(name)
        mesh = load_mesh(path)
        _cache[name] = (mesh, label_mesh(mesh))
    return _cache[name]


def closed_boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Closed loops of edges used by one triangle (stops at non-manifold junctions).

    The tests' own finder, written apart from autofdp's, so that the lip and eyelid sets the
    barrier tests check against are not derived by the code under test.
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, inverse, counts = np.unique(np.sort(e, axis=1), axis=0, return_inverse=True,
                                   return_counts=True)
    boundary = e[counts[inverse.ravel()] == 1]
    nxt: dict[int, int] = {}
    for a, b in boundary.tolist():
        nxt.setdefault(a, b)
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        if len(loop) >= 3 and v == start:
            loops.append(np.array(loop))
    return loops


def profile_stream(values: dict[int, float], n_frames: int = 1, fps: float = 25) -> FapStream:
    """A stream of ``n_frames`` identical frames (numbered from 0) transmitting the given
    low-level FAPs, ``{FAP number (3-68): value in its unit}``; FAP 1/2 not transmitted."""
    row = np.zeros(N_COLUMNS)
    row_mask = np.zeros(N_COLUMNS, dtype=bool)
    for fap, value in values.items():
        assert 3 <= fap <= 68, f"a low-level FAP, got {fap}"
        row[fap] = value
        row_mask[fap] = True
    return FapStream(
        version="2.1",
        name="profile",
        fps=float(fps),
        frame_numbers=np.arange(n_frames, dtype=np.int64),
        values=np.tile(row, (n_frames, 1)),
        mask=np.tile(row_mask, (n_frames, 1)),
        viseme=np.full((n_frames, 4), -1, dtype=np.int64),
        expression=np.full((n_frames, 6), -1, dtype=np.int64),
    )
