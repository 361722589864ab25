#!/usr/bin/env bash
# Set up the venv (idempotent), launch the node graph (PDMR, realtime, 100 Hz, 5 s) recording
# it to MCAP, print its summary, then write the report (metrics + figure) from the bag.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export AMENT_PREFIX_PATH="$PWD/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
mkdir -p out/demo bags/runs
.venv/bin/fes-launch --strategy pdmr --mode realtime --rate-hz 100 --duration 5 \
  --record bags/runs/demo.mcap --summary-json out/demo/summary.json
.venv/bin/fes-report bags/runs/demo.mcap --out out/demo
echo "figures and metrics in out/demo/, bag in bags/runs/demo.mcap"
