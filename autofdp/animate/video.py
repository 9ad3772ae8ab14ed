"""Render deformed frames with pyrender and encode them as H.264 MP4 (browser-playable).

The encoder is the ffmpeg bundled with imageio-ffmpeg (it has libx264; OpenCV's headless
VideoWriter does not). Output is ``yuv420p`` (what browsers decode) at the FAP file's rate, one
video frame per FAP frame, with ``+faststart`` so a browser can start before the end arrives.
The file is written under a temporary name in the destination folder and renamed when complete.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

import numpy as np

from autofdp.errors import AudioError, OutputError
from autofdp.io.output import temporary_sibling

logger = logging.getLogger(__name__)

#: x264 constant-quality factor: 18 is visually lossless for smooth shaded faces.
CRF = 18


def check_size(width: int, height: int) -> tuple[int, int]:
    """Validate an output size: positive and even (yuv420p subsamples chroma by 2).

    Raises
    ------
    OutputError
        Odd or non-positive sizes, naming the value received.
    """
    width, height = int(width), int(height)
    if width <= 0 or height <= 0 or width % 2 or height % 2:
        raise OutputError(f"video size must be positive and even (yuv420p), got {width}x{height}")
    return width, height


#: RIFF containers of WAV audio: plain RIFF, and RF64/BW64 for files over 4 GB (ffmpeg reads all).
_WAV_CONTAINERS = (b"RIFF", b"RF64", b"BW64")


def check_wav(path: str | os.PathLike[str]) -> Path:
    """Check, before any rendering, that ``path`` is a WAV file the muxer can read.

    It must exist, be a readable file, start with a RIFF (or RF64/BW64) ``WAVE`` header, and
    hold a ``fmt `` chunk followed by a ``data`` chunk with at least one byte of audio. Only the
    chunk headers are read, so this is instant however long the audio is.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    autofdp.errors.AudioError
        One line: the file, what is wrong with it, what to do.
    """
    path = Path(path)
    if path.is_dir():
        raise AudioError(f"{path}: is a folder; give a .wav file for --wav")
    try:
        with path.open("rb") as handle:
            problem = _wav_problem(handle)
    except FileNotFoundError:
        raise AudioError(f"{path}: no such file; give an existing .wav file for --wav") from None
    except OSError as exc:
        raise AudioError(f"{path}: cannot be read ({exc.strerror or exc}); check its "
                         "permissions, or give another .wav file") from None
    if problem:
        raise AudioError(f"{path}: {problem}; give a WAV file (convert it with e.g. "
                         "'ffmpeg -i input output.wav')")
    return path


def _wav_problem(handle) -> str | None:
    """What keeps an open binary file from being a WAV with audio, or None."""
    head = handle.read(12)
    if len(head) == 0:
        return "is empty, not a WAV file"
    if len(head) < 12 or head[:4] not in _WAV_CONTAINERS or head[8:12] != b"WAVE":
        return "is not a WAV file (no RIFF/WAVE header)"
    seen_fmt = False
    while True:
        chunk = handle.read(8)
        if len(chunk) < 8:
            return ("has no audio data (no 'data' chunk)" if seen_fmt
                    else "is truncated: no 'fmt ' chunk describing the audio")
        kind, size = chunk[:4], int.from_bytes(chunk[4:], "little")
        if kind == b"fmt ":
            seen_fmt = True
        elif kind == b"data":
            if not seen_fmt:
                return "is malformed: its 'data' chunk comes before the 'fmt ' chunk"
            if not handle.read(1):
                return "has no audio data (an empty 'data' chunk)"
            return None
        handle.seek(size + (size & 1), os.SEEK_CUR)  # chunks are padded to even sizes


def face_camera(
    vertices: np.ndarray, rig: Mapping, width: int, height: int, *, margin: float = 1.25
):
    """A frontal camera that frames the neutral head (the rig's face frame gives the view).

    Parameters
    ----------
    vertices : (n, 3) float
        Neutral file-order positions, mesh units.
    rig : mapping
        The rig; its ``"frame"`` (``y`` up, ``z`` out of the face) orients the camera. Without
        one the canonical orientation is used (+Y up, face toward +Z).
    width, height : int
        Image size, pixels.
    margin : float
        Extent scale; > 1 leaves room for the head to turn.

    The head's vertices (:func:`autofdp.fapu.head_mask`) are framed when the rig has its frame
    and ES0; otherwise all of them.

    Returns
    -------
    autofdp.render.camera.Camera
    """
    from autofdp.fapu import FaceFrame, head_mask
    from autofdp.render.camera import framing_camera

    vertices = np.asarray(vertices, float)
    frame = rig.get("frame") or {}
    up = np.asarray(frame.get("y", (0.0, 1.0, 0.0)), dtype=float)
    forward = np.asarray(frame.get("z", (0.0, 0.0, 1.0)), dtype=float)
    if frame and "ES0" in rig.get("fapu", {}):
        # Frame the head, not the whole file: on a full body the face would be a few pixels.
        vertices = vertices[head_mask(vertices, FaceFrame.from_dict(frame), rig["fapu"]["ES0"])]
    return framing_camera(vertices, -forward, up, width, height, margin=margin)


def write_mp4(
    path: str | os.PathLike[str],
    images: Iterable[np.ndarray],
    size: tuple[int, int],
    fps: float,
    *,
    wav: str | os.PathLike[str] | None = None,
    timing: dict[str, float] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Encode RGB images as an H.264/yuv420p MP4, optionally with a WAV track (AAC).

    Parameters
    ----------
    path : path
        Output ``.mp4``; replaced only once the encode has finished.
    images : iterable of (h, w, 3) uint8
        Frames, ``(h, w) = (size[1], size[0])``.
    size : (int, int)
        ``(width, height)``, even.
    fps : float
        Frame rate (the FAP file's).
    wav : path, optional
        Audio muxed in; the output stops at the shorter of audio and video (``-shortest``).
    timing : dict, optional
        Accumulates seconds spent in the encoder under ``"encode"``.
    progress : callable, optional
        Called with the number of frames written so far.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OutputError
        Unwritable destination, or ffmpeg failing (its message is included).
    AudioError
        ``wav`` is not a readable WAV file (:func:`check_wav`; checked before encoding).
    """
    import imageio_ffmpeg

    path = Path(path)
    width, height = check_size(*size)
    if wav is not None:
        check_wav(wav)
    tmp = temporary_sibling(path, ".mp4")
    written = 0
    writer = None
    try:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (width, height),
            fps=float(fps),
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            macro_block_size=2,  # sizes are even; never let ffmpeg rescale
            ffmpeg_log_level="error",
            output_params=["-crf", str(CRF), "-movflags", "+faststart"],
        )
        writer.send(None)  # start ffmpeg
        t_encode = 0.0
        for image in images:
            if image.shape != (height, width, 3) or image.dtype != np.uint8:
                raise ValueError(f"frame must be ({height}, {width}, 3) uint8, got {image.shape}")
            t0 = time.perf_counter()
            with _signals_deferred():
                writer.send(np.ascontiguousarray(image))
            t_encode += time.perf_counter() - t0
            written += 1
            if progress is not None:
                progress(written)
        t0 = time.perf_counter()
        writer.close()
        t_encode += time.perf_counter() - t0
        if timing is not None:
            timing["encode"] = timing.get("encode", 0.0) + t_encode
        if written == 0:
            raise OutputError(f"{path}: no frames to write")
        if wav is not None:
            _mux_audio(tmp, Path(wav), path)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc})") from None
    except RuntimeError as exc:  # imageio-ffmpeg reports ffmpeg failures as RuntimeError
        raise OutputError(f"{path}: ffmpeg failed: {exc}") from None
    finally:
        if writer is not None:
            # Let ffmpeg finish with the file before it goes (else it complains on stderr).
            with contextlib.suppress(Exception):
                writer.close()
        tmp.unlink(missing_ok=True)
    logger.info("wrote %s: %d frames at %g fps, %dx%d", path, written, fps, width, height)
    return path


@contextlib.contextmanager
def _signals_deferred():
    """Hold Ctrl-C and SIGTERM while a frame goes down ffmpeg's pipe.

    A signal that interrupts the write leaves half a frame in the pipe, and ffmpeg reports it on
    the terminal; held, it is delivered right after, between frames, and unwinds cleanly.
    """
    held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _mux_audio(video: Path, wav: Path, path: Path) -> None:
    """Copy the video stream of ``video`` and add ``wav`` as AAC, into ``video`` itself."""
    import imageio_ffmpeg

    muxed = temporary_sibling(path, ".mp4")
    try:
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-v", "error", "-i", str(video), "-i", str(wav),
            "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac", "-shortest",
            "-movflags", "+faststart", str(muxed),
        ]
        result = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            raise OutputError(f"{path}: ffmpeg could not add {wav}: {result.stderr.strip()}")
        os.replace(muxed, video)
    finally:
        muxed.unlink(missing_ok=True)
