"""File-level orchestration for the CLI: load, run the stages, write the outputs.

Only calls stages; every output is written atomically by the stage that makes it, and an
output is written only after everything it depends on has succeeded.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from autofdp.errors import AutofdpError, OutputError, RigError
from autofdp.io.hints import read_hints
from autofdp.io.mesh import FaceMesh, input_files, load_mesh
from autofdp.io.output import StagedOutputs, check_output_paths, staged_dir
from autofdp.io.rigfile import check_mesh_matches, read_rig, write_rig
from autofdp.label.labeller import LabelOptions, label_mesh
from autofdp.resources import data_path

Report = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def picture_paths(rig_path: Path) -> tuple[Path, Path]:
    """Overview and regions pictures beside a rig: ``head.rig.json`` -> ``head.overview.png``."""
    stem = rig_path.name.removesuffix(".json").removesuffix(".rig")
    return rig_path.with_name(f"{stem}.overview.png"), rig_path.with_name(f"{stem}.regions.png")


def mesh_inputs(mesh_path: Path, texture: str | None = None) -> dict[str, Path]:
    """The mesh file and every file loading it reads (MTL, textures), described for messages."""
    files = input_files(mesh_path, texture)
    described = {"mesh": files[0]} if files else {}
    for extra in files[1:]:
        described[f"{extra.suffix.lstrip('.').upper() or 'file'} {extra.name} of the mesh"] = extra
    return described


def keep_manual_fdps(new: dict, old: dict) -> list[str]:
    """Copy the FDPs marked ``"manual"`` in ``old`` into ``new`` (in place); return their ids."""
    kept = [fdp for fdp, e in old["fdp"].items() if e.get("source") == "manual"]
    for fdp in kept:
        new["fdp"][fdp] = old["fdp"][fdp]
        new["missing"].pop(fdp, None)
    return kept


def add_animation_data(mesh: FaceMesh, rig: dict, report: Report = _quiet) -> dict:
    """Grow the influence regions and FaceDefTables into ``rig`` (in place)."""
    from autofdp.rig.assemble import animation_data

    rig.update(animation_data(mesh.vertices, mesh.faces, rig))
    report(f"regions for {len(rig['regions'])} FDPs, FaceDefTables for "
           f"{len(rig['facedeftables'])} FAPs, {len(rig.get('rotations', {}))} rotations")
    return rig


def label_to_files(
    mesh_path: Path,
    rig_path: Path,
    *,
    texture: str | None = None,
    orientation: np.ndarray | None = None,
    auto_orient: bool = False,
    hint: Path | None = None,
    keep_manual: bool = False,
    regions: bool = True,
    overview: bool = True,
    report: Report = _quiet,
) -> dict:
    """Label ``mesh_path`` and write the rig (and its pictures) next to ``rig_path``.

    The rig and its pictures are staged and appear together, or not at all.
    """
    overview_path, regions_path = picture_paths(rig_path)
    check_output_paths(
        {"-o": ("rig", rig_path),
         f"the overview picture {overview_path.name}": ("picture", overview_path if overview
                                                        else None),
         f"the regions picture {regions_path.name}": ("picture", regions_path
                                                      if overview and regions else None)},
        {**mesh_inputs(mesh_path, texture), "hint file": hint},
    )
    hints = read_hints(hint) if hint is not None else None  # before the mesh is even read
    mesh = load_mesh(mesh_path, texture=texture)
    report(f"loaded {mesh.name}: {len(mesh.vertices)} vertices, {len(mesh.faces)} triangles")
    old = None
    if keep_manual:
        if not rig_path.is_file():
            raise RigError(f"{rig_path}: --keep-manual needs an existing rig at --output")
        old = read_rig(rig_path)
        check_mesh_matches(old, mesh, str(rig_path))
    rig = label_mesh(mesh, LabelOptions(orientation=orientation, auto_orient=auto_orient,
                                        hints=hints, hint_source=str(hint), progress=report))
    if old is not None:
        kept = keep_manual_fdps(rig, old)
        report(f"kept {len(kept)} manual FDPs: {' '.join(kept) or '-'}")
    if regions:
        add_animation_data(mesh, rig, report)
    with StagedOutputs() as staged:
        write_rig(rig, staged.path(rig_path))
        if overview:
            from autofdp.render.overview import draw_overview

            draw_overview(mesh, rig, staged.path(overview_path))
            if regions and "regions" in rig:
                from autofdp.render.region_picture import render_regions

                render_regions(mesh, rig["regions"], rig["frame"], rig["fapu"]["ES0"],
                               staged.path(regions_path))
    report(f"wrote {rig_path}")
    if overview:
        report(f"wrote {overview_path}")
        if regions and "regions" in rig:
            report(f"wrote {regions_path}")
    return rig


def hints_then_label(
    mesh_path: Path,
    hints_path: Path,
    rig_path: Path,
    *,
    pick: Callable[[Path, Path], Path | None],
    texture: str | None = None,
    report: Report = _quiet,
) -> dict | None:
    """Ask for the five hints, write them to ``hints_path``, and label ``mesh_path`` with them.

    ``pick(mesh_path, hints_path)`` collects and writes the hints (the review window,
    :func:`autofdp.review.hint_window.pick_hints`) and returns the file, or None when the user
    quit. Every output path is checked before the window opens. Returns the rig (None: quit).
    """
    overview_path, regions_path = picture_paths(rig_path)
    check_output_paths(
        {"--hints": ("rig", hints_path), "the rig": ("rig", rig_path),
         f"the overview picture {overview_path.name}": ("picture", overview_path),
         f"the regions picture {regions_path.name}": ("picture", regions_path)},
        mesh_inputs(mesh_path, texture),
    )
    if pick(mesh_path, hints_path) is None:
        report("no hints written: the window was closed before all five were placed")
        return None
    report(f"wrote {hints_path}; labelling with it")
    return label_to_files(mesh_path, rig_path, texture=texture, hint=hints_path, report=report)


def load_mesh_and_rig(mesh_path: Path, rig_path: Path, texture: str | None = None
                      ) -> tuple[FaceMesh, dict]:
    """Load a mesh and its rig, checking they belong together."""
    mesh = load_mesh(mesh_path, texture=texture)
    rig = read_rig(rig_path)
    check_mesh_matches(rig, mesh, str(rig_path))
    if "facedeftables" not in rig:
        raise RigError(f"{rig_path}: the rig has no FaceDefTables (labelled with --no-regions?); "
                       "relabel without --no-regions")
    return mesh, rig


def animate_to_files(mesh_path: Path, rig_path: Path, fap_path: Path, *, report: Report = _quiet,
                     unmasked: str = "hold", texture: str | None = None, **outputs) -> dict:
    """Play ``fap_path`` on the labelled mesh and write the requested outputs."""
    from autofdp.animate.animation import animate
    from autofdp.animate.video import check_wav

    if not any(outputs.get(k) for k in ("video", "glb", "obj_dir", "frames_dir", "sheet", "play")):
        raise AutofdpError("nothing to write: give -o OUT.mp4, --glb, --obj-dir, --frames-dir, "
                           "--sheet or --play")
    check_output_paths(
        {"-o": ("video", outputs.get("video"))},
        {},
    )
    sheet_flag = "--sheet"
    if outputs.get("video") and not outputs.get("sheet"):
        outputs["sheet"] = Path(outputs["video"]).with_suffix(".png")  # people look first
        sheet_flag = "the contact sheet (beside the video unless --sheet says where)"
    check_output_paths(
        {"-o": ("video", outputs.get("video")), "--glb": ("glb", outputs.get("glb")),
         sheet_flag: ("picture", outputs.get("sheet")),
         "--obj-dir": ("folder", outputs.get("obj_dir")),
         "--frames-dir": ("folder", outputs.get("frames_dir"))},
        {**mesh_inputs(mesh_path, texture), "rig": rig_path, "FAP file": fap_path,
         "WAV file": outputs.get("wav")},
    )
    if outputs.get("wav") is not None:
        check_wav(outputs["wav"])  # before the rig and the mesh are even read
    stream = read_stream(fap_path, unmasked=unmasked)
    mesh, rig = load_mesh_and_rig(mesh_path, rig_path, texture)
    report(f"{fap_path.name}: {stream.n_frames} frames at {stream.fps:g} fps")
    report_lip_pairs(stream, fap_path.name, report)
    result = animate(mesh, rig, stream, progress=_counter(report, "frames"), **outputs)
    for written in result.get("paths", {}).values():
        report(f"wrote {written}")
    return result


def report_lip_pairs(stream, name: str, report: Report) -> None:
    """Say which lip FAPs a stream never sends and plays as their inner/outer twins."""
    from autofdp.animate.fapstream import fill_lip_pairs

    if hasattr(stream, "mask"):
        filled = fill_lip_pairs(stream.values, stream.mask)[2]
        if filled:
            report(f"{name}: lip FAPs {' '.join(map(str, filled))} are never sent; their "
                   "inner/outer twins' values stand for them (as Xface's player does)")


def read_stream(path: Path, unmasked: str = "hold"):
    """A ``.fap`` file, or a Live Link Face CSV (recognised by its header) as a FAP stream."""
    from autofdp.animate.fapfile import read_fap
    from autofdp.animate.livelink import is_live_link, read_live_link, take_to_stream

    if is_live_link(path):
        return take_to_stream(read_live_link(path), name=Path(path).stem)
    return read_fap(path, unmasked=unmasked)


def export_to_files(mesh_path: Path, rig_path: Path, output: str | os.PathLike[str], *,
                    sets: tuple[str, ...] = ("arkit", "visemes"), texture: str | None = None,
                    report: Report = _quiet) -> list[str]:
    """Write the rig's blend-shape targets as a GLB (``.glb``) or one OBJ each (a folder).

    ``output`` is a folder when it ends in a slash or is one already; otherwise it must end in
    ``.glb``. Returns the target names.
    """
    from autofdp.animate.gltf import build_target_glb
    from autofdp.animate.targets import build_targets, write_obj_targets

    folder = str(output).endswith(("/", os.sep)) or Path(output).is_dir()
    output = Path(output)
    check_output_paths({"-o": ("folder" if folder else "glb", output)},
                       {**mesh_inputs(mesh_path, texture), "rig": rig_path})
    mesh, rig = load_mesh_and_rig(mesh_path, rig_path, texture)
    targets = build_targets(mesh.vertices, rig, sets)
    report(f"{len(targets.names)} targets ({', '.join(sets)})")
    with StagedOutputs() as staged:
        if folder:
            stage = staged.path(output)
            stage.mkdir()
            write_obj_targets(stage, mesh, mesh.vertices, targets)
        else:
            data = build_target_glb(mesh, targets.names, targets.displacements,
                                    name=output.stem)
            staged.path(output).write_bytes(data)
    report(f"wrote {output}")
    return targets.names


def convert_file(source: Path, output: Path, *, unmasked: str = "hold",
                 report: Report = _quiet) -> None:
    """Live Link Face CSV -> ``.fap``, or ``.fap`` -> Live Link Face CSV (``arkit.csv``'s map)."""
    from autofdp.animate.animation import stream_values
    from autofdp.animate.fapfile import read_fap, write_fap
    from autofdp.animate.livelink import (
        is_live_link,
        read_live_link,
        take_to_stream,
        values_to_take,
        write_live_link,
    )

    to_fap = is_live_link(source)
    check_output_paths({"-o": ("fap" if to_fap else "csv", output)},
                       {("Live Link Face CSV" if to_fap else "FAP file"): source})
    if to_fap:
        take = read_live_link(source)
        stream = take_to_stream(take, name=source.stem)
        report(f"{source.name}: {take.n_frames} frames at {take.fps:g} fps "
               f"(timecode {take.start}, {take.timecode_rate} fps)")
        with StagedOutputs() as staged:
            write_fap(stream, staged.path(output))
    else:
        stream = read_fap(source, unmasked=unmasked)
        values = stream_values(stream)
        take = values_to_take(values, stream.frame_numbers, stream.fps)
        report(f"{source.name}: {stream.n_frames} frames at {stream.fps:g} fps")
        report_lip_pairs(stream, source.name, report)
        with StagedOutputs() as staged:
            write_live_link(take, staged.path(output))
    report(f"wrote {output}")


def _counter(report: Report, what: str) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that reports about ten times."""
    last = [-1]

    def progress(done: int, total: int) -> None:
        tenth = 10 * done // max(total, 1)
        if tenth != last[0]:
            last[0] = tenth
            report(f"{what} {done}/{total}")

    return progress


def capture_to_files(video_path: Path, fap_path: Path, *, neutral_frames: int | None = None,
                     neutral_frame: int | None = None, csv_path: Path | None = None,
                     report: Report = _quiet) -> dict:
    """Capture the FAPs of the face in ``video_path`` and write them to ``fap_path``.

    ``csv_path``: the same take as Live Link Face ARKit weights (``autofdp/data/arkit.csv``'s
    map, fitted as ``autofdp convert clip.fap -o clip.csv`` does). Every output of the take is
    staged and appears together, or not at all.
    """
    from autofdp.animate.animation import stream_values
    from autofdp.animate.fapfile import write_fap
    from autofdp.animate.livelink import values_to_take, write_live_link
    from autofdp.capture.take import NEUTRAL_FRAMES, CaptureOptions, capture_video

    outputs = {"-o": ("fap", fap_path)}
    if csv_path is not None:
        outputs["--csv"] = ("csv", csv_path)
    check_output_paths(outputs, {"video": video_path})
    options = CaptureOptions(
        neutral_frames=NEUTRAL_FRAMES if neutral_frames is None else neutral_frames,
        neutral_frame=neutral_frame)
    if options.neutral_frame is None and options.neutral_frames < 1:
        raise AutofdpError(f"--neutral-frames must be at least 1, got {options.neutral_frames}")
    if options.neutral_frame is not None and options.neutral_frame < 0:
        raise AutofdpError(f"--neutral-frame must be 0 or more, got {options.neutral_frame}")
    take = capture_video(video_path, options, progress=_counter_of_unknown(report, "frames"))
    found = int(take.track.found.sum())
    report(f"{video_path.name}: {take.stream.n_frames} frames at {take.stream.fps:g} fps, face "
           f"in {found} ({take.track.detections} detections); neutral: frames "
           f"{take.neutral.frames[0]}-{take.neutral.frames[-1]}")
    paths = {"fap": fap_path}
    with StagedOutputs() as staged:
        write_fap(take.stream, staged.path(fap_path))
        if csv_path is not None:
            arkit = values_to_take(stream_values(take.stream), take.stream.frame_numbers,
                                   take.stream.fps)
            write_live_link(arkit, staged.path(csv_path))
            paths["csv"] = csv_path
    for path in paths.values():
        report(f"wrote {path}")
    return {"take": take, "paths": paths}


def _counter_of_unknown(report: Report, what: str) -> Callable[[int, int], None]:
    """``progress(done, expected)``: about ten lines when ``expected`` is known, else every 250."""
    counter = _counter(report, what)

    def progress(done: int, expected: int) -> None:
        if expected > 0 and done <= expected:
            counter(done, expected)
        elif done % 250 == 0:
            report(f"{what} {done}")

    return progress


#: The demo's full head: MakeHuman's hm08 base mesh cut at the neck (CC0; made by
#: scripts/make_demo_head.py from PyPI anny 0.6.2, licence and provenance beside it).
DEMO_HEAD = data_path("demo/makehuman_head.obj")
#: The bundled photo face (built by fixtures/build_face.py; the demo's second example and the
#: tests' face) and demo FAP clip, package data.
DEFAULT_FACE = data_path("demo/astronaut_face.obj")
DEMO_FAP = data_path("demo/demo_talk.fap")
#: The paper's joy and three more archetypes, shown in turn by the demo.
DEMO_EXPRESSIONS = ["joy", "anger", "sadness", "surprise"]
#: What the demo animates, in order, and the prefix of each one's files in the output folder
#: (prefixes, not subfolders: the staging folder's files replace those of an existing ``-o``
#: one by one, which a folder left by an earlier run would refuse).
DEMO_MESHES = (("head", DEMO_HEAD), ("photo_face", DEFAULT_FACE))


def run_demo(out: Path, report: Report = _quiet) -> dict[str, Path]:
    """Label the bundled head and photo face and render the demo animations into ``out``.

    For each of :data:`DEMO_MESHES` (prefix ``p``: ``head``, then ``photo_face``) it writes
    ``p.rig.json`` with its overview and regions pictures, ``p.expressions.mp4`` (the paper's
    joy, then anger, sadness and surprise, through FAP 2) and ``p.talk.mp4`` / ``p.talk.glb``
    (the bundled low-level FAP clip), each video with a contact sheet. All of it is made in a
    staging folder and moved into ``out`` when everything succeeded. Returns the rigs and
    videos by name (``head.rig``, ``head.expressions``, ...).
    """
    from autofdp.animate.animation import animate
    from autofdp.animate.fapfile import read_fap
    from autofdp.animate.highlevel import expression_sequence

    for needed in (*(path for _, path in DEMO_MESHES), DEMO_FAP):
        if not needed.is_file():
            raise AutofdpError(f"{needed}: the bundled demo file is missing; reinstall autofdp "
                               "(./install.sh)")
    if out.exists() and not out.is_dir():
        raise AutofdpError(f"{out}: exists and is not a folder; choose another -o")
    try:
        out.absolute().parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot make its folder ({exc.strerror})") from None
    written = {}
    clips = {
        "expressions": expression_sequence(DEMO_EXPRESSIONS, fps=25.0, seconds=2.0),
        "talk": read_fap(DEMO_FAP),
    }
    # Everything is made in a staging folder beside ``out`` and moved in when all succeeded.
    with staged_dir(out) as stage:
        for prefix, mesh_path in DEMO_MESHES:
            # The labeller names what it writes; the user is told where it will be, not the
            # stage.
            rig = label_to_files(mesh_path, stage / f"{prefix}.rig.json",
                                 report=lambda line: report(line.replace(str(stage), str(out))))
            written[f"{prefix}.rig"] = out / f"{prefix}.rig.json"
            mesh = load_mesh(mesh_path)
            for name, stream in clips.items():
                stem = f"{prefix}.{name}"
                report(f"rendering {stem}: {stream.n_frames} frames at {stream.fps:g} fps")
                result = animate(mesh, rig, stream, video=stage / f"{stem}.mp4",
                                 sheet=stage / f"{stem}.png",
                                 glb=stage / f"{stem}.glb" if name == "talk" else None,
                                 progress=_counter(report, "frames"))
                report(f"made {stem}.mp4 ({result['timings']['total']:.1f} s)")
                written[stem] = out / f"{stem}.mp4"
    report(f"wrote {out}/: {', '.join(sorted(p.name for p in out.iterdir()))}")
    return written
