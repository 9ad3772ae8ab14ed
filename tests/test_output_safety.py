"""A user's files are never overwritten, outputs never clobber each other, and a run that fails
or is stopped leaves nothing behind: every case on a copy of the bundled face, with the sha256
of every file in its folder compared before and after."""

from __future__ import annotations

import copy
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import FIXTURE_FACE, labelled

from autofdp.cli import main
from autofdp.errors import OutputError
from autofdp.io.rigfile import write_rig
from autofdp.workflow import add_animation_data

DEMO = FIXTURE_FACE.parent
FAP = DEMO / "demo_talk.fap"


def _snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> sha256 of every file under ``folder`` (hidden ones included)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def rig() -> dict:
    """The bundled face's rig with its regions and FaceDefTables (labelled once)."""
    mesh, labels = labelled("fixture")
    return add_animation_data(mesh, copy.deepcopy(labels))


@pytest.fixture()
def work(tmp_path: Path, rig: dict) -> Path:
    """A folder holding the face (OBJ, MTL, texture), its rig and the FAP clip."""
    for name in ("astronaut_face.obj", "astronaut_face.mtl", "astronaut_face.png"):
        shutil.copy(DEMO / name, tmp_path / name)
    shutil.copy(FAP, tmp_path / "talk.fap")
    write_rig(rig, tmp_path / "face.rig.json")
    return tmp_path


def _refused(capsys, args: list[str], folder: Path, *words: str) -> str:
    """Run the CLI, expect one error line and exit 2, and no file added, changed or removed."""
    before = _snapshot(folder)
    code = main(args)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    assert _snapshot(folder) == before
    return lines[0]


def _animate(work: Path, *extra: str, quiet: bool = True) -> list[str]:
    return ["animate", str(work / "astronaut_face.obj"), str(work / "face.rig.json"),
            str(work / "talk.fap"), *extra, *(["-q"] if quiet else [])]


# ------------------------------------------------------------------ outputs onto inputs
def test_the_default_contact_sheet_would_be_the_texture(work, capsys):
    # -o astronaut_face.mp4 puts the sheet at astronaut_face.png: the mesh's texture.
    _refused(capsys, _animate(work, "-o", str(work / "astronaut_face.mp4")), work,
             "the contact sheet", "astronaut_face.png", "input")


@pytest.mark.parametrize("option, target, words", [
    ("--sheet", "astronaut_face.png", ("--sheet", "PNG astronaut_face.png of the mesh")),
    ("--sheet", "link.png", ("--sheet", "input")),          # a link to the texture
    ("-o", "face.mp4 --glb same.mp4", ("--glb", ".glb")),
])
def test_an_output_that_is_an_input_is_refused(work, capsys, option, target, words):
    (work / "link.png").symlink_to(work / "astronaut_face.png")
    first, *rest = target.split()
    args = _animate(work, option, str(work / first), *[str(work / r) if not r.startswith("-")
                                                        else r for r in rest])
    if option == "--sheet":
        args += ["-o", str(work / "v.mp4")]
    _refused(capsys, args, work, *words)


def test_a_glb_mesh_is_not_replaced_by_the_glb_output(work, capsys):
    import trimesh

    glb = work / "head.glb"
    trimesh.load(work / "astronaut_face.obj", force="mesh").export(glb)
    _refused(capsys, ["animate", str(glb), str(work / "face.rig.json"), str(work / "talk.fap"),
                      "--glb", str(glb)], work, "--glb", "is the mesh")


def test_a_hard_link_to_the_fap_file_is_an_input(work, capsys):
    os.link(work / "talk.fap", work / "talk_copy.glb")
    _refused(capsys, _animate(work, "--glb", str(work / "talk_copy.glb")), work,
             "is the FAP file")


def test_label_onto_its_mesh_is_refused(work, capsys):
    _refused(capsys, ["label", str(work / "astronaut_face.obj"), "-o",
                      str(work / "astronaut_face.obj")], work, "-o", "must end in .json")


