"""Capture: speed at 640x480 and the round trips against known FAPs (the issue's acceptance).

    python benchmarks/bench_capture.py [--meshes ict makehuman ...] [--out DIR [--reuse]]

For each mesh: label it, render ``fixtures/capture_clips.py``'s clips as autofdp's own animate
does (640x480, 25 frames/s; ``render_clip``: an untextured mesh's eyeballs get a drawn iris, as a
camera would see one), capture them, and print per FAP the Pearson r against the FAPs
that made the video, the peak head yaw in degrees against the truth, and the largest jaw reading
while the head turns. ``corpus`` is motion no one here made (Xface, VREng), ``facing`` the same
with the head held still (what the turns cost); ``sides`` the project's own one-event-at-a-time
clip. Speed: decoding, tracking and FAPs of the 640x480 corpus
video, frames/s, best of 2 (the machine's other load is printed with it). ``--reuse`` takes the
rigs and videos already in ``--out`` (same meshes and clips) instead of labelling and rendering
again: the capture is still run on every video.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO / "fixtures"))
SHARED = REPO.parent / "shared" / "corpus"
MESHES = {
    "ict": SHARED / "meshes" / "ict_facekit" / "generic_neutral_mesh.obj",
    "makehuman": SHARED / "meshes" / "makehuman_base" / "base.obj",
    "lee_perry_smith": SHARED / "meshes" / "lee_perry_smith" / "LeePerrySmith.glb",
    "canonical": SHARED / "meshes" / "mediapipe_canonical" / "canonical_face_model.obj",
}
#: The FAPs the acceptance names, by group.
GROUPS = {"jaw": [3], "lids": [19, 20], "smile": [12, 13, 59, 60],
          "brows": [31, 32, 33, 34, 35, 36], "head": [48, 49, 50]}


def correlations(captured, truth) -> dict[int, float]:
    """Pearson r per FAP over the frames both transmit (NaN when either is constant)."""
    n = min(captured.n_frames, truth.n_frames)
    out = {}
    for fap in captured.faps_used:
        m = captured.mask[:n, fap] & truth.mask[:n, fap]
        a, b = captured.values[:n, fap][m], truth.values[:n, fap][m]
        out[fap] = float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else np.nan
    return out


def render(mesh_path: Path, rig_path: Path, stream, out: Path, reuse: bool = False) -> Path:
    """Render ``stream`` to ``out`` (and its FAPs beside it); with ``reuse``, an ``out`` that is
    there already is kept."""
    import capture_clips

    from autofdp.animate.fapfile import write_fap

    if reuse and out.exists():
        return out
    write_fap(stream, out.with_suffix(".fap"))
    return capture_clips.render_clip(mesh_path, rig_path, stream, out)


def speed(video: Path) -> float:
    from autofdp.capture.take import capture_video
    from autofdp.capture.tracking import FaceTracker

    tracker = FaceTracker()  # the models load once, outside the clock
    best = 0.0
    for _ in range(2):
        tracker.previous = None
        t0 = time.perf_counter()
        take = capture_video(video, tracker=tracker)
        best = max(best, take.stream.n_frames / (time.perf_counter() - t0))
    return best


def round_trip(name: str, work: Path, reuse: bool = False) -> dict:
    import capture_clips

    from autofdp.capture.take import capture_video
    from autofdp.workflow import label_to_files

    rig = work / f"{name}.rig.json"
    if not (reuse and rig.exists()):
        label_to_files(MESHES[name], rig, overview=False)
    figures = {}
    corpus = capture_clips.corpus_stream(SHARED / "fap")
    for clip, stream in (("corpus", corpus), ("facing", capture_clips.facing(corpus)),
                         ("sides", capture_clips.sides_stream())):
        video = render(MESHES[name], rig, stream, work / f"{name}_{clip}.mp4", reuse)
        take = capture_video(video)
        r = correlations(take.stream, stream)
        figures[f"{name}_{clip}_r"] = r
        yaw_true = np.degrees(np.abs(stream.values[:, 49]).max() * 1e-5)
        yaw_cap = np.degrees(np.abs(take.stream.values[:, 49]).max() * 1e-5)
        figures[f"{name}_{clip}_peak_yaw_deg"] = (yaw_cap, yaw_true)
        turning = (np.abs(stream.values[:, 49]) > 5000) & (stream.values[:, 3] < 5)
        if turning.any():
            figures[f"{name}_{clip}_jaw_while_turning"] = (
                float(take.stream.values[turning, 3].max()), float(stream.values[:, 3].max()))
        if clip == "corpus" and name == "ict":
            figures["speed_640x480_fps"] = speed(video)
    return figures


def round_trip_figures(names: list[str]) -> dict[str, float]:
    """Flat figures for ``benchmarks/run.py``: per mesh, the r of each group's FAPs, the yaw
    peaks and the speed."""
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            for key, value in round_trip(name, Path(tmp)).items():
                if isinstance(value, dict):
                    out.update({f"{key}_{fap}": v for fap, v in value.items()
                                if any(fap in faps for faps in GROUPS.values())})
                elif isinstance(value, tuple):
                    out[f"{key}_captured"], out[f"{key}_truth"] = (float(v) for v in value)
                else:
                    out[key] = float(value)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=["ict", "makehuman", "lee_perry_smith"])
    parser.add_argument("--out", type=Path, help="keep the videos here")
    parser.add_argument("--reuse", action="store_true",
                        help="take the rigs and videos already in --out")
    args = parser.parse_args(argv)
    if args.reuse and args.out is None:
        parser.error("--reuse needs --out")
    print(f"load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        work = args.out or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for name in args.meshes:
            figures = round_trip(name, work, args.reuse)
            for key, value in figures.items():
                if isinstance(value, dict):
                    print(key, " ".join(f"{g}: " + ",".join(
                        f"{f}={value.get(f, np.nan):.2f}" for f in faps)
                        for g, faps in GROUPS.items()))
                else:
                    print(key, value)
    print(f"load average after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
