"""What a new machine installs: the lock against pyproject's ranges, the wheel's package data.

``install.sh`` installs the exact versions of ``requirements-lock.txt``; these tests keep that
file honest (every dependency pinned, inside pyproject's range) and check that a built wheel, not
only a checkout, carries the demo face, its FAP clip, the tables and the models.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "requirements-lock.txt"


def _pyproject_requirements() -> list[Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = [r for group in project["optional-dependencies"].values() for r in group]
    return [Requirement(r) for r in project["dependencies"] + extras]


def _lock() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, sep, version = line.partition("==")
            assert sep and version, f"{LOCK.name}: not an exact pin: {line!r}"
            pins[canonicalize_name(name)] = version
    return pins


def test_every_dependency_is_pinned_inside_its_range():
    pins = _lock()
    for req in _pyproject_requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is in pyproject.toml but not in {LOCK.name}"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"{LOCK.name} pins {req.name}=={pins[name]}, outside pyproject's {req.specifier}"


def test_the_lock_pins_the_build_backend():
    build = tomllib.loads((REPO / "pyproject.toml").read_text())["build-system"]["requires"]
    pins = _lock()
    for req in map(Requirement, build):
        assert req.specifier.contains(pins[canonicalize_name(req.name)])


@pytest.mark.skipif(os.environ.get("AUTOFDP_LOCKED") != "1",
                    reason="AUTOFDP_LOCKED=1 (set by .ci/run) checks the installed versions")
def test_the_environment_running_the_tests_is_the_lock():
    wrong = []
    for name, version in _lock().items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            wrong.append(f"{name} not installed")
            continue
        if installed != version:
            wrong.append(f"{name} {installed} (lock {version})")
    assert not wrong, "; ".join(wrong)


@pytest.mark.slow
def test_a_built_wheel_carries_the_demo_and_the_models(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(REPO)], check=True, capture_output=True,
                   env={**os.environ, "PIP_DISABLE_PIP_VERSION_CHECK": "1"})
    (wheel,) = tmp_path.glob("autofdp-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ["autofdp/data/demo/astronaut_face.obj", "autofdp/data/demo/astronaut_face.mtl",
                   "autofdp/data/demo/astronaut_face.png", "autofdp/data/demo/demo_talk.fap",
                   "autofdp/data/demo/README.md", "autofdp/data/demo/makehuman_head.obj",
                   "autofdp/data/demo/makehuman_head.LICENSE.md", "autofdp/data/fap_table.csv",
                   "autofdp/models/face_landmark.tflite", "autofdp/models/LICENSE.mediapipe",
                   "autofdp/data/expressions.csv", "autofdp/data/visemes.csv"]:
        assert needed in names, f"{needed} is not in {wheel.name}"
    # Unpacked away from the checkout, the demo's inputs and the models are found and load.
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import autofdp.workflow as p, autofdp.detect.landmarks as l; "
            f"assert str(p.DEFAULT_FACE).startswith({str(site)!r}), p.DEFAULT_FACE; "
            "assert p.DEFAULT_FACE.is_file() and p.DEMO_FAP.is_file(); "
            f"assert str(p.DEMO_HEAD).startswith({str(site)!r}) and p.DEMO_HEAD.is_file(); "
            "l.LandmarkDetector(); print('ok')")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(site)})
    assert done.stdout.strip() == "ok", done.stderr


def test_install_script_parses_and_refuses_unknown_options():
    subprocess.run(["bash", "-n", str(REPO / "install.sh")], check=True)
    done = subprocess.run(["bash", str(REPO / "install.sh"), "--tset"], capture_output=True,
                          text=True)
    assert done.returncode == 1
    assert done.stderr.strip() == "install.sh: error: unknown option --tset (use --test or --help)"