def test_label_onto_its_texture_named_as_json_is_refused(work, capsys):
    texture = work / "skin.json"
    shutil.copy(work / "astronaut_face.png", texture)
    _refused(capsys, ["label", str(work / "astronaut_face.obj"), "--texture", str(texture),
                      "-o", str(texture)], work, "-o", "input")


@pytest.mark.parametrize("flags, words", [
    (["-o", "{w}/astronaut_face.obj"], ("-o", "must end in .mp4")),
    (["-o", "{w}/face.rig.json"], ("-o", "must end in .mp4")),
    (["-o", "{w}/talk.fap"], ("-o", "must end in .mp4")),
    (["--glb", "{w}/astronaut_face.obj"], ("--glb", "must end in .glb")),
    (["-o", "{w}/out.glb"], ("-o", "--glb NAME.glb writes a GLB")),
    (["-o", "{w}/out.png"], ("-o", "--sheet NAME.png")),
    (["-o", "{w}/v.mp4", "--glb", "{w}/v.png"], ("--glb", "must end in .glb")),
    (["-o", "{w}/v.mp4", "--sheet", "{w}/v.mp4"], ("--sheet", "must end in .png")),
    (["-o", "{w}/v.mp4", "--sheet", "{w}/v.png", "--frames-dir", "{w}/v.png"],
     ("--frames-dir", "also where --sheet")),
    (["--frames-dir", "{w}/f", "--obj-dir", "{w}/f"], ("--frames-dir", "also where --obj-dir")),
    (["-o", "."], ("-o", "is a folder")),
    (["-o", "/"], ("-o", "is a folder")),
    (["-o", "{w}/v.mp4", "--size", "641x480"], ("--size 641x480", "even", "642x480")),
])
def test_outputs_that_clobber_each_other_or_inputs_are_refused(work, capsys, flags, words):
    args = _animate(work, *[f.format(w=work) for f in flags])
    _refused(capsys, args, work, *words)


# ------------------------------------------------------------------ nothing half-written
def test_a_failure_in_a_late_output_leaves_none_of_them(work, capsys, monkeypatch):
    # The GLB is written last; when it fails the MP4 and the sheet must not appear either.
    import autofdp.animate.animation

    def fail(*_args, **_kwargs):
        raise OutputError("simulated failure of the GLB writer")

    monkeypatch.setattr(autofdp.animate.animation, "write_glb", fail)
    _refused(capsys, _animate(work, "-o", str(work / "v.mp4"), "--glb", str(work / "v.glb"),
                              "--frames-dir", str(work / "frames")), work, "simulated")


def test_label_that_fails_on_its_pictures_leaves_no_rig(work, capsys, monkeypatch):
    import autofdp.render.overview

    def fail(*_args, **_kwargs):
        raise OutputError("simulated failure of the overview")

    monkeypatch.setattr(autofdp.render.overview, "draw_overview", fail)
    _refused(capsys, ["label", str(work / "astronaut_face.obj"), "-o",
                      str(work / "new.rig.json"), "-q"], work, "simulated")


def test_an_exception_before_the_first_frame_leaves_no_temporary_file(work, capsys, monkeypatch):
    import autofdp.render.renderer

    class Broken:
        def __init__(self, *args, **kwargs):
            raise OutputError("simulated renderer failure")

    monkeypatch.setattr(autofdp.render.renderer, "Renderer", Broken)
    _refused(capsys, _animate(work, "-o", str(work / "v.mp4")), work, "simulated")


