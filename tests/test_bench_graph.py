"""``fes-bench graph``: one short lockstep run of the graph through fes-launch; the JSON line has
every figure, with values that belong to that run (no speed is asserted).

fes-bench runs in its own process group (``ros_domain``: killed at the end, and fes-launch's
children die with fes-launch); fes-launch leases its own ROS_DOMAIN_ID, localhost discovery.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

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
    assert r["rt"] == "off" and set(r["scheduling"].values()) == {"OTHER"}     # fes-launch's default: $FES_RT (conftest)
    assert r["deadline_misses"] == 0 and r["deadline_miss_fraction"] == 0.0     # lockstep waits for inputs
    assert 0 < r["wall_s"] and abs(r["realtime_factor"] - r["simulated_s"] / r["wall_s"]) < 0.2 * r["realtime_factor"]
    lat = r["latency_ms"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["max"]
    assert 0 < r["graph_up_s"] < r["launch_wall_s"]


@pytest.mark.realtime
def test_bench_graph_compare_rt_json(ros_domain):
    """--compare-rt --repeat 1 --load 1: a run with --rt off then one with --rt auto, each beside
    one busy loop; how each process was scheduled, the load average and the pair's ratios."""
    from fes_graph.realtime import PRIORITIES

    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "graph", "--mode", "lockstep",
                                        "--rate-hz", "50", "--duration", "0.5", "--strategy", "none",
                                        "--compare-rt", "--repeat", "1", "--load", "1"), name="fes-bench")
    assert proc.wait(300) == 0, proc.output()[-3000:]
    r = json.loads([ln for ln in proc.output().splitlines() if ln.startswith("{")][0])
    assert (r["benchmark"], r["load"], r["repeat"]) == ("graph-compare-rt", 1, 1)
    off, auto = r["runs"]
    assert (off["rt"], auto["rt"], off["load"], auto["load"]) == ("off", "auto", 1, 1)
    assert set(off["scheduling"].values()) == {"OTHER"}
    assert auto["scheduling"] == {k: f"FIFO {PRIORITIES[k]}" for k in ("launcher", "plant", "arm", "controller",
                                                                      "stimulator")}
    assert off["ticks"] == auto["ticks"] == 25
    assert all(v >= 0 for run in (off, auto) for v in run["loadavg"].values())
    pair = r["pairs"][0]
    assert pair["realtime_factor_auto_over_off"] == auto["realtime_factor"] / off["realtime_factor"]
    assert pair["latency_p99_off_over_auto"] == off["latency_ms"]["p99"] / auto["latency_ms"]["p99"]
    assert "repeat 1/1, --rt off" in proc.output() and "repeat 1/1, --rt auto" in proc.output()


def test_busy_load_runs_at_normal_priority_and_is_stopped():
    import os

    from fes_launch.processes import pid_alive
    from fes_sim.bench import BusyLoad

    with BusyLoad(2, 30.0) as load:
        pids = [p.pid for p in load.procs]
        assert len(pids) == 2 and all(pid_alive(p) for p in pids)
        assert {os.sched_getscheduler(p) for p in pids} == {os.SCHED_OTHER}
        assert {os.getpgid(p) for p in pids} == {pids[0]}           # one group, stopped at once
    assert not any(pid_alive(p) for p in pids)
    assert [p.returncode for p in load.procs] == [-9, -9]


@pytest.mark.parametrize("args, message", [
    (("--compare-rt", "--rt", "off"), "--compare-rt runs --rt off and --rt auto itself"),
    (("--repeat", "3"), "--repeat is the number of pairs of --compare-rt"),
    (("--load", "-1"), "--load must be >= 0, got -1")])
def test_bench_graph_refuses_bad_options(args, message):
    proc = subprocess.run([sys.executable, "-m", "fes_sim.bench", "graph", "--mode", "lockstep", *args],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
