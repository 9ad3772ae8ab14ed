"""The hint mode of ``autofdp review``: five clicks -> hints.json -> a labelling from them.

The picking logic (:class:`HintPicker`) and the workflow (:func:`hints_then_label`, with the
window replaced by a function) are tested without a display; the window itself under Xvfb
(the fixture of tests/test_review_window.py), clicking the bundled face's five anchor points
where the window shows them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURE_FACE
from test_review_window import WINDOW_TIMEOUT, xvfb  # noqa: F401 (the fixture)

from autofdp.cli import main
from autofdp.io.hints import HINT_NAMES, read_hints
from autofdp.label.template import template_anchors, template_face
from autofdp.review.hint_picker import HintPicker
from autofdp.workflow import hints_then_label

ROOT = Path(__file__).resolve().parents[1]

#: The bundled face's eye centres, nose tip and mouth corners (its vertices are landmarks).
ANCHORS = template_anchors(template_face())


def test_picker_order_undo_and_prompts():
    picker = HintPicker()
    assert picker.next_name == "right_eye" and "RIGHT eye" in picker.prompt()
    picker.add(ANCHORS[0])
    assert picker.next_name == "left_eye" and picker.prompt().startswith("hint 2/5")
    assert picker.undo().startswith("hint 1/5") and not picker.points
    for p in ANCHORS:
        picker.add(p)
    assert picker.done and list(picker.points) == list(HINT_NAMES)
    assert "all five" in picker.add(ANCHORS[0])  # a sixth click places nothing


def test_picker_refuses_a_layout_that_is_no_face_and_asks_again():
    picker = HintPicker()
    for p in ANCHORS[:4]:
        picker.add(p)
    message = picker.add(ANCHORS[3])  # the left mouth corner clicked on the right one
    assert "right_mouth_corner" in message and "LEFT mouth corner" in message
    assert picker.next_name == "left_mouth_corner"


def test_picker_refuses_a_click_on_a_placed_hint_at_once():
    # The nose clicked on the right eye: refused there, not five clicks later, where only the
    # fifth click would be taken back and the nose could never be mended.
    picker = HintPicker()
    picker.add(ANCHORS[0])
    picker.add(ANCHORS[1])
    message = picker.add(ANCHORS[0] + 1e-6)
    assert "right_eye" in message and picker.next_name == "nose_tip"
    for p in ANCHORS[2:]:
        picker.add(p)
    assert picker.done


def test_picker_says_u_mends_an_earlier_click():
    # Mouth corners level with the eyes: the fifth click is taken back, and the line says that
    # u takes back the earlier ones (the right corner may be the wrong one).
    picker = HintPicker()
    eyes_line = [ANCHORS[0], ANCHORS[1], ANCHORS[2]]
    for p in eyes_line:
        picker.add(p)
    picker.add(ANCHORS[0] + 0.3 * (ANCHORS[1] - ANCHORS[0]))
    message = picker.add(ANCHORS[0] + 0.7 * (ANCHORS[1] - ANCHORS[0]))
    assert "in line with the eyes" in message and "u to take back" in message
    assert picker.next_name == "left_mouth_corner"


def test_picker_writes_a_hint_file_the_labeller_reads(tmp_path):
    picker = HintPicker()
    with pytest.raises(ValueError, match="0 of 5"):
        picker.write(tmp_path / "h.json")
    for p in ANCHORS:
        picker.add(p)
    path = picker.write(tmp_path / "h.json")
    hints = read_hints(path)
    assert np.allclose(np.stack(list(hints.values())), ANCHORS, atol=1e-6)


def test_hints_then_label_writes_hints_and_rig(tmp_path):
    def pick(mesh_path, hints_path):
        picker = HintPicker()
        for p in ANCHORS:
            picker.add(p)
        return picker.write(hints_path)

    hints, rig_path = tmp_path / "h.json", tmp_path / "face.rig.json"
    rig = hints_then_label(FIXTURE_FACE, hints, rig_path, pick=pick)
    assert hints.is_file() and rig_path.is_file()
    assert set(rig["labelling"]["hints"]) == set(HINT_NAMES) and rig["labelling"]["doubts"] == []

    # Closing the window before five clicks: nothing written, no labelling.
    quit_hints, quit_rig = tmp_path / "q.json", tmp_path / "q.rig.json"
    assert hints_then_label(FIXTURE_FACE, quit_hints, quit_rig, pick=lambda m, h: None) is None
    assert not quit_hints.exists() and not quit_rig.exists()


def test_cli_review_without_rig_or_hints_is_one_line(capsys):
    assert main(["review", str(FIXTURE_FACE)]) == 2
    assert "--hints" in capsys.readouterr().err


def test_cli_review_hints_onto_the_mesh_is_refused(capsys):
    assert main(["review", str(FIXTURE_FACE), "--hints", str(FIXTURE_FACE)]) == 2
    assert "must end in .json" in capsys.readouterr().err


SESSION = textwrap.dedent('''
    import json, sys
    from pathlib import Path
    import numpy as np
    from autofdp.io.mesh import load_mesh
    from autofdp.label.template import template_anchors, template_face
    from autofdp.review.hint_window import HintWindow

    mesh, out = Path(sys.argv[1]), Path(sys.argv[2])
    w = HintWindow(load_mesh(mesh), out / "hints.json", width=800, height=700,
                   say=lambda message: None)
    for _ in range(3):
        w.step()
    anchors = template_anchors(template_face())
    xy = w.project(anchors)
    w.click_pixel(*xy[0])
    w.click_pixel(*xy[2])  # a mistake (the nose clicked for the left eye) ...
    w.undo()               # ... taken back
    for x, y in xy[1:]:
        w.click_pixel(x, y)
        w.step()
    saved = w.save()
    alive = w.step()
    w.vis.destroy_window()
    (out / "result.json").write_text(json.dumps({"saved": saved, "alive": alive}))
''')


@pytest.mark.gui
def test_hint_window_clicks_write_the_hints(xvfb, tmp_path):  # noqa: F811
    script = tmp_path / "session.py"
    script.write_text(SESSION, encoding="utf-8")
    env = dict(os.environ, DISPLAY=xvfb, PYTHONPATH=str(ROOT))
    try:
        run = subprocess.run([sys.executable, str(script), str(FIXTURE_FACE), str(tmp_path)],
                             env=env, capture_output=True, text=True, timeout=WINDOW_TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the hint window did not finish within {WINDOW_TIMEOUT:.0f} s")
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads((tmp_path / "result.json").read_text())
    assert result == {"saved": True, "alive": False}
    hints = np.stack(list(read_hints(tmp_path / "hints.json").values()))
    es = np.linalg.norm(ANCHORS[1] - ANCHORS[0])
    # each click lands on the surface in front of its anchor (the eye centres are inside the
    # lid contour, the skin or eyeball a little in front of it)
    assert (np.linalg.norm(hints - ANCHORS, axis=1) < 0.15 * es).all(), hints - ANCHORS
