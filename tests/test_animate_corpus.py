"""Playing FAPs on labelled real meshes: the paper's joy frame, the jaw, and real FAP files."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from conftest import FAPS, labelled, needs_shared

from autofdp.animate.animation import animate
from autofdp.animate.deform import Deformer
from autofdp.animate.fapfile import read_fap
from autofdp.animate.highlevel import load_profiles
from autofdp.fapu import FaceFrame
from autofdp.resources import fap_table
from autofdp.rig.assemble import animation_data
from autofdp.rig.facedeftable import motion_fields

_rigged: dict[str, tuple] = {}


def rigged(name: str):
    """A labelled mesh with its regions, FaceDefTables and rotations."""
    if name not in _rigged:
        mesh, rig = labelled(name)
        rig = dict(rig)
        rig.update(animation_data(mesh.vertices, mesh.faces, rig))
        _rigged[name] = (mesh, rig)
    return _rigged[name]


def _expected_fdp_motion(rig: dict, values: np.ndarray) -> dict[str, np.ndarray]:
    """Each driven FDP's displacement by the paper: sum of its FAPs' value x FAPU/1024 x dir."""
    frame = FaceFrame.from_dict(rig["frame"])
    out: dict[str, np.ndarray] = {}
    for key in rig["facedeftables"]:
        fap = int(key)
        row = fap_table()[fap]
        direction = frame.to_mesh_direction(np.array([float(row[c]) for c in ("dx", "dy", "dz")]))
        step = values[fap] * rig["fapu"][row["unit"] + "0"] / 1024 * direction
        out[row["fdp"]] = out.get(row["fdp"], 0.0) + step
    return out


def _table_axis(rig: dict, fap: int) -> np.ndarray:
    row = fap_table()[fap]
    axis = FaceFrame.from_dict(rig["frame"]).to_mesh_direction(
        np.array([float(row["dx"]), float(row["dy"]), float(row["dz"])]))
    return axis / np.linalg.norm(axis)


@needs_shared
@pytest.mark.parametrize("name", ["ict", "canonical"])
def test_joy_frame_moves_every_fdp_its_own_way(name):
    mesh, rig = rigged(name)
    joy = load_profiles(kind="expression")[1].copy()  # the paper's profile, verbatim
    # The jaw and the lids are rotations here (tested on their own below and in test_motion).
    joy[[int(k) for k in rig["rotations"] if rig["rotations"][k].get("kind") in ("jaw", "lid")]] = 0
    moved = Deformer(mesh.vertices, rig).deform_frame(joy)
    expected = _expected_fdp_motion(rig, joy)
    es0 = rig["fapu"]["ES0"]
    frame = FaceFrame.from_dict(rig["frame"])
    depth = frame.to_mesh_direction(np.array([0.0, 0.0, 1.0]))
    fields = motion_fields()
    for fdp, step in expected.items():
        vertex = rig["fdp"][fdp]["vertex"]
        actual = moved[vertex] - mesh.vertices[vertex]
        # Along each axis its own FAPs use (Table C-1), a point moves the way they send it;
        # the skin around it moves too (regions overlap, as the artists' smiles do: the corners'
        # lift carries the upper lip's sides up), so it may go further, by at most 0.05 ES0
        # (3 mm over an ES0 of 63 mm). A field that follows the surface adds depth.
        own = [int(k) for k in rig["facedeftables"] if fap_table()[int(k)]["fdp"] == fdp
               and fap_table()[int(k)]["kind"] == "translation"]  # not dilate_pupil
        axes = [_table_axis(rig, f) for f in own]
        if any(f in fields for f in own):
            axes = [a for a in axes if abs(a @ depth) < 0.5]
        basis = np.array(axes).reshape(-1, 3)
        actual, step = basis @ actual, basis @ step
        sent = np.abs(step) > 0.005 * es0
        assert (np.sign(actual[sent]) == np.sign(step[sent])).all(), fdp
        assert np.abs(actual - step).max() < 0.05 * es0, fdp
    # The mouth corners go up and out (the smile).
    frame = FaceFrame.from_dict(rig["frame"])
    for corner, out in (("8.3", 1), ("8.4", -1), ("2.4", 1), ("2.5", -1)):
        d = frame.to_face((moved - mesh.vertices)[rig["fdp"][corner]["vertex"]][None]
                          + frame.origin)[0]
        assert d[1] > 0.05 * rig["fapu"]["MNS0"], corner
        assert out * d[0] > 0.02 * rig["fapu"]["MW0"], corner


@needs_shared
def test_open_jaw_moves_the_chin_down_by_the_fap_and_back_on_its_arc():
    mesh, rig = rigged("ict")
    values = np.zeros(69)
    values[3] = 400.0
    moved = Deformer(mesh.vertices, rig).deform_frame(values)
    chin = rig["fdp"]["2.1"]["vertex"]
    frame = FaceFrame.from_dict(rig["frame"])
    step = frame.to_face((moved[chin] - mesh.vertices[chin])[None] + frame.origin)[0]
    expected = 400.0 * rig["fapu"]["MNS0"] / 1024
    # Table C-1 moves 2.1 down by the value: exactly at 256 (rotations.JAW_REFERENCE_VALUE);
    # the arc drops a little less than linear above it (5 %: the rule for every FAP).
    assert -step[1] == pytest.approx(expected, rel=0.05)
    assert step[2] < 0  # and back: the hinge is behind and above the chin
    upper_lip = rig["fdp"]["8.1"]["vertex"]
    assert np.allclose(moved[upper_lip], mesh.vertices[upper_lip])  # the upper lip stays


def _ffprobe(path) -> dict:
    done = subprocess.run(
        ["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
         "stream=nb_read_frames,r_frame_rate,codec_name,pix_fmt", "-of", "json", str(path)],
        capture_output=True, text=True, check=True)
    return json.loads(done.stdout)["streams"][0]


@needs_shared
@pytest.mark.skipif(shutil.which("ffprobe") is None, reason="ffprobe (Debian ffmpeg) missing")
@pytest.mark.parametrize("fap", sorted(p.name for p in (FAPS / "xface").glob("*.fap"))
                         if FAPS.is_dir() else [])
def test_xface_files_render_to_matching_mp4(tmp_path, fap):
    mesh, rig = rigged("fixture")
    stream = read_fap(FAPS / "xface" / fap)
    video = tmp_path / "out.mp4"
    animate(mesh, rig, stream, video=video, size=(160, 120))
    info = _ffprobe(video)
    assert info["codec_name"] == "h264" and info["pix_fmt"] == "yuv420p"
    assert int(info["nb_read_frames"]) == stream.n_frames
    num, den = (int(v) for v in info["r_frame_rate"].split("/"))
    assert num / den == pytest.approx(stream.fps)


@needs_shared
def test_glb_loads_back_with_targets_and_animation(tmp_path):
    import pygltflib
    import trimesh

    mesh, rig = rigged("fixture")
    stream = read_fap(FAPS / "xface" / "joy.fap")
    glb = tmp_path / "joy.glb"
    animate(mesh, rig, stream, glb=glb)
    gltf = pygltflib.GLTF2().load(str(glb))
    names = gltf.meshes[0].extras["targetNames"]
    assert len(names) == len(gltf.meshes[0].primitives[0].targets) >= 30
    assert "fap04_lower_t_midlip" in names
    animation = gltf.animations[0]
    times = gltf.accessors[animation.samplers[0].input]
    assert times.count == stream.n_frames
    assert times.max[0] == pytest.approx(stream.frame_numbers[-1] / stream.fps)
    scene = trimesh.load(glb)
    assert sum(len(g.vertices) for g in scene.geometry.values()) >= len(mesh.vertices)
