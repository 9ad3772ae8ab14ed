"""Orchestration of ``autofdp animate``: FAP stream + rig -> MP4, frames, OBJs, GLB, sheet, player.

Only calls the stages: :mod:`autofdp.animate.deform` (positions),
:mod:`autofdp.render.renderer` (images), :mod:`autofdp.animate.video`,
:mod:`autofdp.animate.objseq`, :mod:`autofdp.animate.gltf`, :mod:`autofdp.animate.sheet`,
:mod:`autofdp.animate.player`. Every frame is deformed once per pass and rendered once, whatever
number of image outputs (MP4, PNG frames, sheet) want it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import numpy as np

from autofdp.animate.deform import Deformer
from autofdp.animate.fapstream import fill_lip_pairs
from autofdp.animate.gltf import write_glb
from autofdp.animate.objseq import frame_name, write_obj_sequence
from autofdp.animate.sheet import choose_frames, compose_sheet, frame_label, write_sheet
from autofdp.animate.video import check_size, check_wav, face_camera, write_mp4
from autofdp.errors import OutputError
from autofdp.io.mesh import input_files
from autofdp.io.output import StagedOutputs, check_output_paths, staged_dir
from autofdp.io.rigfile import check_rig_for_mesh

logger = logging.getLogger(__name__)

Progress = Callable[[int, int], None]

#: Frames on the contact sheet.
SHEET_FRAMES = 12


def stream_values(stream) -> np.ndarray:
    """Low-level values ``(f, 69) float64`` of a stream, with FAP 1/2 expanded when present.

    A lip FAP the stream never transmits plays as its inner/outer twin
    (:func:`autofdp.animate.fapstream.fill_lip_pairs`).

    Anything with ``values``, ``fps`` and ``frame_numbers`` is accepted; a
    :class:`autofdp.animate.fapfile.FapStream` goes through
    :func:`autofdp.animate.highlevel.expand_highlevel`.
    """
    if hasattr(stream, "mask") and dataclasses.is_dataclass(stream):
        values, mask, filled = fill_lip_pairs(stream.values, stream.mask)
        if filled:  # the workflow says which (workflow.report_lip_pairs)
            stream = dataclasses.replace(stream, values=values, mask=mask)
    if hasattr(stream, "viseme") and hasattr(stream, "expression"):
        from autofdp.animate.highlevel import expand_highlevel

        return np.asarray(expand_highlevel(stream), np.float64)
    return np.asarray(stream.values, np.float64)


def animate(
    mesh,
    rig: Mapping,
    stream,
    *,
    video: str | os.PathLike[str] | None = None,
    frames_dir: str | os.PathLike[str] | None = None,
    obj_dir: str | os.PathLike[str] | None = None,
    glb: str | os.PathLike[str] | None = None,
    sheet: str | os.PathLike[str] | None = None,
    wav: str | os.PathLike[str] | None = None,
    size: tuple[int, int] = (640, 480),
    play: bool = False,
    progress: Progress | None = None,
) -> dict:
    """Play a FAP stream on a labelled mesh and write the requested outputs.

    Parameters
    ----------
    mesh : FaceMesh
        The mesh the rig was made for.
    rig : mapping
        The rig (``facedeftables``, ``rotations``, ``fapu``, ``frame``).
    stream : FapStream or similar
        ``values (f, 69)``, ``fps``, ``frame_numbers (f,)``.
    video : path, optional
        H.264 MP4 at the stream's rate.
    frames_dir : path, optional
        Folder of PNG frames ``frame_00000.png`` ...
    obj_dir : path, optional
        Folder of OBJ frames (file-order vertices, the file's faces and UVs).
    glb : path, optional
        GLB with morph targets and the stream as animation.
    sheet : path, optional
        Contact-sheet PNG of :data:`SHEET_FRAMES` frames.
    wav : path, optional
        Audio muxed into ``video``.
    size : (int, int)
        Rendered ``(width, height)``, even.
    play : bool
        Open the live player (needs a display).
    progress : callable, optional
        ``progress(done, total)`` over all passes.

    Returns
    -------
    dict
        ``frames``, ``fps``, ``paths`` (output name -> path), ``timings`` (seconds:
        ``setup``, ``deform``, ``upload``, ``draw``, ``encode``, ``obj``, ``glb``, ``total``) and
        ``per_frame_ms`` of the render pass (``deform``, ``upload``, ``draw``, ``encode``).

    Raises
    ------
    OutputError, RigError, PlayerError
    """
    t_start = time.perf_counter()
    check_output_paths(
        {"video": ("video", video), "glb": ("glb", glb), "sheet": ("picture", sheet),
         "obj_dir": ("folder", obj_dir), "frames_dir": ("folder", frames_dir)},
        {f"input {f.name}": f for f in input_files(mesh.path)} | {"WAV file": wav},
    )
    if wav is not None and video is None:
        raise OutputError("a WAV file is only used with a video output (-o out.mp4)")
    if wav is not None:
        check_wav(wav)  # before the render, not after it
    values = stream_values(stream)
    fps, frame_numbers = float(stream.fps), np.asarray(stream.frame_numbers)
    check_rig_for_mesh(rig, mesh)
    deformer = Deformer(mesh.vertices, rig)
    timings: dict[str, float] = {"setup": time.perf_counter() - t_start}
    paths: dict[str, str] = {}
    count = len(values)
    passes = int(bool(video or frames_dir or sheet)) + int(obj_dir is not None) + int(play)
    tracker = _Tracker(progress, count * max(passes, 1))

    with StagedOutputs() as staged:
        stage = {name: None if final is None else staged.path(final)
                 for name, final in (("video", video), ("frames_dir", frames_dir),
                                     ("obj_dir", obj_dir), ("glb", glb), ("sheet", sheet))}
        if video or frames_dir or sheet:
            _render_pass(mesh, rig, deformer, values, frame_numbers, fps, size, stage["video"],
                         stage["frames_dir"], _highlevel_notes(stream, len(values)),
                         stage["sheet"], wav, timings, tracker)
        if obj_dir is not None:
            t0 = time.perf_counter()
            written = write_obj_sequence(stage["obj_dir"], mesh,
                                         _frames(deformer, values, timings), count,
                                         progress=lambda k: tracker.step())
            timings["obj"] = time.perf_counter() - t0
            logger.info("%d OBJ frames in %.2f s", len(written), timings["obj"])
        if glb is not None:
            t0 = time.perf_counter()
            write_glb(stage["glb"], mesh, deformer, values, frame_numbers, fps)
            timings["glb"] = time.perf_counter() - t0
    # The block has moved every output into place together.
    paths.update({name: str(final) for name, final in (
        ("video", video), ("frames_dir", frames_dir), ("sheet", sheet), ("obj_dir", obj_dir),
        ("glb", glb)) if final is not None})
    if play:
        from autofdp.animate.player import play as play_window

        play_window(mesh, deformer, values, fps, progress=lambda k, n: tracker.step())
    timings["total"] = time.perf_counter() - t_start
    per_frame = {
        key: 1e3 * timings[key] / count
        for key in ("deform", "upload", "draw", "encode")
        if key in timings and count
    }
    return {"frames": count, "fps": fps, "paths": paths, "timings": timings,
            "per_frame_ms": per_frame}


class _Tracker:
    """Counts steps over all passes and forwards ``(done, total)`` to the user's callback."""

    def __init__(self, callback: Progress | None, total: int) -> None:
        self.callback, self.total, self.done = callback, total, 0

    def step(self) -> None:
        self.done += 1
        if self.callback is not None:
            self.callback(self.done, self.total)


def _frames(deformer: Deformer, values: np.ndarray, timings: dict[str, float]) -> Iterator:
    """Positions ``(n, 3) float32`` per frame, deformed block by block (time in ``deform``)."""
    blocks = deformer.blocks(values)
    while True:
        t0 = time.perf_counter()
        item = next(blocks, None)
        timings["deform"] = timings.get("deform", 0.0) + time.perf_counter() - t0
        if item is None:
            return
        yield from item[1]


def _highlevel_notes(stream, count: int) -> list[str]:
    """What FAP 2 (expression) and FAP 1 (viseme) show in each frame, for the sheet's labels."""
    from autofdp.animate.highlevel import EXPRESSION_IDS

    names = {v: k for k, v in EXPRESSION_IDS.items()}
    notes = [""] * count
    expression = getattr(stream, "expression", None)
    viseme = getattr(stream, "viseme", None)
    for k in range(count):
        parts = []
        if expression is not None and expression[k, 0] > 0 and expression[k, 1] > 0:
            parts.append(f"{names.get(int(expression[k, 0]), expression[k, 0])} "
                         f"{int(expression[k, 1])}/63")
        if viseme is not None and viseme[k, 0] > 0:
            parts.append(f"viseme {int(viseme[k, 0])}")
        notes[k] = "  ".join(parts)
    return notes


def _render_pass(mesh, rig, deformer, values, frame_numbers, fps, size, video, frames_dir,
                 notes, sheet, wav, timings, tracker) -> None:
    """Deform, render once per frame, and fan the images out to MP4, PNG frames and sheet."""
    from autofdp.render.renderer import VIDEO_SETTINGS, Renderer

    width, height = check_size(*size)
    count = len(values)
    picks = set(choose_frames(count, SHEET_FRAMES).tolist()) if sheet else set()
    kept: dict[int, np.ndarray] = {}
    with contextlib.ExitStack() as stack:
        stage = stack.enter_context(staged_dir(frames_dir)) if frames_dir else None
        # One sample + FXAA: 2.5x faster than 4x MSAA on llvmpipe and hard to tell apart.
        renderer = stack.enter_context(Renderer(mesh, width, height, **VIDEO_SETTINGS))
        camera = face_camera(deformer.neutral, rig, width, height)
        if video is None and frames_dir is None:
            # Sheet only: render just its frames.
            source = ((k, deformer.deform_frame(values[k])) for k in sorted(picks))
        else:
            source = enumerate(_frames(deformer, values, timings))

        def images() -> Iterator[np.ndarray]:
            for k, positions in source:
                image = renderer.draw(positions, camera)
                for key in ("upload", "draw"):
                    timings[key] = timings.get(key, 0.0) + renderer.timing[key]
                if stage is not None:
                    _save_png(stage / frame_name("frame", k, count, ".png"), image)
                if k in picks:
                    kept[k] = image
                tracker.step()
                yield image

        if video is not None:
            write_mp4(video, images(), (width, height), fps, wav=wav, timing=timings)
        else:
            for _ in images():
                pass
    if sheet:
        order = sorted(kept)
        labels = [f"{frame_label(int(frame_numbers[k]), fps)}  {notes[k]}".rstrip()
                  for k in order]
        write_sheet(sheet, compose_sheet([kept[k] for k in order], labels))


def _save_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    # compress_level 1: PNG frames are an intermediate; zlib level 6 costs 3x the time.
    Image.fromarray(image).save(path, compress_level=1)