def test_demo_into_a_folder_that_cannot_be_written(capsys):
    # /proc refuses new entries even to root (permission bits do not).
    code = main(["demo", "-o", "/proc/autofdp-demo", "-q"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "/proc" in lines[0], lines


def test_demo_names_the_files_where_they_end_up(tmp_path, capsys):
    # The demo is made in a staging folder and moved into -o at the end: what it prints names
    # the files in -o, not in the stage, which is gone by then.
    out = tmp_path / "demo_out"
    assert main(["demo", "-o", str(out)]) == 0
    printed = capsys.readouterr()
    lines = [line for line in (printed.out + printed.err).splitlines() if "wrote" in line]
    for rig in ("head.rig.json", "photo_face.rig.json"):
        assert any(str(out / rig) in line for line in lines), lines
    assert not [line for line in lines if ".tmp" in line], lines
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_two_runs_that_succeed_replace_outputs_whole(work):
    # A second run onto the same outputs replaces them (the usual re-render), all of them.
    args = _animate(work, "-o", str(work / "v.mp4"), "--size", "64x48")
    assert main(args) == 0
    first = _snapshot(work)
    assert main(args) == 0
    assert _snapshot(work).keys() == first.keys()
    assert not [p for p in work.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_animate_removes_every_temporary_file(work, signum):
    before = _snapshot(work)
    proc = subprocess.Popen(
        [sys.executable, "-m", "autofdp", *_animate(work, "-o", str(work / "v.mp4"),
                                                    "--frames-dir", str(work / "frames"),
                                                    "--glb", str(work / "v.glb"), quiet=False)],
        stderr=subprocess.PIPE, text=True,
        # As from a terminal: a non-interactive shell's background jobs start with SIGINT
        # ignored (POSIX), and an ignored signal stays ignored.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Wait until frames are being rendered (a progress line), then stop it.
    deadline = time.monotonic() + 120
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "frames 1" in line or time.monotonic() > deadline:
            break
    time.sleep(0.3)
    proc.send_signal(signum)
    rest = proc.stderr.read()
    code = proc.wait(timeout=60)
    assert code == 128 + signum, (seen, rest)
    # Progress lines ("[  1.2s] frames 10/100") may still arrive; then exactly one more line.
    last = [line for line in rest.splitlines() if line.strip() and not line.startswith("[")]
    assert len(last) == 1 and "Traceback" not in rest, rest
    assert "no partial output left" in last[0]
    assert _snapshot(work) == before
    assert sorted(p.name for p in work.iterdir()) == sorted(before), "a temporary file is left"


def test_a_signal_the_parent_ignores_stays_ignored(work):
    # nohup: SIGHUP is ignored on purpose, and the run must go on to the end.
    proc = subprocess.Popen(
        [sys.executable, "-m", "autofdp", *_animate(work, "-o", str(work / "v.mp4"),
                                                    "--size", "64x48", quiet=False)],
        stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    for line in proc.stderr:
        if "frames 1" in line:
            break
    proc.send_signal(signal.SIGHUP)
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 0, rest
    assert (work / "v.mp4").is_file() and (work / "v.png").is_file()


def test_a_stop_python_swallowed_still_keeps_the_outputs_out(tmp_path):
    # Python reports and drops an exception raised while it runs a __del__ or a C callback
    # ("Exception ignored in ..."): a SIGTERM handled there once let animate finish and exit 0.
    # The handlers also record the stop, and nothing is moved into place once one is recorded.
    from autofdp.io.output import StagedOutputs, clear_stop, request_stop, write_atomic

    stop = KeyboardInterrupt()
    request_stop(stop)
    try:
        with pytest.raises(KeyboardInterrupt):
            write_atomic(tmp_path / "a.txt", "x")
        with pytest.raises(KeyboardInterrupt), StagedOutputs() as staged:
            staged.path(tmp_path / "b.txt").write_text("y")
    finally:
        clear_stop()
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    write_atomic(tmp_path / "a.txt", "x")  # cleared: writes again
    assert (tmp_path / "a.txt").read_text() == "x"


def test_a_stop_swallowed_during_a_command_exits_as_the_signal(monkeypatch, capsys):
    import argparse

    import autofdp.cli as cli

    def swallowing(_args):
        try:
            cli._terminate(signal.SIGTERM, None)
        except BaseException:  # what "Exception ignored in ..." amounts to
            pass
        return 0

    def parser():
        p = argparse.ArgumentParser()
        p.set_defaults(func=swallowing, debug=False)
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main([]) == 128 + signal.SIGTERM
    assert "no partial output left" in capsys.readouterr().err
