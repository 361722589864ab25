"""``fes-bench ring``: N processes forward one message around a ring on their own leased ROS
domain (localhost discovery); the JSON line's figures belong to that run, every member process
is gone when it is printed, and bad options are refused.  No speed is asserted.

fes-bench runs in its own process group (conftest's ``ros_domain``: killed at the end); the ring
members are children of ``fes_launch.ring``, each in its own group, stopped by it.
"""
from __future__ import annotations

import json

import pytest

from fes_graph.ring import lap_report
from fes_launch.processes import pid_alive, script_argv


def test_lap_report_figures():
    r = lap_report([1_000_000, 2_000_000, 3_000_000, 6_000_000], processes=4, cpu_s=0.002)
    assert r["laps"] == 4 and r["processes"] == 4
    assert r["wall_s"] == pytest.approx(0.012)
    assert r["laps_per_s"] == pytest.approx(4 / 0.012)
    assert r["lap_ms"]["mean"] == pytest.approx(3.0) and r["lap_ms"]["max"] == pytest.approx(6.0)
    assert r["lap_ms"]["p50"] == pytest.approx(2.5) and r["lap_ms"]["p99.9"] == pytest.approx(5.991)
    assert r["hop_us_mean"] == pytest.approx(750.0)
    assert r["member0_cpu_us_per_lap"] == pytest.approx(500.0)


@pytest.mark.parametrize("clock", [False, True])
def test_bench_ring_json_and_members_stopped(ros_domain, clock):
    """Also with --clock: member 0's node clock is then the sim time it published itself (at
    most one 10 ms tick per lap), else the wall clock."""
    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "ring", "--processes", "3",
                                        "--laps", "40", "--executor", "events", *(["--clock"] if clock else [])),
                            name="fes-bench")
    assert proc.wait(120) == 0, proc.output()[-3000:]
    lines = [ln for ln in proc.output().splitlines() if ln.startswith("{")]
    assert len(lines) == 1, proc.output()
    r = json.loads(lines[0])
    assert (r["benchmark"], r["processes"], r["laps"], r["executor"], r["clock"]) == ("ring", 3, 40, "events", clock)
    lap = r["lap_ms"]
    assert 0 < lap["p50"] <= lap["p99"] <= lap["p99.9"] <= lap["max"]
    assert r["laps_per_s"] == pytest.approx(1e3 / lap["mean"], rel=1e-9)
    assert r["hop_us_mean"] == pytest.approx(lap["mean"] * 1e3 / 3, rel=1e-9)
    assert r["member0_cpu_us_per_lap"] > 0
    assert (0 < r["member0_clock_s"] <= 40 * 0.01) if clock else r["member0_clock_s"] > 1e9
    assert len(r["member_pids"]) == 3 and not any(pid_alive(p) for p in r["member_pids"])


@pytest.mark.parametrize("args, message", [(("--processes", "1"), "at least 2 processes"),
                                           (("--laps", "0"), "must be >= 1")])
def test_bench_ring_refuses_bad_options(ros_domain, args, message):
    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "ring", *args), name="fes-bench")
    assert proc.wait(60) == 2
    assert message in proc.output()


@pytest.mark.realtime
def test_bench_ring_rt_schedules_the_members_as_the_nodes_they_stand_for(ros_domain):
    """--rt auto: member 0 (the plant's place) SCHED_FIFO 60 with its memory locked; the
    members 1, 2 of a ring of 3 get the controller's and the driver's priorities."""
    from fes_launch.ring import ring_priority

    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "ring", "--processes", "3", "--laps", "40",
                                        "--rt", "auto"), name="fes-bench")
    assert proc.wait(120) == 0, proc.output()[-3000:]
    r = json.loads([ln for ln in proc.output().splitlines() if ln.startswith("{")][0])
    s = r["scheduling"]
    assert r["rt"] == "auto" and (s["policy"], s["priority"], s["memory_locked"]) == ("SCHED_FIFO", 60, True)
    assert [ring_priority(i, 3, "auto") for i in range(3)] == [60, 56, 58]
    assert [ring_priority(i, 4, "auto") for i in range(4)] == [60, 52, 56, 58]
    assert [ring_priority(i, 4, "off") for i in range(4)] == [0, 0, 0, 0]
    assert not any(pid_alive(p) for p in r["member_pids"])
