"""Reading a video's frames with imageio-ffmpeg (any file its ffmpeg reads)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autofdp.errors import VideoError

#: Frame rate assumed when the container does not say (ffmpeg reports 0 or nothing).
DEFAULT_FPS = 25.0


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about a video.

    Attributes
    ----------
    path : Path
        The file.
    fps : float
        Frames per second (> 0; :data:`DEFAULT_FPS` when the file does not say).
    size : (int, int)
        Width, height in pixels.
    frames : int
        The expected number of frames (from the duration; 0 when unknown), for progress lines.
    """

    path: Path
    fps: float
    size: tuple[int, int]
    frames: int


def open_video(path: str | os.PathLike[str]) -> tuple[VideoInfo, Iterator[np.ndarray]]:
    """Open a video; return its description and an iterator over its frames.

    Parameters
    ----------
    path : str or path-like
        Any video ffmpeg reads.

    Returns
    -------
    info : VideoInfo
    frames : iterator of (h, w, 3) uint8
        RGB frames in display order, decoded one at a time (the video is never held whole).

    Raises
    ------
    VideoError
        The file is missing, a folder, empty, or not a video ffmpeg can decode.
    """
    import imageio_ffmpeg

    path = Path(path)
    if not path.exists():
        raise VideoError(f"{path}: no such file")
    if path.is_dir():
        raise VideoError(f"{path}: is a folder; give a video file")
    if path.stat().st_size == 0:
        raise VideoError(f"{path}: is empty")
    reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    try:
        meta = next(reader)
    except (OSError, RuntimeError, StopIteration) as exc:
        reader.close()
        first = str(exc).strip().splitlines()
        why = first[-1] if first else "ffmpeg cannot read it"
        raise VideoError(f"{path}: not a video ffmpeg can read ({why[:200]})") from None
    width, height = (int(v) for v in meta.get("size", (0, 0)))
    if width <= 0 or height <= 0:
        reader.close()
        raise VideoError(f"{path}: has no video stream")
    fps = float(meta.get("fps") or 0.0)
    if not np.isfinite(fps) or fps <= 0:
        fps = DEFAULT_FPS
    duration = float(meta.get("duration") or 0.0)
    info = VideoInfo(path=path, fps=fps, size=(width, height),
                     frames=int(round(duration * fps)) if np.isfinite(duration) else 0)
    return info, _frames(reader, width, height, path)


def _frames(reader, width: int, height: int, path: Path) -> Iterator[np.ndarray]:
    expected = width * height * 3
    try:
        for raw in reader:
            if len(raw) != expected:  # a truncated last frame
                break
            yield np.frombuffer(raw, np.uint8).reshape(height, width, 3)
    except (OSError, RuntimeError) as exc:
        raise VideoError(f"{path}: cannot decode ({str(exc).strip()[:200]})") from None
    finally:
        reader.close()
