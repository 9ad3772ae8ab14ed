"""Outputs of ``autofdp animate``: MP4, PNG frames, OBJ sequence, GLB, contact sheet, errors."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pygltflib
import pytest
import trimesh
from PIL import Image

from autofdp.animate.animation import animate
from autofdp.animate.deform import Deformer
from autofdp.animate.fapfile import read_fap
from autofdp.animate.gltf import WEIGHT_UNIT, build_glb, fap_label
from autofdp.animate.objseq import obj_topology
from autofdp.animate.sheet import choose_frames
from autofdp.animate.video import check_size
from autofdp.errors import OutputError
from autofdp.io.mesh import FaceMesh

SHARED_FAP = Path(__file__).resolve().parents[2] / "shared" / "corpus" / "fap"
SIZE = (96, 64)  # small frames keep the render tests fast; even for yuv420p


def synthetic_rig(vertices: np.ndarray) -> dict:
    """Jaw (3) and brow (31) translations, a rigid left eye (23, 25), the head (48-50)."""
    tables = {}
    for fap, unit, centre, direction in (
        (3, "MNS", [0.0, -6.0, 8.0], [0.0, -1.0, 0.0]),
        (31, "ENS", [2.0, 5.0, 8.0], [0.0, 1.0, 0.0]),
    ):
        dist = np.linalg.norm(vertices - centre, axis=1)
        ids = np.flatnonzero(dist < 4.0)
        weight = 0.5 * (1.0 + np.cos(np.pi * dist[ids] / 4.0))
        tables[str(fap)] = {"unit": unit, "vertices": ids.tolist(),
                            "motion": (weight[:, None] * np.asarray(direction)).tolist()}
    eye = np.flatnonzero(np.linalg.norm(vertices - [3.0, 3.0, 9.0], axis=1) < 2.5).tolist()
    rotations = {}
    for fap, axis, ids, centre in (
        (23, [0, 1, 0], eye, [3.0, 3.0, 7.5]), (25, [1, 0, 0], eye, [3.0, 3.0, 7.5]),
        (48, [1, 0, 0], None, [0.0, -8.0, 0.0]), (49, [0, 1, 0], None, [0.0, -8.0, 0.0]),
        (50, [0, 0, 1], None, [0.0, -8.0, 0.0]),
    ):
        ids = ids if ids is not None else list(range(len(vertices)))
        rotations[str(fap)] = {"center": centre, "axis": axis, "radians_per_unit": 1e-5,
                               "vertices": ids, "weights": [1.0] * len(ids)}
    return {
        "fapu": {"ES0": 6.4, "IRISD0": 1.1, "ENS0": 3.9, "MNS0": 1.6, "MW0": 5.0, "AU": 1e-5},
        "frame": {"origin": [0, 0, 0], "x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]},
        "facedeftables": tables, "rotations": rotations,
    }


def sphere_mesh(*, uv: bool = False) -> FaceMesh:
    shape = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    vertices = np.asarray(shape.vertices)
    coords = None
    if uv:  # a spherical projection: enough for the OBJ's vt lines
        coords = np.stack([0.5 + np.arctan2(vertices[:, 0], vertices[:, 2]) / (2 * np.pi),
                           0.5 + vertices[:, 1] / 20.0], axis=1)
    return FaceMesh(
        path=Path("sphere.obj"), sha256="0" * 64, vertices=vertices,
        faces=np.asarray(shape.faces, np.int64), render_mesh=shape,
        render_to_file=np.arange(len(vertices)), texture=None, uv=coords,
    )


def stream(frames: int = 30, fps: float = 25.0, first: int = 0) -> SimpleNamespace:
    t = np.arange(frames) / fps
    values = np.zeros((frames, 69))
    values[:, 3] = 400 * np.sin(2 * np.pi * t)
    values[:, 31] = 200 * np.sin(np.pi * t)
    values[:, 23] = 20000 * np.sin(3 * t)
    values[:, 49] = 30000 * np.sin(2 * t)
    return SimpleNamespace(values=values, fps=fps, frame_numbers=np.arange(first, first + frames))


@pytest.fixture(scope="module")
def mesh() -> FaceMesh:
    return sphere_mesh()


@pytest.fixture(scope="module")
def rig(mesh: FaceMesh) -> dict:
    return synthetic_rig(mesh.vertices)


def ffprobe(path: Path) -> dict:
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
         "stream=nb_read_frames,r_frame_rate,codec_name,pix_fmt", "-of", "json", str(path)],
        capture_output=True, text=True, check=True,
    )
    return json.loads(out.stdout)["streams"][0]


needs_ffprobe = pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffprobe not installed")


@needs_ffprobe
def test_mp4_frames_rate_codec_and_outputs(tmp_path: Path, mesh, rig) -> None:
    s = stream(frames=30, fps=25.0)
    result = animate(mesh, rig, s, video=tmp_path / "out.mp4", frames_dir=tmp_path / "png",
                     sheet=tmp_path / "sheet.png", size=SIZE)
    probe = ffprobe(tmp_path / "out.mp4")
    assert probe["codec_name"] == "h264" and probe["pix_fmt"] == "yuv420p"
    assert int(probe["nb_read_frames"]) == 30 and probe["r_frame_rate"] == "25/1"
    pngs = sorted((tmp_path / "png").glob("*.png"))
    assert len(pngs) == 30 and pngs[0].name == "frame_00000.png"
    first, later = (np.asarray(Image.open(p)) for p in (pngs[0], pngs[7]))
    assert first.shape == (SIZE[1], SIZE[0], 3) and not np.array_equal(first, later)
    assert Image.open(tmp_path / "sheet.png").size[0] > SIZE[0]
    assert set(result["per_frame_ms"]) >= {"deform", "upload", "draw", "encode"}
    assert not list(tmp_path.glob(".*"))  # no temporary files left


@needs_ffprobe
def test_mp4_with_wav_and_xface_file(tmp_path: Path, mesh, rig) -> None:
    joy = SHARED_FAP / "xface" / "joy.fap"
    if not joy.is_file():
        pytest.skip("../shared corpus not available")
    fap = read_fap(joy)
    rate = 8000
    tone = (0.2 * np.sin(2 * np.pi * 440 * np.arange(rate * 10) / rate) * 32767).astype("<i2")
    wav = tmp_path / "tone.wav"
    import wave

    with wave.open(str(wav), "wb") as handle:
        handle.setnchannels(1), handle.setsampwidth(2), handle.setframerate(rate)
        handle.writeframes(tone.tobytes())
    animate(mesh, rig, fap, video=tmp_path / "joy.mp4", wav=wav, size=SIZE)
    probe = ffprobe(tmp_path / "joy.mp4")
    assert int(probe["nb_read_frames"]) == fap.n_frames
    assert probe["r_frame_rate"] == f"{int(fap.fps)}/1"
    audio = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "a:0", "-show_entries",
                            "stream=codec_name", "-of", "csv=p=0", str(tmp_path / "joy.mp4")],
                           capture_output=True, text=True, check=True).stdout.strip()
    assert audio == "aac"


def test_glb_round_trip(tmp_path: Path, mesh, rig) -> None:
    s = stream(frames=20, fps=10.0, first=1)
    animate(mesh, rig, s, glb=tmp_path / "face.glb")
    gltf = pygltflib.GLTF2().load(str(tmp_path / "face.glb"))
    names = gltf.meshes[0].extras["targetNames"]
    # 2 translations + 2 targets (sin, versine) for each of the eye's 2 rotations, in the
    # deformer's application order (pitch before yaw).
    assert names == ["fap03_open_jaw", "fap31_raise_l_i_eyebrow", "fap25_pitch_l_eyeball_sin",
                     "fap25_pitch_l_eyeball_vers", "fap23_yaw_l_eyeball_sin",
                     "fap23_yaw_l_eyeball_vers"]
    assert len(gltf.meshes[0].primitives[0].targets) == len(names)
    (animation,) = gltf.animations
    assert [c.target.path for c in animation.channels] == ["weights", "rotation"]
    times = _accessor(gltf, animation.samplers[0].input)
    np.testing.assert_allclose(times, s.frame_numbers / 10.0, rtol=1e-6)
    weights = _accessor(gltf, animation.samplers[0].output).reshape(20, len(names))
    np.testing.assert_allclose(weights[:, 0], s.values[:, 3] / WEIGHT_UNIT, rtol=1e-6)
    quats = _accessor(gltf, animation.samplers[1].output).reshape(20, 4)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-6)
    # trimesh reads the file too (geometry; it ignores morph targets).
    loaded = trimesh.load(tmp_path / "face.glb", force="mesh")
    assert len(loaded.vertices) == len(mesh.vertices)


def test_glb_morphs_reproduce_translations(mesh, rig) -> None:
    """neutral + sum(weight * target) equals the deformer for translation-only frames."""
    deformer = Deformer(mesh.vertices, rig)
    values = np.zeros((1, 69))
    values[0, 3], values[0, 31] = 512.0, -300.0
    gltf = pygltflib.GLTF2.load_from_bytes(build_glb(mesh, deformer, values, np.arange(1), 25.0))
    prim = gltf.meshes[0].primitives[0]
    neutral = _accessor(gltf, prim.attributes.POSITION).reshape(-1, 3)
    weights = _accessor(gltf, gltf.animations[0].samplers[0].output)
    moved = neutral + sum(w * _accessor(gltf, t["POSITION"]).reshape(-1, 3)
                          for w, t in zip(weights, prim.targets, strict=False))
    np.testing.assert_allclose(moved, deformer.deform(values)[0], atol=1e-5)
    assert fap_label(3) == "fap03_open_jaw"


_COMPONENTS = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_INT: np.uint32,
               pygltflib.UNSIGNED_SHORT: np.uint16, pygltflib.UNSIGNED_BYTE: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}


def decoded(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    """An accessor's values as a loader sees them: zeros or its bufferView, then ``sparse``
    (glTF 2.0, "Sparse Accessors"), written here apart from autofdp so a writer's slip fails."""
    blob, acc = gltf.binary_blob(), gltf.accessors[index]
    width, dtype = _WIDTH[acc.type], _COMPONENTS[acc.componentType]

    def read(view: int, offset: int | None, count: int, kind, n: int) -> np.ndarray:
        start = gltf.bufferViews[view].byteOffset + (offset or 0)
        return np.frombuffer(blob, kind, count * n, start).reshape(count, n)

    if acc.bufferView is None:
        out = np.zeros((acc.count, width), dtype)
    else:
        out = read(acc.bufferView, acc.byteOffset, acc.count, dtype, width).copy()
    if acc.sparse is not None:
        sp = acc.sparse
        rows = read(sp.indices.bufferView, sp.indices.byteOffset, sp.count,
                    _COMPONENTS[sp.indices.componentType], 1)[:, 0]
        assert np.all(np.diff(rows.astype(np.int64)) > 0)  # the specification's order
        out[rows] = read(sp.values.bufferView, sp.values.byteOffset, sp.count, dtype, width)
    return out


