#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment at .venv/ and install the
# project with its test extras. Idempotent: a second run only re-checks pins.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
# the ROS wheels put package.xml files in .venv/share/: colcon must not take them for this
# checkout's packages when the checkout sits in a workspace's src/ (docs/WORKSPACE.md)
touch .venv/COLCON_IGNORE
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test]"
# compile the numba kernels once into their on-disk cache (fresh clone: 48 s on the 2-core VM; then ~1.5 s)
.venv/bin/python -m fes_sim.warmup
