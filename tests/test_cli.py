"""The command line: bad input gets one clear line and a non-zero exit, never a traceback or a
half-written output; good input writes what the README says."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import FAPS, FIXTURE_FACE, needs_shared

from autofdp.cli import main


def run_cli(*args: str) -> tuple[int, str, str]:
    """Run ``python -m autofdp`` in a subprocess: exit code, stdout, stderr."""
    done = subprocess.run([sys.executable, "-m", "autofdp", *args], capture_output=True,
                          text=True, timeout=300)
    return done.returncode, done.stdout, done.stderr


def _one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert lines[0].startswith("autofdp: ")
    return lines[0]


def _bad_meshes(folder: Path) -> dict[str, Path]:
    sphere = trimesh.creation.icosphere(subdivisions=3)
    cases = {}
    cases["missing"] = folder / "missing.obj"
    cases["directory"] = folder / "adir.obj"
    cases["directory"].mkdir()
    cases["extension"] = folder / "mesh.xyz"
    cases["extension"].write_text("0 0 0\n")
    cases["empty"] = folder / "empty.obj"
    cases["empty"].write_text("")
    cases["corrupt"] = folder / "corrupt.glb"
    cases["corrupt"].write_bytes(np.random.default_rng(0).bytes(2048))
    cases["points"] = folder / "points.obj"
    cases["points"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    cases["nan"] = folder / "nan.obj"
    cases["nan"].write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    cases["sphere"] = folder / "sphere.ply"
    sphere.export(cases["sphere"])
    return cases


@pytest.mark.parametrize(
    "case, words",
    [
        ("missing", "not found"), ("directory", "directory"), ("extension", ".xyz"),
        ("empty", "empty"), ("corrupt", "corrupt.glb"), ("points", "faces"),
        ("nan", "nan"), ("sphere", "no face found"), ("sphere", "--hint hints.json"),
    ],
)
def test_label_bad_mesh(tmp_path, capsys, case, words):
    mesh = _bad_meshes(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "out.rig.json"
    code = main(["label", str(mesh), "-o", str(out), "-q"])
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2
    assert words.lower() in line.lower(), line
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, nothing left


def test_label_unwritable_output(tmp_path, capsys):
    code = main(["label", str(FIXTURE_FACE), "-o", str(tmp_path / "no" / "such" / "r.json")])
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2 and "does not exist" in line


def test_label_writes_rig_and_pictures_without_touching_input(tmp_path):
    before = FIXTURE_FACE.read_bytes()
    rig_path = tmp_path / "face.rig.json"
    code, _, err = run_cli("label", str(FIXTURE_FACE), "-o", str(rig_path))
    assert code == 0, err
    assert "feature points labelled" in err  # progress is shown
    rig = json.loads(rig_path.read_text())
    assert rig["format"] == "autofdp-rig" and rig["version"] == 1
    assert {"fdp", "missing", "fapu", "frame", "mesh", "regions", "facedeftables"} <= set(rig)
    for picture in ("face.overview.png", "face.regions.png"):
        assert (tmp_path / picture).stat().st_size > 10_000
    assert FIXTURE_FACE.read_bytes() == before
    assert not list(tmp_path.glob(".*.tmp"))
    # --keep-manual keeps a hand-placed point through relabelling.
    rig["fdp"]["9.3"].update(vertex=5, position=[0.0, 0.0, 0.0], source="manual")
    rig_path.write_text(json.dumps(rig))
    code, _, err = run_cli("label", str(FIXTURE_FACE), "-o", str(rig_path), "--keep-manual",
                           "-q", "--no-overview")
    assert code == 0, err
    kept = json.loads(rig_path.read_text())["fdp"]["9.3"]
    assert kept["source"] == "manual" and kept["vertex"] == 5


def test_animate_bad_inputs(tmp_path, capsys):
    bad_fap = tmp_path / "bad.fap"
    bad_fap.write_text("2.1 x 25 1\n0 0 1\n0 12\n")
    code = main(["animate", str(FIXTURE_FACE), str(tmp_path / "none.json"), str(bad_fap),
                 "-o", str(tmp_path / "o.mp4")])
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2 and "bad.fap:2" in line
    not_rig = tmp_path / "rig.json"
    not_rig.write_text("{not json")
    good_fap = Path(__file__).resolve().parents[1] / "autofdp" / "data" / "demo" / "demo_talk.fap"
    code = main(["animate", str(FIXTURE_FACE), str(not_rig), str(good_fap),
                 "-o", str(tmp_path / "o.mp4")])
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2 and "rig.json:1" in line
    assert not (tmp_path / "o.mp4").exists()


@needs_shared
def test_fap_info_json():
    code, out, err = run_cli("fap-info", str(FAPS / "vreng" / "jag.fap"), "--json")
    assert code == 0, err
    info = json.loads(out)
    assert info["version"] == "2.0" and info["fps"] == 5 and info["frames"] == 169
    assert info["duration"] == pytest.approx(169 / 5)
    assert 49 in info["faps"] and 1 not in info["faps"]


def test_label_z_up_mesh_with_up_and_front(tmp_path):
    """A Z-up copy of the bundled face labels with ``--up +z --front -y`` (a value argparse
    alone would take for an option) to the same points, rotated."""
    import shutil

    rotate = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # +Y up -> +Z up, +Z -> -Y
    lines = []
    for line in FIXTURE_FACE.read_text().splitlines():
        if line.startswith("v "):
            p = rotate @ np.array([float(t) for t in line.split()[1:4]])
            line = f"v {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}"
        lines.append(line)
    (tmp_path / "zup.obj").write_text("\n".join(lines) + "\n")
    for extra in (".mtl", ".png"):
        source = FIXTURE_FACE.with_suffix(extra)
        shutil.copy(source, tmp_path / source.name)
    code, _, err = run_cli("label", str(tmp_path / "zup.obj"), "-o", str(tmp_path / "z.json"),
                           "--up", "+z", "--front", "-y", "--no-regions", "--no-overview", "-q")
    assert code == 0, err
    code, _, err = run_cli("label", str(FIXTURE_FACE), "-o", str(tmp_path / "y.json"),
                           "--no-regions", "--no-overview", "-q")
    assert code == 0, err
    z, y = (json.loads((tmp_path / f).read_text()) for f in ("z.json", "y.json"))
    errors = [np.linalg.norm(rotate.T @ np.asarray(z["fdp"][k]["position"])
                             - np.asarray(e["position"])) for k, e in y["fdp"].items()]
    # The same renders up to float rounding: the same points (1 % of ES0 is ~0.06 units).
    assert np.median(errors) < 0.01 * y["fapu"]["ES0"]


def _raise_internal(*_args, **_kwargs):
    raise ZeroDivisionError("float division by zero\nsecond line of the message")


@pytest.mark.parametrize("debug_first", [False, True])
def test_an_unforeseen_exception_is_one_line_and_exit_3(tmp_path, monkeypatch, capsys,
                                                         debug_first):
    # A bug in the library (not an AutofdpError) must not reach the user as a traceback.
    import autofdp.workflow

    monkeypatch.setattr(autofdp.workflow, "label_to_files", _raise_internal)
    label = ["label", str(FIXTURE_FACE), "-o", str(tmp_path / "face.rig.json")]
    assert main(label) == 3
    line = _one_error_line(capsys.readouterr().err)
    assert line == ("autofdp: internal error: ZeroDivisionError: float division by zero "
                    "(run again with --debug for the traceback)")
    assert main(["--debug", *label] if debug_first else [*label, "--debug"]) == 3
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "_raise_internal" in err
    assert err.strip().splitlines()[-1].startswith("autofdp: internal error: ZeroDivisionError")


@pytest.mark.parametrize("signum, code", [("SIGINT", 130), ("SIGTERM", 143), ("SIGHUP", 129)])
def test_a_signal_wrapped_by_ctypes_is_still_the_signal(monkeypatch, capsys, signum, code):
    # A signal arriving while ctypes converts a call's arguments (OpenGL's, mid-render) is
    # re-raised as ctypes.ArgumentError("argument 2: KeyboardInterrupt: "); the animate signal
    # test once caught it there and got "internal error", exit 3, instead of the signal's exit.
    import argparse
    import ctypes
    import signal

    import autofdp.cli as cli

    def raising(_args):
        number = getattr(signal, signum)
        handler = cli._interrupt if number == signal.SIGINT else cli._terminate
        try:
            handler(number, None)
        except BaseException as exc:  # what ctypes does with it
            raise ctypes.ArgumentError(f"argument 2: {type(exc).__name__}: {exc}") from None

    def parser():
        p = argparse.ArgumentParser()
        p.set_defaults(func=raising, debug=False)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main([]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no partial output left" in err[0]
