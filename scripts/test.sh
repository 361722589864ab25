#!/usr/bin/env bash
# Set up the venv (idempotent), lint (ruff), type-check (mypy) and run the whole test suite;
# any failure fails the script.  With no arguments the suite runs in two parts: every test not
# marked `realtime` on pytest-xdist workers (one more than the CPUs, at most 6: a graph test
# waits on discovery and its processes a quarter of its time; each test on its own ROS domain,
# every process on the default scheduler), then the `realtime` ones alone (they take SCHED_FIFO,
# which would take the cores from a parallel test).  Arguments go to one plain pytest run.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export AMENT_PREFIX_PATH="$PWD/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
.venv/bin/ruff check .          # lint (config: pyproject.toml [tool.ruff])
.venv/bin/mypy                  # types, strict on vocabulary, stimulator and controller cores
# the kernels compiled for the host CPU too, in their own cache: tests/test_reproducible.py compares the targets
FES_NUMBA_CPU=host NUMBA_CACHE_DIR="$PWD/.venv/numba-cache-host" .venv/bin/python -m fes_sim.warmup
if [ $# -gt 0 ]; then
  exec .venv/bin/python -m pytest "$@"
fi
workers=$(( $(nproc) + 1 ))
workers=$(( workers > 6 ? 6 : workers ))
start=$SECONDS
rc=0
.venv/bin/python -m pytest -n "$workers" --dist loadgroup -m "not realtime" || rc=$?
.venv/bin/python -m pytest -m realtime || rc=$?
echo "test.sh: the suite took $(( (SECONDS - start) / 60 )) min $(( (SECONDS - start) % 60 )) s ($workers workers, then the realtime tests alone); exit $rc"
exit "$rc"
