"""``fes-bench graph``: one short lockstep run of the graph through fes-launch; the JSON line has
every figure, with values that belong to that run (no speed is asserted).

fes-bench runs in its own process group (``ros_domain``: killed at the end, and fes-launch's
children die with fes-launch); fes-launch leases its own ROS_DOMAIN_ID, localhost discovery.
"""
from __future__ import annotations

import json

from fes_launch.processes import script_argv


def test_bench_graph_lockstep_json(ros_domain):
    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "graph", "--mode", "lockstep",
                                        "--rate-hz", "50", "--duration", "0.5", "--strategy", "none",
                                        "--executor", "events"), name="fes-bench")
    assert proc.wait(240) == 0, proc.output()[-3000:]
    lines = [ln for ln in proc.output().splitlines() if ln.startswith("{")]
    assert len(lines) == 1, proc.output()
    r = json.loads(lines[0])
    assert {k: r[k] for k in ("benchmark", "mode", "rate_hz", "strategy", "executor")} == {
        "benchmark": "graph", "mode": "lockstep", "rate_hz": 50.0, "strategy": "none", "executor": "events"}
    assert r["ticks"] == 25 and r["simulated_s"] == 0.5
    assert r["deadline_misses"] == 0 and r["deadline_miss_fraction"] == 0.0     # lockstep waits for inputs
    assert 0 < r["wall_s"] and abs(r["realtime_factor"] - r["simulated_s"] / r["wall_s"]) < 0.2 * r["realtime_factor"]
    lat = r["latency_ms"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"]
    assert 0 < r["graph_up_s"] < r["launch_wall_s"]
