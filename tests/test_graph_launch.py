"""The node graph end to end: fes-launch starting every node as a process (issue 5).

Every test runs in the ``ros_domain`` fixture's isolated domain; fes-launch is started through
it (stopped by SIGINT -> SIGTERM -> SIGKILL at teardown), and the node processes fes-launch
started (it prints their pids) are killed by pid at teardown if any survived.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fes_launch.launch import launched_children
from fes_launch.processes import pid_alive, script_argv
from lockstep_compare import differences_from_runner


def _wait(proc, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within {timeout_s} s; output:\n{proc.output()[-3000:]}")


@pytest.mark.parametrize("strategy, duration_s", [("open_loop", 1.5), ("pdmr", 1.0)])
def test_lockstep_graph_reproduces_in_process_runner(launch, tmp_path, strategy, duration_s):
    ticks, summary = tmp_path / "ticks.npz", tmp_path / "summary.json"
    proc = launch("--mode", "lockstep", "--strategy", strategy, "--duration", str(duration_s),
                  "--tick-log", str(ticks), "--summary-json", str(summary))
    code = _wait(proc, 60.0)
    assert code == 0, proc.output()[-3000:]
    stats, n, worst, applied_pw_us = differences_from_runner(str(ticks), strategy, duration_s)
    assert stats["ticks"] == n == round(duration_s * 100) and stats["deadline_misses"] == 0
    sys.stderr.write(f"\nlockstep {strategy} vs in-process: largest differences {worst}\n")
    assert all(d == 0.0 for d in worst.values()), f"graph differs from fes_sim.runner: {worst}"
    assert np.any(applied_pw_us > 0) or strategy == "none"   # the test saw stimulation
    s = json.loads(summary.read_text())
    assert s["graph"]["ticks"] == n and "stood_up" in s["metrics"]


@pytest.mark.parametrize("structure", ["deficit", "proportional"])
def test_chrelms_structure_reaches_the_controller_node_through_a_params_file(launch, tmp_path, structure):
    """`chrelms_structure` in the controller's parameters: the lockstep graph applies, tick for
    tick, what the in-process runner's CHRELMS of that structure applies (and the two readings
    differ, so the parameter was not ignored)."""
    from fes_controller_node.strategies import make_strategy
    from fes_plant_node.tick_log import read_plant_log
    from fes_sim.runner import RunConfig, run

    params, ticks = tmp_path / "params.yaml", tmp_path / "ticks.npz"
    params.write_text(f"controller:\n  ros__parameters:\n    chrelms_structure: {structure}\n")
    proc = launch("--mode", "lockstep", "--strategy", "chrelms", "--duration", "1.5", "--params-file", str(params),
                  "--tick-log", str(ticks))
    assert _wait(proc, 60.0) == 0, proc.output()[-3000:]
    cols, _ = read_plant_log(str(ticks))
    runs = {s: np.array(run(make_strategy("chrelms", structure=s), RunConfig(1.5, 100.0)).applied_pw_us)
            for s in ("deficit", "proportional")}
    assert np.array_equal(cols["applied_pw_us"], runs[structure])
    other = runs["proportional" if structure == "deficit" else "deficit"]
    assert np.max(np.abs(cols["applied_pw_us"] - other)) > 10.0      # [us]: the readings differ


def test_realtime_run_reports_deadline_misses_and_latency(launch, tmp_path):
    summary = tmp_path / "summary.json"
    # arm support only and 1 s, so that a slow VM's late arm loads cannot make the body collapse;
    # how many deadlines are met is measured (summary, benchmarks), not asserted here
    proc = launch("--mode", "realtime", "--strategy", "none", "--duration", "1",
                  "--rate-hz", "100", "--summary-json", str(summary))
    code = _wait(proc, 60.0)
    out = proc.output()
    assert code == 0, out[-3000:]
    g = json.loads(summary.read_text())["graph"]
    assert g["mode"] == "realtime" and g["finished"] and g["ticks"] == 100
    assert 0 <= g["deadline_misses"] <= g["ticks"]
    assert g["deadline_misses"] == int(round(g["deadline_miss_fraction"] * g["ticks"]))
    assert 0 < g["latency_samples"] <= g["ticks"]     # answered ticks were timed
    assert 0 < g["latency_p50_ms"] <= g["latency_p99_ms"] <= g["latency_max_ms"] < 1000
    # paced by the wall clock: never faster than real time (how much slower a loaded VM makes it
    # is measured by fes-bench graph, not asserted here; 5x is "it kept running")
    assert 0.99 * (g["ticks"] - 1) / 100.0 <= g["wall_s"] < 5.0 * (g["ticks"] - 1) / 100.0
    assert "deadline misses" in out and "p50/p99/max" in out
    sys.stderr.write(f"\nrealtime 100 Hz: misses {g['deadline_misses']}/{g['ticks']}, latency p50/p99/max "
                     f"{g['latency_p50_ms']:.2f}/{g['latency_p99_ms']:.2f}/{g['latency_max_ms']:.2f} ms\n")


def test_launch_names_a_node_that_dies_and_exits_nonzero(launch):
    """... and, first, removes the shared memory a killed participant left (fes_launch.shm)."""
    from fes_launch.shm import MIN_AGE_S, SHM_DIR
    planted = os.path.join(SHM_DIR, f"fastrtps_{os.urandom(8).hex()}")
    with open(planted, "wb") as f:
        f.write(b"\0" * 4096)
    open(planted + "_el", "wb").close()                      # nobody holds it: its owner died
    past = time.time() - MIN_AGE_S - 1
    os.utime(planted + "_el", (past, past))
    proc = launch("--mode", "lockstep", "--strategy", "none", "--duration", "120")
    deadline = time.monotonic() + 40.0
    while "graph up" not in proc.output():
        assert proc.running(), proc.output()[-3000:]
        assert time.monotonic() < deadline, f"graph not up:\n{proc.output()[-3000:]}"
        time.sleep(0.1)
    # gone once a graph is up; /dev/shm is shared by the suite's parallel launches, so the
    # launch that removed it (and says "removed N shared-memory segments") may be another one
    assert not os.path.exists(planted) and not os.path.exists(planted + "_el"), proc.output()[-3000:]
    children = launched_children(proc.output())
    assert set(children) == {"plant", "arm", "controller", "stimulator"}
    os.killpg(children["controller"], signal.SIGKILL)
    code = _wait(proc, 30.0)
    out = proc.output()
    assert code != 0
    assert re.search(rf"error: controller \(pid {children['controller']}\) died", out), out[-3000:]
    time.sleep(0.2)
    assert [n for n, pid in children.items() if pid_alive(pid)] == []   # the rest was stopped


_BAD_PARAMETERS = [
    (("fes-plant-node", "fes_plant_node.node", "--ros-args", "-p", "rate_hz:=300.0"), "rate_hz"),
    (("fes-plant-node", "fes_plant_node.node", "--ros-args", "-p", "mode:=fast"), "parameter mode"),
    (("fes-controller-node", "fes_controller_node.node", "--ros-args", "-p", "strategy:=magic"),
     "parameter strategy"),
    (("fes-arm-model-node", "arm_model_node.node", "--ros-args", "-p", "force_y_limit_n:=-1.0"),
     "force_y_limit_n"),
    (("fes-controller-node", "fes_controller_node.node", "--ros-args", "-p", "strategy:=chrelms",
      "-p", "chrelms_structure:=both"), "chrelms_structure"),
]


def test_invalid_parameter_is_a_clean_error_exit(ros_domain):
    procs = [(ros_domain.start(script_argv(*argv), name=argv[0]), argv, needle) for argv, needle in _BAD_PARAMETERS]
    for proc, argv, needle in procs:             # all started at once: one startup time
        code = proc.wait(30.0)
        out = proc.output()
        assert code == 2, out
        assert needle in out and "Traceback" not in out
        errors = [ln for ln in out.splitlines() if "error" in ln]
        assert len(errors) == 1 and errors[0].startswith(f"{argv[0]}: error: "), out


def test_launch_refuses_a_bad_params_file_before_starting(launch, tmp_path):
    params = tmp_path / "bad.yaml"
    params.write_text("plant:\n  ros__parameters:\n    republish_s: -1.0\n")
    proc = launch("--mode", "lockstep", "--duration", "1", "--params-file", str(params))
    code = _wait(proc, 40.0)
    out = proc.output()
    assert code == 2 and launched_children(out) == {}, out[-3000:]
    assert re.search(r"error: params file .*bad.yaml: plant: parameter republish_s: expected float in "
                     r"\[0.01, 60\], got -1.0", out), out[-3000:]
    assert "Traceback" not in out
