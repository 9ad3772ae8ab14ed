#!/usr/bin/env bash
# Installs autofdp on a Debian/Ubuntu machine, into a virtual environment of this checkout.
#
#   ./install.sh          the library and the autofdp command, in .venv/
#   ./install.sh --test   also the test tools (pytest, ruff, ...; Xvfb, xdotool, ffprobe, Blender,
#                         assimp and its test models: the heads made by others)
#
# 1. apt: the shared libraries the wheels load (EGL/Mesa for headless rendering; libusb and X11
#    for Open3D, whose review window also dlopens the X11 extensions GLFW uses) and, where the
#    Python has no working venv module (Debian's own python3), python3.X-venv.
# 2. A virtual environment .venv/ made with $PYTHON (default: the python3 on PATH; any
#    CPython >= 3.11: Debian's, pyenv's, conda's, or one inside an active venv). Debian's own
#    python3 refuses pip outside a venv (PEP 668); the venv is also what keeps the versions below.
# 3. pip install -e . (or .[test]) with every version pinned by requirements-lock.txt, the set
#    the tests ran with (scripts/update-lock.sh makes a new one).
# 4. Checks that every compiled module loads (a missing shared library shows here, not later).
#
# Environment: PYTHON (the interpreter for the venv), AUTOFDP_VENV (default .venv).
set -euo pipefail
cd "$(dirname "$0")"

say() { echo "install.sh: $*"; }
die() { echo "install.sh: error: $*" >&2; exit 1; }

test_tools=0
for arg in "$@"; do
  case "$arg" in
    --test) test_tools=1 ;;
    -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown option $arg (use --test or --help)" ;;
  esac
done

python="${PYTHON:-python3}"
venv="${AUTOFDP_VENV:-.venv}"
lock="requirements-lock.txt"
command -v "$python" >/dev/null || die "no $python on PATH; install Python 3.11 or newer \
(Debian/Ubuntu: apt-get install python3 python3-venv) or set PYTHON=/path/to/python3"
py_version=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
  || die "$python is Python $py_version; autofdp needs 3.11 or newer (set PYTHON=...)"

# What the wheels load on a bare Debian 12: ldd of every compiled module (open3d, cv2; numpy,
# scipy and imageio-ffmpeg's ffmpeg bring their own), the EGL driver PyOpenGL opens, and the X11
# libraries Open3D's GLFW dlopens for the review window.
apt_packages=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libusb-1.0-0 libx11-6 libx11-xcb1
              libxcursor1 libxext6 libxi6 libxinerama1 libxrandr2 libxrender1 libxxf86vm1)
(( test_tools )) && apt_packages+=(xvfb xdotool ffmpeg x11-utils blender python3-numpy
                                   assimp-utils assimp-testmodels)
if [[ ! -x "$venv/bin/python" ]] && ! "$python" -c 'import ensurepip, venv' 2>/dev/null; then
  apt_packages+=("python$py_version-venv")  # Debian splits venv and ensurepip out of python3
fi

if command -v dpkg-query >/dev/null && command -v apt-get >/dev/null; then
  missing=()
  for pkg in "${apt_packages[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" \
      || missing+=("$pkg")
  done
  if (( ${#missing[@]} )); then
    sudo=""
    if [[ $(id -u) -ne 0 ]]; then
      command -v sudo >/dev/null || die "need root to apt-get install ${missing[*]}"
      sudo="sudo"
    fi
    say "apt-get install ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends \
      "${missing[@]}" >/dev/null
  fi
else
  say "not a Debian/Ubuntu system: make sure these libraries are installed: ${apt_packages[*]}"
fi

if [[ ! -x "$venv/bin/python" ]]; then
  say "making the virtual environment $venv with $python (Python $py_version)"
  "$python" -m venv "$venv" || die "could not make $venv with $python"
fi
target="."
(( test_tools )) && target=".[test]"
say "pip install -e $target (versions from $lock)"
# PIP_CONSTRAINT also pins what pip's isolated build environment installs (setuptools).
PIP_CONSTRAINT="$PWD/$lock" PIP_DISABLE_PIP_VERSION_CHECK=1 \
  "$venv/bin/python" -m pip install -q -e "$target"

# Every compiled module autofdp uses, loaded once: a missing system library fails here, by name.
"$venv/bin/python" - <<'EOF' || die "a compiled module does not load (above); see the README's list of system libraries"
import os, subprocess
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
import cv2, open3d, scipy.sparse, trimesh, pyrender  # noqa: F401
from OpenGL import EGL  # noqa: F401
import imageio_ffmpeg
subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-version"], check=True, capture_output=True)
EOF
say "done: $venv/bin/autofdp is the command (or '. $venv/bin/activate' to put it on PATH)"
