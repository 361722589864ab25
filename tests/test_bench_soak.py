"""``fes-bench soak``: its argument checks (a bad value: exit 2, one line naming it), the RSS
reading, and one short lockstep soak through fes-launch (the JSON line and the table describe
every node; no memory figure is asserted: that is what the bench measures).

fes-bench runs in its own process group (``ros_domain``: killed at the end, and fes-launch's
children die with fes-launch); fes-launch leases its own ROS_DOMAIN_ID, localhost discovery.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from fes_launch.processes import script_argv
from fes_sim import bench
from fes_sim.soak import proc_memory_mb

NODES = {"plant", "arm", "controller", "stimulator"}       # fes-launch's keys


@pytest.mark.parametrize("args, named", [
    (["--lockstep-s", "-1"], "--lockstep-s"),
    (["--lockstep-s", "nan"], "--lockstep-s"),
    (["--realtime-s", "ten"], "--realtime-s"),
    (["--realtime-s", "inf"], "--realtime-s"),
    (["--lockstep-s", "0", "--realtime-s", "0"], "nothing to run"),
    (["--target-mb", "0"], "--target-mb"),
    (["--sample-s", "-0.5"], "--sample-s"),
    (["--rate-hz", "0"], "--rate-hz"),
    (["--strategy", "nope"], "--strategy"),
])
def test_soak_refuses_bad_arguments_with_exit_2(capsys, args, named):
    with pytest.raises(SystemExit) as exc:
        bench.main(["soak", *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert named in err[-1] and err[-1].startswith("fes-bench soak: error:"), err


def test_proc_memory_reads_this_process_and_none_for_a_gone_one():
    rss, hwm = proc_memory_mb(os.getpid())
    assert 1.0 < rss <= hwm
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert proc_memory_mb(child.pid) is None


def test_soak_lockstep_json_and_table(ros_domain):
    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "soak", "--lockstep-s", "2",
                                        "--realtime-s", "0", "--rate-hz", "50", "--strategy", "none",
                                        "--sample-s", "0.2"), name="fes-bench")
    rc = proc.wait(240)
    out = proc.output()
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    assert len(lines) == 1, out[-3000:]
    r = json.loads(lines[0])
    assert rc == (0 if r["within_target"] else 1), out[-3000:]
    assert r["benchmark"] == "soak" and r["target_growth_mb"] == 20.0 and len(r["runs"]) == 1
    run = r["runs"][0]
    assert run["mode"] == "lockstep" and run["ticks"] == 100 and run["simulated_s"] == 2.0
    assert set(run["nodes"]) == NODES
    for key, n in run["nodes"].items():
        assert 10.0 < n["start_mb"] <= n["peak_mb"] and n["end_mb"] <= n["peak_mb"], key
        assert n["growth_mb"] == pytest.approx(n["end_mb"] - n["start_mb"]), key
        assert 10.0 < n["end_mb"] - n["second_half_growth_mb"] <= n["peak_mb"], key      # the middle reading
    assert r["max_growth_mb"] == max(n["growth_mb"] for n in run["nodes"].values())
    table = out[out.index(lines[0]) + len(lines[0]):]
    assert all(f"lockstep   {key:<12}" in table for key in NODES), table
    assert "target of 20 MB per node" in table
