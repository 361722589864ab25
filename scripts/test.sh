#!/usr/bin/env bash
# Set up the venv (idempotent), lint (ruff), type-check (mypy) and run the whole test suite;
# any failure fails the script (set -e).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export AMENT_PREFIX_PATH="$PWD/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
.venv/bin/ruff check .          # lint (config: pyproject.toml [tool.ruff])
.venv/bin/mypy                  # types, strict on vocabulary, stimulator and controller cores
# the kernels compiled for the host CPU too, in their own cache: tests/test_reproducible.py compares the targets
FES_NUMBA_CPU=host NUMBA_CACHE_DIR="$PWD/.venv/numba-cache-host" .venv/bin/python -m fes_sim.warmup
exec .venv/bin/python -m pytest "$@"