def _accessor(gltf: pygltflib.GLTF2, index: int) -> np.ndarray:
    return decoded(gltf, index).reshape(-1)


def test_obj_sequence(tmp_path: Path, rig) -> None:
    mesh = sphere_mesh(uv=True)
    animate(mesh, rig, stream(frames=6), obj_dir=tmp_path / "objs")
    files = sorted((tmp_path / "objs").glob("*.obj"))
    assert len(files) == 6
    text = files[3].read_text()
    assert text.count("\nv ") == len(mesh.vertices) and text.count("\nvt ") == len(mesh.uv)
    assert text.count("\nf ") == len(mesh.faces) and "/" in text.split("\nf ")[1]
    loaded = trimesh.load(files[3], process=False, force="mesh")
    assert len(loaded.faces) == len(mesh.faces)
    assert obj_topology(sphere_mesh())[0] == ""  # no UVs: plain "f a b c"


def test_unwritable_outputs_raise_and_leave_nothing(tmp_path: Path, mesh, rig) -> None:
    missing = tmp_path / "no" / "such" / "dir"
    for option in ("video", "glb", "sheet", "obj_dir", "frames_dir"):
        with pytest.raises(OutputError, match="does not exist"):
            animate(mesh, rig, stream(frames=3), **{option: missing / "out"}, size=SIZE)
    (tmp_path / "taken").mkdir()
    with pytest.raises(OutputError, match="folder"):
        animate(mesh, rig, stream(frames=3), glb=tmp_path / "taken")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not (locked / "probe").exists():
            try:
                (locked / "probe").write_text("x")
                writable = True  # root ignores permissions: nothing to test
            except OSError:
                writable = False
            if not writable:
                with pytest.raises(OutputError):
                    animate(mesh, rig, stream(frames=3), glb=locked / "face.glb")
                assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["locked", "taken"]


def test_failure_mid_write_leaves_nothing(tmp_path: Path, mesh, rig, monkeypatch) -> None:
    import autofdp.animate.objseq as objseq

    calls = {"n": 0}
    real = objseq.format_obj

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk on fire")
        return real(*args, **kwargs)

    monkeypatch.setattr(objseq, "format_obj", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        animate(mesh, rig, stream(frames=5), obj_dir=tmp_path / "objs")
    assert list(tmp_path.iterdir()) == []


def test_size_and_sheet_helpers() -> None:
    assert check_size(640, 480) == (640, 480)
    with pytest.raises(OutputError, match="641x480"):
        check_size(641, 480)
    assert choose_frames(100, 5).tolist() == [0, 25, 50, 74, 99]
    assert choose_frames(3, 12).tolist() == [0, 1, 2]
