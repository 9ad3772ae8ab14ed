"""The ``autofdp`` command line: a thin layer over the library.

Every subcommand catches the library's base error once, prints ``autofdp: Type: message`` on
one line and exits with status 2; anything else is a bug, printed as one ``autofdp: internal
error`` line with exit status 3 (``--debug`` adds the traceback). Progress goes to stderr unless
``--quiet``.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

from autofdp import __version__
from autofdp.errors import AutofdpError
from autofdp.io.output import check_writable, clear_stop, request_stop, stop_requested

logger = logging.getLogger("autofdp")


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived: unwinds like Ctrl-C, so every temporary output is removed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _terminate(signum: int, _frame) -> None:
    stop = Terminated(signum)
    request_stop(stop)  # in case Python swallows the exception below (see io.output)
    raise stop


def _interrupt(_signum: int, _frame) -> None:
    stop = KeyboardInterrupt()
    request_stop(stop)
    raise stop


def _stopped(stop: BaseException) -> int:
    """Say that a signal stopped the run (one line); its exit status."""
    if isinstance(stop, Terminated):
        print(f"autofdp: stopped by {stop} (no partial output left)", file=sys.stderr)
        return 128 + stop.signum
    print("autofdp: interrupted (no partial output left)", file=sys.stderr)
    return 130


class Reporter:
    """Progress lines on stderr, with the time since start; silent when quiet."""

    def __init__(self, quiet: bool) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:6.2f}s] {message}", file=sys.stderr)


def _orientation(args: argparse.Namespace):
    from autofdp.io.mesh import orientation_matrix

    if args.up is None and args.front is None:
        return None
    try:
        return orientation_matrix(args.up or "+y", args.front or "+z")
    except ValueError as exc:
        raise AutofdpError(f"--up/--front: {exc}") from None


def label_command(args: argparse.Namespace) -> int:
    """``autofdp label``: label a mesh and write the rig, overview and regions pictures."""
    from autofdp.workflow import label_to_files

    report = Reporter(args.quiet)
    mesh_path = Path(args.mesh)
    rig_path = Path(args.output) if args.output else mesh_path.with_suffix(".rig.json")
    check_writable(rig_path)
    rig = label_to_files(
        mesh_path,
        rig_path,
        texture=args.texture,
        orientation=_orientation(args),
        auto_orient=args.auto_orient,
        hint=Path(args.hint) if args.hint else None,
        keep_manual=args.keep_manual,
        regions=not args.no_regions,
        overview=not args.no_overview,
        report=report,
    )
    return _doubt_status(rig, rig_path)


def _doubt_status(rig: dict, rig_path: Path) -> int:
    """Print the rig's doubts (even with --quiet); 0, or :data:`DOUBTFUL` when there are some."""
    doubts = rig["labelling"].get("doubts", [])
    if not doubts:
        return 0
    # Doubts go to stderr even with --quiet: the rig is written, but its labels may be wrong.
    for doubt in doubts:
        fdps = f" [{' '.join(doubt['fdps'])}]" if doubt["fdps"] else ""
        print(f"autofdp: doubt: {doubt['code']}: {doubt['message']}{fdps}", file=sys.stderr)
    print(f"autofdp: {rig_path} written but doubtful ({len(doubts)} doubts): look at its "
          "overview picture, correct it in `autofdp review`, or label again with --hint "
          "hints.json (the eye centres, nose tip and mouth corners)", file=sys.stderr)
    return DOUBTFUL


#: Exit status of ``label`` when the rig is written but the self-check doubts it.
DOUBTFUL = 4


def review_command(args: argparse.Namespace) -> int:
    """``autofdp review``: open the review window."""
    if args.hints:
        from autofdp.review.hint_window import pick_hints
        from autofdp.workflow import hints_then_label

        mesh_path = Path(args.mesh)
        rig_path = Path(args.rig) if args.rig else mesh_path.with_suffix(".rig.json")
        rig = hints_then_label(mesh_path, Path(args.hints), rig_path, texture=args.texture,
                               pick=lambda m, h: pick_hints(m, h, texture=args.texture),
                               report=Reporter(False))
        return 1 if rig is None else _doubt_status(rig, rig_path)
    if not args.rig:
        raise AutofdpError("review: give the rig to review, or --hints HINTS.json to click the "
                           "five hints of a head that labelling failed on (or doubted)")
    from autofdp.review.window import run_review

    return run_review(Path(args.mesh), Path(args.rig), texture=args.texture)


