#!/usr/bin/env bash
# Makes requirements-lock.txt anew: the newest versions pyproject.toml's ranges allow today
# (less those scripts/lock-holds.txt holds back, each with its reason), resolved together in a
# fresh virtual environment, with the test extras and the build backend.
#
#   scripts/update-lock.sh                 # then: ./install.sh --test && .venv/bin/python -m pytest
#   PYTHON=python3.12 scripts/update-lock.sh
#
# Commit the lock only when the tests pass with it.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$python" -m venv "$tmp/venv"
export PIP_DISABLE_PIP_VERSION_CHECK=1
"$tmp/venv/bin/python" -m pip install -q -c scripts/lock-holds.txt ".[test]" "setuptools>=68"
{
  echo "# Exact versions tested together; made by scripts/update-lock.sh on $(date -u +%F)"
  echo "# with $("$tmp/venv/bin/python" -c 'import platform; print("Python", platform.python_version(), platform.machine())')."
  echo "# Used as pip constraints by install.sh; pyproject.toml keeps the ranges. Do not edit."
  "$tmp/venv/bin/python" -m pip freeze --all --exclude-editable \
    | grep -v -i -E '^(pip|autofdp)[= ]' | LC_ALL=C sort -f
} > requirements-lock.txt.new
mv requirements-lock.txt.new requirements-lock.txt
echo "update-lock.sh: wrote requirements-lock.txt ($(grep -c '==' requirements-lock.txt) pins)"
