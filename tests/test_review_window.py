"""Tests for autofdp.review's controller, scene and window: without a display, and under Xvfb.

The window tests start their own Xvfb (``-displayfd`` picks a free display) and run the window in
a subprocess with a hard timeout, so a crash or a hang of the GL stack cannot take pytest down.
The scripted session goes through :meth:`ReviewWindow.press` and :meth:`ReviewWindow.click_pixel`,
the very functions the GLFW key and mouse callbacks call. They skip only when Xvfb cannot start.

``AUTOFDP_REVIEW_SCREENSHOT=docs/review.png`` makes the scripted session also write the README
screenshot there.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from autofdp.io.rigfile import read_rig
from autofdp.review.controller import BINDINGS, SHIFT, ReviewController, help_text
from autofdp.review.model import ReviewModel
from autofdp.review.view import heat_colours, pixel_ray, project_points
from autofdp.review.window import ReviewWindow

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_review_model import MISSING, write_fixture_rig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "autofdp" / "data" / "demo" / "astronaut_face.obj"
WINDOW_TIMEOUT = 60.0


# ----------------------------------------------------------------------------------------------
# without a display


@pytest.fixture
def controller(tmp_path: Path) -> ReviewController:
    mesh, path = write_fixture_rig(tmp_path)
    model = ReviewModel(mesh.vertices, mesh.faces, read_rig(path), path=path)
    messages: list[str] = []
    ctl = ReviewController(model, say=messages.append, ask=lambda prompt: "")
    ctl.messages = messages  # type: ignore[attr-defined]
    return ctl


def test_every_binding_names_an_action_and_help_lists_them(controller):
    for binding in BINDINGS:
        assert hasattr(controller, f"_act_{binding.action}"), binding.action
    text = help_text()
    for binding in BINDINGS:
        if binding.label:
            assert binding.label in text
    assert "shift+click" in text


def test_key_lookup_respects_modifiers():
    from autofdp.review.controller import CTRL

    assert ReviewWindow.binding_for(ord("Z"), CTRL).action == "undo"
    assert ReviewWindow.binding_for(ord("Z"), CTRL | SHIFT).action == "redo"
    assert ReviewWindow.binding_for(ord("S"), SHIFT).action == "save_as"
    assert ReviewWindow.binding_for(ord("S"), 0).action == "save"
    assert ReviewWindow.binding_for(ord("Z"), 0) is None


def test_controller_session(controller):
    ctl, model = controller, controller.model
    assert ctl.do("next") and model.selected == model.fdp_ids[0]
    ctl.do("next_problem")
    assert model.selected in model.problems()
    model.select("2.2")
    assert "autofdp review" in ctl.title() and not ctl.title().startswith("*")
    assert ctl.do("radius_up")
    assert ctl.title().startswith("* ")
    # q with unsaved edits refuses once, then lets go
    assert not ctl.do("quit") and "unsaved" in ctl.messages[-1]
    assert ctl.do("quit")
    ctl.close_warned = ctl.quit_confirmed = False
    # FAP preview deforms the shape and is reset by 0
    assert ctl.do("next_fap") and ctl.current_fap() in model.faps_for("2.2")
    ctl.do("fap_up")
    assert np.abs(ctl.shape() - model.vertices).max() > 0
    ctl.do("fap_reset")
    assert ctl.shape() is model.vertices
    # shift+click moves to the nearest corner of the triangle hit, at the exact point
    tri = model.faces[(model.faces == model.rig["fdp"]["2.2"]["vertex"]).any(axis=1)][0]
    point = model.vertices[tri].mean(axis=0) * 0.2 + model.vertices[tri[2]] * 0.8
    assert ctl.click(point, tri, move=True)
    assert model.rig["fdp"]["2.2"]["vertex"] == tri[2]
    assert model.rig["fdp"]["2.2"]["position"] == pytest.approx(point.tolist())
    # a plain click near another marker selects it
    assert ctl.click(model.position("9.3"), model.faces[0], move=False)
    assert model.selected == "9.3"
    assert ctl.do("undo") and model.selected == "2.2"
    assert ctl.do("save") and not model.dirty
    ctl.do("save_as")  # the injected ask answers "": cancelled, nothing written
    assert "cancelled" in ctl.messages[-1]


def test_errors_are_said_not_raised(controller):
    ctl = controller
    assert not ctl.do("radius_up")
    assert "no feature point selected" in ctl.messages[-1]
    ctl.model.select(MISSING)
    assert not ctl.do("radius_down") and "place it" in ctl.messages[-1]
    with pytest.raises(KeyError):
        ctl.do("fly")


def test_fdp_list_shows_status(controller):
    text = controller.fdp_list()
    assert f"{MISSING:<6} missing" in text and "LOW" in text and "auto" in text


def test_pixel_ray_inverts_projection():
    intrinsic = np.array([[500.0, 0, 399.5], [0, 500.0, 349.5], [0, 0, 1]])
    angle = 0.3
    extrinsic = np.eye(4)
    extrinsic[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0],
                         [-np.sin(angle), 0, np.cos(angle)]]
    extrinsic[:3, 3] = [0.2, -0.1, 5.0]
    point = np.array([[0.3, 0.4, -0.2]])
    xy = project_points(intrinsic, extrinsic, point)[0]
    origin, direction = pixel_ray(intrinsic, extrinsic, *xy)
    # the point lies on the ray
    along = (point[0] - origin) @ direction
    np.testing.assert_allclose(origin + along * direction, point[0], atol=1e-9)


def test_no_display_is_a_clear_error(monkeypatch):
    from autofdp.errors import AutofdpError
    from autofdp.review.x11 import check_display

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(AutofdpError, match="no display"):
            check_display()


def test_heat_colours_run_blue_to_red():
    colours = heat_colours(np.array([0.0, 1.0]))
    assert colours[0, 2] > colours[0, 0] and colours[1, 0] > colours[1, 2]


# ----------------------------------------------------------------------------------------------
# under Xvfb


def _can_connect(display: str) -> bool:
    """Whether an X client can open ``display`` (Xlib through ctypes, no GL)."""
    name = ctypes.util.find_library("X11")
    if not name:
        return shutil.which("xdotool") is not None and subprocess.run(
            ["xdotool", "getdisplaygeometry"], env=dict(os.environ, DISPLAY=display),
            capture_output=True, timeout=10).returncode == 0
    x11 = ctypes.cdll.LoadLibrary(name)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    handle = x11.XOpenDisplay(display.encode())
    if handle:
        x11.XCloseDisplay(handle)
    return bool(handle)


def _start_xvfb(number: int) -> subprocess.Popen | None:
    """Xvfb on ``:number``, once a client can connect to it (None if it cannot start)."""
    server = subprocess.Popen(["Xvfb", f":{number}", "-screen", "0", "1280x1024x24",
                               "-nolisten", "tcp"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and server.poll() is None:
        if Path(f"/tmp/.X11-unix/X{number}").exists() and _can_connect(f":{number}"):
            return server
        time.sleep(0.1)
    _stop(server)
    return None


def _stop(server: subprocess.Popen) -> None:
    server.terminate()
    try:
        server.wait(timeout=5)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()


@pytest.fixture(scope="module")
def xvfb():
    """A private Xvfb server; yields its DISPLAY string.

    Display numbers are tried from a pid-dependent start in 200-999, skipping any with a lock
    file: X clients try the abstract socket ``@/tmp/.X11-unix/XN`` first, which another sandbox
    sharing the network namespace (another test run's Xvfb on the usual :0 or :99) may hold even
    when our /tmp shows no lock, so the server is only used once a client has connected to it.
    """
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (install.sh --test installs it)")
    start = 200 + os.getpid() % 700
    for number in [200 + (start - 200 + k * 37) % 800 for k in range(6)]:
        if Path(f"/tmp/.X{number}-lock").exists():
            continue
        server = _start_xvfb(number)
        if server is not None:
            yield f":{number}"
            _stop(server)
            return
    pytest.skip("Xvfb could not be started (6 display numbers tried)")


SESSION = textwrap.dedent('''
    import json, subprocess, sys
    from pathlib import Path
    import numpy as np
    from autofdp.review.controller import SHIFT
    from autofdp.review.window import open_review

    mesh, rig, out, mode = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
    extra = sys.argv[5] if len(sys.argv) > 5 else ""
    w = open_review(mesh, rig, width=800, height=700, say=lambda message: None)
    for _ in range(3):
        w.step()
    result = {"title_open": w.title.get()}

    def pump(n=5):
        for _ in range(n):
            w.step()

    def xdo(*args):
        subprocess.run(["xdotool", *map(str, args)], check=True, timeout=10)

    # select 2.2 with the "next" key action, as n does
    for _ in range(len(w.model.fdp_ids)):
        if w.model.selected == "2.2":
            break
        if mode == "xdotool":
            xdo("windowfocus", "--sync", w.title.window)
            xdo("key", "--window", w.title.window, "n")
            pump()
        else:
            w.press("next")
    result["selected"] = w.model.selected
    old = w.model.rig["fdp"]["2.2"]["vertex"]
    faces = w.model.faces[(w.model.faces == old).any(axis=1)]
    neighbours = sorted(set(faces.ravel().tolist()) - {old})
    # the neighbour nearest the camera's axis: well inside the view, not at a silhouette
    xy = w.project(w.model.vertices[neighbours])
    target = neighbours[int(np.argmin(np.linalg.norm(xy - [400, 350], axis=1)))]
    x, y = w.project(w.model.vertices[[target]])[0]
    if mode == "xdotool":
        xdo("mousemove", "--window", w.title.window, int(round(x)), int(round(y)))
        pump()
        xdo("keydown", "shift")
        xdo("click", "1")
        xdo("keyup", "shift")
        pump()
    else:
        w.click_pixel(x, y, SHIFT)
    result["target"] = target
    result["moved_to"] = w.model.rig["fdp"]["2.2"]["vertex"]
    result["title_dirty"] = w.title.get()
    w.press("radius_up")
    w.press("next_fap")
    w.press("fap_up")
    w.press("fap_up")
    w.press("fap_up")
    drawn = np.asarray(w.surface.vertices if w.textured is None else
                       w._shown_surface.vertices)
    result["deformed"] = float(np.abs(drawn - w.model.vertices[w._to_file]).max())
    pump()
    w.screenshot(out / "review.png")
    if extra:
        w.screenshot(extra)
    w.press("save")
    result["title_saved"] = w.title.get()
    result["closed"] = w.press("quit")
    result["alive_after_quit"] = w.step()
    w.vis.destroy_window()
    (out / "result.json").write_text(json.dumps(result))
''')


def _run_session(xvfb: str, tmp_path: Path, mode: str) -> tuple[dict, Path]:
    _, rig_path = write_fixture_rig(tmp_path)
    script = tmp_path / "session.py"
    script.write_text(SESSION, encoding="utf-8")
    env = dict(os.environ, DISPLAY=xvfb, PYTHONPATH=str(ROOT))
    args = [sys.executable, str(script), str(FIXTURE), str(rig_path), str(tmp_path), mode,
            os.environ.get("AUTOFDP_REVIEW_SCREENSHOT", "") if mode == "callbacks" else ""]
    try:
        run = subprocess.run(args, env=env, capture_output=True, text=True,
                             timeout=WINDOW_TIMEOUT, cwd=tmp_path)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the review window did not finish within {WINDOW_TIMEOUT:.0f} s")
    assert run.returncode == 0, f"window process failed ({run.returncode}):\n{run.stderr[-3000:]}"
    if os.environ.get("AUTOFDP_DEBUG_GUI"):
        print(run.stdout, run.stderr)
    return json.loads((tmp_path / "result.json").read_text()), rig_path


@pytest.mark.gui
def test_window_scripted_edit_save_and_screenshot(xvfb, tmp_path):
    result, rig_path = _run_session(xvfb, tmp_path, "callbacks")
    assert result["title_open"], "no X window (open3d fell back to offscreen rendering?)"
    assert result["selected"] == "2.2"
    assert result["moved_to"] == result["target"]
    assert result["title_dirty"].startswith("* ") and "2.2 manual" in result["title_dirty"]
    assert not result["title_saved"].startswith("*")
    assert result["deformed"] > 0  # the FAP preview moved the drawn mesh
    assert result["closed"] and not result["alive_after_quit"]
    saved = read_rig(rig_path)
    assert saved["fdp"]["2.2"]["vertex"] == result["target"]
    assert saved["fdp"]["2.2"]["source"] == "manual"
    assert saved["regions"]["2.2"]["vertex"] == result["target"]
    image = np.asarray(Image.open(tmp_path / "review.png").convert("RGB"), dtype=np.float64)
    assert image.shape == (700, 800, 3)
    assert image.std() > 20  # not blank: mesh, texture, markers on a white background
    # markers are drawn: a green (confidence >= 0.7) and the blue selected marker's pixels
    green = (image[..., 1] > 140) & (image[..., 0] < 90) & (image[..., 2] < 110)
    blue = (image[..., 2] > 200) & (image[..., 0] < 80)
    assert green.sum() > 50 and blue.sum() > 20


@pytest.mark.gui
def test_window_real_keys_and_shift_click_with_xdotool(xvfb, tmp_path):
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed")
    result, rig_path = _run_session(xvfb, tmp_path, "xdotool")
    assert result["selected"] == "2.2"  # reached by real n key presses
    assert result["moved_to"] == result["target"]  # a real shift+click at the vertex's pixel
    assert read_rig(rig_path)["fdp"]["2.2"]["source"] == "manual"


FRAMING = textwrap.dedent('''
    import json, sys
    from pathlib import Path
    import numpy as np
    from autofdp.io.mesh import load_mesh
    from autofdp.io.rigfile import read_rig
    from autofdp.review.model import ReviewModel
    from autofdp.review.window import ReviewWindow

    mesh = load_mesh(Path(sys.argv[1]))
    model = ReviewModel(mesh.vertices, mesh.faces, read_rig(Path(sys.argv[2])))
    w = ReviewWindow(mesh, model, width=800, height=700, say=lambda message: None)
    for _ in range(3):
        w.step()
    points = np.array([model.position(f) for f in model.rig["fdp"]])
    opened = w.project(points)
    w.press("reset_view")
    w.step()
    reset = w.project(points)
    w.vis.destroy_window()
    Path(sys.argv[3]).write_text(json.dumps({"opened": opened.tolist(), "reset": reset.tolist()}))
''')


@pytest.mark.gui
def test_window_opens_framed_on_the_face_of_a_body(xvfb, tmp_path):
    """The fixture face on a "body" ten faces tall (a box below it, as MakeHuman's body is):
    the window opens, and v resets, on the head, as the overview and videos frame it. Framing
    the whole mesh left the face under a tenth of the window."""
    face, rig_path = write_fixture_rig(tmp_path)
    v = np.asarray(face.vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = hi - lo
    box = np.array([[x, y, z] for x in (lo[0] - size[0], hi[0] + size[0])
                    for y in (lo[1] - 10 * size[1], lo[1] - 0.1 * size[1])
                    for z in (lo[2], hi[2])])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.vstack([v, box])]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(face.faces)]
    n = len(v) + 1
    lines += [f"f {n + a} {n + b} {n + c}\nf {n + a} {n + c} {n + d}" for a, b, c, d in quads]
    body = tmp_path / "body.obj"
    body.write_text("\n".join(lines) + "\n", encoding="utf-8")
    script = tmp_path / "framing.py"
    script.write_text(FRAMING, encoding="utf-8")
    out = tmp_path / "framing.json"
    env = dict(os.environ, DISPLAY=xvfb, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, str(script), str(body), str(rig_path), str(out)],
                         env=env, capture_output=True, text=True, timeout=WINDOW_TIMEOUT,
                         cwd=tmp_path)
    assert run.returncode == 0, f"window process failed ({run.returncode}):\n{run.stderr[-3000:]}"
    result = json.loads(out.read_text())
    for key in ("opened", "reset"):
        xy = np.asarray(result[key])
        # the FDPs (brow to chin, ear to ear) fill a good part of the 700 px height, centred
        assert np.ptp(xy[:, 1]) > 0.4 * 700, (key, np.ptp(xy, axis=0))
        assert xy.min() > 0 and xy[:, 0].max() < 800 and xy[:, 1].max() < 700
        assert abs(np.median(xy[:, 0]) - 400) < 80 and abs(np.median(xy[:, 1]) - 350) < 120


def test_a_title_set_before_the_window_is_shown_waits_for_it(monkeypatch):
    # open3d maps its window a few frames after creating it. A title set before that found
    # no window, was dropped, and the window kept its made-up initial title until the next
    # edit changed the title (and, on a busy machine, the scripted session read no title).
    from autofdp.review.x11 import WindowTitle

    monkeypatch.delenv("DISPLAY", raising=False)
    title = WindowTitle("autofdp-review-initial", say=lambda _t: None)
    stored = []

    class FakeXlib:
        def XDefaultRootWindow(self, display):
            return 1

        def XStoreName(self, display, window, raw):
            stored.append((window, raw.decode()))

        def XInternAtom(self, display, name, only):
            return 0

        def XChangeProperty(self, *args):
            return 0

        def XFlush(self, display):
            return 0

    shown = []
    title._x11, title._display = FakeXlib(), 1
    title._find = lambda window, name, depth=0: 42 if shown else None
    title.set("head.obj: 79 FDPs")
    assert stored == []
    shown.append(True)
    title.retry()
    assert stored == [(42, "head.obj: 79 FDPs")]
    title.retry()  # nothing waits any more
    assert stored == [(42, "head.obj: 79 FDPs")]