def animate_command(args: argparse.Namespace) -> int:
    """``autofdp animate``: play a FAP file on a labelled mesh."""
    from autofdp.workflow import animate_to_files

    report = Reporter(args.quiet)
    animate_to_files(
        Path(args.mesh),
        Path(args.rig),
        Path(args.fap),
        video=Path(args.output) if args.output else None,
        glb=Path(args.glb) if args.glb else None,
        obj_dir=Path(args.obj_dir) if args.obj_dir else None,
        frames_dir=Path(args.frames_dir) if args.frames_dir else None,
        sheet=Path(args.sheet) if args.sheet else None,
        wav=Path(args.wav) if args.wav else None,
        size=_size(args.size),
        play=args.play,
        unmasked=args.unmasked,
        texture=args.texture,
        report=report,
    )
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise AutofdpError(f"--size must be WIDTHxHEIGHT like 640x480, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise AutofdpError(f"--size {text}: each side must be 16-8192 pixels")
    if w % 2 or h % 2:
        raise AutofdpError(f"--size {text}: both sides must be even (H.264 in yuv420p halves "
                           f"the colour resolution), e.g. {w + w % 2}x{h + h % 2}")
    return w, h


def capture_command(args: argparse.Namespace) -> int:
    """``autofdp capture``: FAPs from a video of a face."""
    from autofdp.workflow import capture_to_files

    capture_to_files(Path(args.video), Path(args.output), neutral_frames=args.neutral_frames,
                     neutral_frame=args.neutral_frame,
                     csv_path=Path(args.csv) if args.csv else None, report=Reporter(args.quiet))
    return 0


def fap_info_command(args: argparse.Namespace) -> int:
    """``autofdp fap-info``: describe a FAP file or a Live Link Face CSV."""
    from autofdp.animate.fapfile import fap_info, format_info, read_fap
    from autofdp.animate.livelink import is_live_link, read_live_link, take_info

    if is_live_link(args.fap):
        info, text = take_info(read_live_link(args.fap))
    else:
        info = fap_info(read_fap(args.fap))
        text = format_info(info)
    print(json.dumps(info) if args.json else text)
    return 0


def export_command(args: argparse.Namespace) -> int:
    """``autofdp export``: the rig's ARKit / viseme / FAP targets as a GLB or OBJs."""
    from autofdp.animate.targets import parse_sets
    from autofdp.workflow import export_to_files

    export_to_files(Path(args.mesh), Path(args.rig), args.output,
                    sets=parse_sets(args.targets), texture=args.texture,
                    report=Reporter(args.quiet))
    return 0


def convert_command(args: argparse.Namespace) -> int:
    """``autofdp convert``: Live Link Face CSV <-> .fap."""
    from autofdp.workflow import convert_file

    convert_file(Path(args.input), Path(args.output), unmasked=args.unmasked,
                 report=Reporter(args.quiet))
    return 0


def demo_command(args: argparse.Namespace) -> int:
    """``autofdp demo``: label the bundled head and photo face and animate them."""
    from autofdp.workflow import run_demo

    run_demo(Path(args.output), report=Reporter(args.quiet))
    return 0


def _add_mesh_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--texture", help="texture image to use (default: from the material or "
                   "an image beside the mesh)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``autofdp``."""
    parser = argparse.ArgumentParser(
        prog="autofdp",
        description="Make any 3D face mesh animatable with MPEG-4 facial animation.",
    )
    parser.add_argument("--version", action="version", version=f"autofdp {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="print the traceback of an internal error")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # --debug is accepted after the subcommand too; SUPPRESS keeps it from resetting the top flag.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="print the traceback of an internal error")

    p = sub.add_parser("label", parents=[common], help="label the MPEG-4 feature points of a mesh")
    p.add_argument("mesh", help="OBJ, PLY, STL, OFF, GLB or GLTF file")
    p.add_argument("-o", "--output", help="rig file to write (default MESH.rig.json)")
    _add_mesh_options(p)
    p.add_argument("--up", help="the mesh's up axis: +x -x +y -y +z -z (default +y)")
    p.add_argument("--front", help="the axis the face looks along (default +z)")
    p.add_argument("--auto-orient", action="store_true",
                   help="try the 24 axis-aligned orientations and keep the best")
    p.add_argument("--hint", metavar="HINTS.json",
                   help="the two eye centres, the nose tip and the two mouth corners as 3D "
                   "points in the mesh's coordinates, for a head the detector does not find")
    p.add_argument("--keep-manual", action="store_true",
                   help="keep the FDPs marked manual in an existing rig at --output")
    p.add_argument("--no-regions", action="store_true",
                   help="labels and FAPU only: skip influence regions and FaceDefTables")
    p.add_argument("--no-overview", action="store_true", help="do not write the pictures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=label_command)

    p = sub.add_parser("review", parents=[common], help="check and correct the labels in a window")
    p.add_argument("mesh")
    p.add_argument("rig", nargs="?",
                   help="the rig to review (with --hints: the rig to write, default MESH.rig.json)")
    p.add_argument("--hints", metavar="HINTS.json",
                   help="click the two eye centres, the nose tip and the two mouth corners, "
                   "write them to HINTS.json and label the mesh with them (for a head labelling "
                   "failed on or doubted)")
    _add_mesh_options(p)
    p.set_defaults(func=review_command)

    p = sub.add_parser("animate", parents=[common], help="play a FAP file on a labelled mesh")
    p.add_argument("mesh")
    p.add_argument("rig")
    p.add_argument("fap", help="MPEG-4 .fap text file, or a Live Link Face CSV take")
    p.add_argument("-o", "--output", help="MP4 video to write (H.264)")
    p.add_argument("--glb", help="GLB with one morph target per FAP and the animation")
    p.add_argument("--obj-dir", help="folder for an OBJ sequence")
    p.add_argument("--frames-dir", help="folder for PNG frames")
    p.add_argument("--sheet", help="contact sheet PNG (default: beside the video)")
    p.add_argument("--wav", help="audio to mux into the video")
    p.add_argument("--size", default="640x480", help="video size WIDTHxHEIGHT (default 640x480)")
    p.add_argument("--play", action="store_true", help="live playback window (needs a display)")
    p.add_argument("--unmasked", choices=("hold", "zero"), default="hold",
                   help="value of a FAP a frame does not transmit (default hold: the last one)")
    _add_mesh_options(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=animate_command)

    p = sub.add_parser("export", parents=[common],
                       help="write ARKit / Oculus viseme / FAP blend-shape targets")
    p.add_argument("mesh")
    p.add_argument("rig")
    p.add_argument("-o", "--output", required=True,
                   help="GLB to write, or a folder (ending in /) for one OBJ per target")
    p.add_argument("--targets", default="arkit,visemes",
                   help="comma-separated sets: arkit, visemes, faps (default arkit,visemes)")
    _add_mesh_options(p)
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=export_command)

    p = sub.add_parser("convert", parents=[common],
                       help="Live Link Face CSV -> .fap, or .fap -> Live Link Face CSV")
    p.add_argument("input", help="a Live Link Face CSV (by its header) or a .fap file")
    p.add_argument("-o", "--output", required=True, help="the .fap or .csv to write")
    p.add_argument("--unmasked", choices=("hold", "zero"), default="hold",
                   help="FAP input: value of a FAP a frame does not transmit (default hold)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=convert_command)

    p = sub.add_parser("capture", parents=[common], help="FAPs from a video of a face")
    p.add_argument("video", help="any video ffmpeg reads (one face, starting at rest)")
    p.add_argument("-o", "--output", required=True, help=".fap file to write")
    p.add_argument("--csv", help="also the take as Live Link Face ARKit weights (.csv)")
    neutral = p.add_mutually_exclusive_group()
    neutral.add_argument("--neutral-frames", type=int, metavar="N",
                         help="the neutral is the mean of the first N frames with a face "
                         "(default 10)")
    neutral.add_argument("--neutral-frame", type=int, metavar="K",
                         help="the neutral is frame K (0-based)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=capture_command)

    p = sub.add_parser("fap-info", parents=[common],
                       help="describe a FAP file or a Live Link Face CSV")
    p.add_argument("fap")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=fap_info_command)

    p = sub.add_parser("demo", parents=[common],
                       help="label the bundled head and photo face and animate them")
    p.add_argument("-o", "--output", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=demo_command)
    return parser


def _join_axis_values(argv: list[str]) -> list[str]:
    """``--front -y`` -> ``--front=-y``: argparse would take ``-y`` for an option."""
    out: list[str] = []
    for token in argv:
        if out and out[-1] in ("--up", "--front") and token.lower() in ("-x", "-y", "-z"):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``autofdp`` console script."""
    parser = build_parser()
    args = parser.parse_args(_join_axis_values(list(sys.argv[1:] if argv is None else argv)))
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    # A signal the parent chose to ignore stays ignored (nohup's SIGHUP).
    handlers = {signal.SIGTERM: _terminate, signal.SIGHUP: _terminate, signal.SIGINT: _interrupt}
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()
                if signal.getsignal(sig) is not signal.SIG_IGN}
    clear_stop()
    try:
        code = int(args.func(args) or 0)
        swallowed = stop_requested()
        if swallowed is not None:  # a stop that Python swallowed after the outputs were written
            raise swallowed
        return code
    except AutofdpError as exc:
        print(f"autofdp: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as exc:
        return _stopped(exc)
    except Exception as exc:  # a bug: one line, not a traceback, unless asked for
        stop = stop_requested()
        if stop is not None:
            # The signal, wrapped on its way: ctypes re-raises an exception from converting a
            # call's arguments (OpenGL's, mid-render) as "ArgumentError: argument 2: ...".
            return _stopped(stop)
        if args.debug:
            traceback.print_exc()
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else "(no message)"
        print(f"autofdp: internal error: {type(exc).__name__}: {message} "
              "(run again with --debug for the traceback)", file=sys.stderr)
        return 3
    finally:
        clear_stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
