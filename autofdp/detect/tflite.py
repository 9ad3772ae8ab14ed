"""Loading a TensorFlow Lite model with the ``cv2.dnn`` engine that runs all of it.

OpenCV 5 has two DNN engines, and their names change between releases: 5.0 has
``ENGINE_CLASSIC``, ``ENGINE_NEW`` and ``ENGINE_AUTO`` (the new engine first), 5.1 has
``ENGINE_OPENCV`` and ``ENGINE_AUTO`` (resolving to it). OpenCV 5.0's new engine drops every output
of MediaPipe's graphs but the last (the face mesh's presence flag, BlazeFace's scores), so an engine
cannot be chosen by name: each candidate is loaded and run once on a blank input, and the first that
returns every output the code reads, with the expected number of values, is kept.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from autofdp.errors import AutofdpError

logger = logging.getLogger(__name__)

__all__ = ["EngineError", "engine_candidates", "load_tflite"]


class EngineError(AutofdpError):
    """No ``cv2.dnn`` engine of the installed OpenCV runs a bundled model completely."""


def engine_candidates(dnn: object = cv2.dnn) -> list[tuple[str, int | None]]:
    """The engines to try, in order: OpenCV's default, then each ``ENGINE_*`` constant by value.

    Parameters
    ----------
    dnn : module
        ``cv2.dnn`` (a stand-in in the tests).

    Returns
    -------
    list of (name, value)
        ``("default", None)`` first (no engine argument), then the constants, one per value.
    """
    constants: dict[int, str] = {}
    for name in sorted(dir(dnn)):
        value = getattr(dnn, name)
        if name.startswith("ENGINE_") and isinstance(value, int):
            constants.setdefault(value, name)
    return [("default", None)] + [(constants[v], v) for v in sorted(constants)]


def _missing_outputs(
    net: object, input_shape: Sequence[int], outputs: Mapping[str, int]
) -> list[str]:
    """The outputs a loaded network does not return with their expected sizes (empty: all fine)."""
    names = list(net.getUnconnectedOutLayersNames())
    lost = [name for name in outputs if name not in names]
    if lost:
        return [f"{name} (not an output)" for name in lost]
    net.setInput(np.zeros(tuple(input_shape), np.float32))
    values = net.forward(list(outputs))
    wrong = []
    for (name, size), value in zip(outputs.items(), values, strict=True):
        if np.asarray(value).size != size:
            wrong.append(f"{name} ({np.asarray(value).size} values, expected {size})")
    return wrong


def load_tflite(
    path: Path,
    input_shape: Sequence[int],
    outputs: Mapping[str, int],
    *,
    read_net: Callable[..., object] | None = None,
    candidates: Sequence[tuple[str, int | None]] | None = None,
) -> tuple[object, str]:
    """A ``cv2.dnn.Net`` for a ``.tflite`` file that returns every output in ``outputs``.

    Parameters
    ----------
    path : Path
        The model file.
    input_shape : sequence of int
        Shape of the blank NCHW float32 input the check runs, e.g. ``(1, 3, 192, 192)``.
    outputs : mapping of str to int
        Each output layer the caller reads and its number of values.
    read_net, candidates
        ``cv2.dnn.readNetFromTFLite`` and :func:`engine_candidates` by default (stand-ins in the
        tests).

    Returns
    -------
    net : cv2.dnn.Net
        The loaded network.
    engine : str
        The engine it runs on (``"default"`` or the ``ENGINE_*`` name).

    Raises
    ------
    EngineError
        If no engine returns every output; the message lists what each engine got wrong.
    """
    read_net = cv2.dnn.readNetFromTFLite if read_net is None else read_net
    candidates = engine_candidates() if candidates is None else candidates
    problems = []
    for name, value in candidates:
        try:
            net = read_net(str(path)) if value is None else read_net(str(path), value)
            missing = _missing_outputs(net, input_shape, outputs)
        except cv2.error as exc:
            missing = [str(exc).strip().splitlines()[-1]]
        if not missing:
            logger.debug("%s: cv2.dnn engine %s", Path(path).name, name)
            return net, name
        problems.append(f"{name}: {', '.join(missing)}")
    raise EngineError(
        f"{Path(path).name}: no cv2.dnn engine of OpenCV {cv2.__version__} returns every output "
        f"({'; '.join(problems)}); install the tested OpenCV with ./install.sh"
    )
