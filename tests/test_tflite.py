"""Choosing the cv2.dnn engine by what it returns: every output the landmark code reads.

OpenCV 5.0's new engine (its default) returned only the last output of each MediaPipe graph, and
OpenCV 5.1 renamed the engines; the real models are checked on whatever OpenCV is installed, and
the choice itself on stand-in networks that behave like the engine that broke us.
"""

from __future__ import annotations

import types

import cv2
import numpy as np
import pytest

from autofdp.detect.landmarks import _MODEL_IO, _MODELS, LandmarkDetector
from autofdp.detect.tflite import EngineError, engine_candidates, load_tflite
from autofdp.resources import model_path


@pytest.mark.parametrize("model", sorted(_MODELS))
def test_every_bundled_model_returns_every_output_the_code_reads(model):
    # Fails when the installed OpenCV has no engine that runs the whole graph.
    input_shape, outputs = _MODEL_IO[model]
    net, engine = load_tflite(model_path(*_MODELS[model]), input_shape, outputs)
    net.setInput(np.full(input_shape, 0.5, np.float32))
    values = net.forward(list(outputs))
    assert [np.asarray(v).size for v in values] == list(outputs.values()), engine
    assert all(np.isfinite(np.asarray(v)).all() for v in values)


def test_the_detector_loads_and_says_which_engine():
    names = [name for name, _ in engine_candidates()]
    assert LandmarkDetector().engine in names


class _Net:
    """A stand-in network returning only the outputs it was built with (zeros of each size)."""

    def __init__(self, outputs: dict[str, int]):
        self.outputs = outputs

    def getUnconnectedOutLayersNames(self):  # noqa: N802 (cv2's name)
        return tuple(self.outputs)

    def setInput(self, blob):  # noqa: N802
        self.blob = blob

    def forward(self, names):
        missing = [n for n in names if n not in self.outputs]
        if missing:
            raise cv2.error(f"OpenCV(5.0.0) error: (-2:Unspecified error) no layer {missing[0]}")
        return [np.zeros(self.outputs[n], np.float32) for n in names]


MESH_OUTPUTS = {"conv2d_21": 1404, "conv2d_31": 1}


def test_an_engine_that_drops_outputs_is_skipped_for_the_next():
    # OpenCV 5.0: the default (AUTO -> new engine) keeps only the last output; CLASSIC has both.
    nets = {None: _Net({"conv2d_31": 1}), 2: _Net({"conv2d_31": 1}), 1: _Net(MESH_OUTPUTS)}
    net, engine = load_tflite(
        "face_landmark.tflite", (1, 3, 192, 192), MESH_OUTPUTS,
        read_net=lambda path, engine=None: nets[engine],
        candidates=[("default", None), ("ENGINE_CLASSIC", 1), ("ENGINE_NEW", 2)],
    )
    assert engine == "ENGINE_CLASSIC" and net is nets[1]


def test_an_output_of_the_wrong_size_is_not_accepted():
    nets = {None: _Net({"conv2d_21": 1404 // 3, "conv2d_31": 1}), 1: _Net(MESH_OUTPUTS)}
    _, engine = load_tflite("m.tflite", (1, 3, 192, 192), MESH_OUTPUTS,
                            read_net=lambda path, engine=None: nets[engine],
                            candidates=[("default", None), ("ENGINE_OPENCV", 1)])
    assert engine == "ENGINE_OPENCV"


def test_no_engine_that_runs_the_model_is_one_clear_error():
    def read_net(path, engine=None):
        if engine == 3:
            raise cv2.error("OpenCV(5.9.0) error: (-215:Assertion failed) unsupported op")
        return _Net({"conv2d_31": 1})

    with pytest.raises(EngineError) as caught:
        load_tflite("face_landmark.tflite", (1, 3, 192, 192), MESH_OUTPUTS, read_net=read_net,
                    candidates=[("default", None), ("ENGINE_ORT", 3)])
    message = str(caught.value)
    assert "\n" not in message and "face_landmark.tflite" in message
    assert "default: conv2d_21 (not an output)" in message
    assert "ENGINE_ORT: OpenCV(5.9.0) error: (-215:Assertion failed) unsupported op" in message
    assert message.endswith("install the tested OpenCV with ./install.sh")


def test_engine_candidates_default_first_then_each_value_once():
    # OpenCV 5.0's names (5.1 has ENGINE_AUTO=0, ENGINE_OPENCV=1, ENGINE_ORT=2).
    dnn = types.SimpleNamespace(ENGINE_AUTO=3, ENGINE_CLASSIC=1, ENGINE_NEW=2, ENGINE_ORT=4,
                                DNN_BACKEND_OPENCV=3, readNet=None)
    assert engine_candidates(dnn) == [("default", None), ("ENGINE_CLASSIC", 1),
                                      ("ENGINE_NEW", 2), ("ENGINE_AUTO", 3), ("ENGINE_ORT", 4)]
