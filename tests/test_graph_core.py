"""The graph's tick logic without ROS processes (the loops beside each node.py) and the exact shoulder mapping."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fes_msgs_py import convert as c
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_controller_node.core import ControllerCore
from fes_graph.params import ConfigError, Param, check_param
from fes_msgs_py.timebase import tick_seconds
from fes_plant_node.loop import PlantLoop
from fes_msgs_py.stimulation import stimulation_command
from fes_msgs_py.timebase import tick_ns

MS = 1_000_000


def _applied(pw: float, stamp: int):
    return stimulation_command([pw, 0, 0, 0, 0], [30.0 if pw else 0.0, 0, 0, 0, 0], stamp)


@pytest.fixture(scope="module")
def loops():
    return lambda mode, **kw: PlantLoop(mode, 100.0, **kw)


def test_tick_seconds_is_the_runners_float():
    for k in (1, 3, 7, 123, 4999):
        t = tick_ns(k, 100.0)
        assert tick_seconds(t) == t * 1e-9
    # the difference that matters: t_ns / 1e9 is not always the same float as t_ns * 1e-9
    assert any(tick_ns(k, 100.0) / 1e9 != tick_ns(k, 100.0) * 1e-9 for k in range(1000))


def test_lockstep_waits_for_both_inputs_of_its_own_tick(loops):
    loop = loops("lockstep", duration_s=0.03)
    assert not loop.on_load(ShoulderLoad(1.0, 2.0, 3.0), 0, 0)      # before the publish: stale
    assert loop.stale == 1
    loop.published(0)
    assert not loop.on_load(ShoulderLoad(1.0, 2.0, 3.0), 0, 1 * MS)
    with pytest.raises(RuntimeError):
        loop.advance(2 * MS)
    assert not loop.on_applied(_applied(100.0, 10 * MS), 2 * MS)     # wrong stamp: ignored
    assert loop.on_applied(_applied(100.0, 0), 3 * MS)
    out = loop.advance(4 * MS)
    assert out is not None and loop.k == 1 and loop.t_ns == 10 * MS
    cols = loop.log_arrays()
    assert cols["load"].tolist() == [[1.0, 2.0, 3.0]] and cols["applied_pw_us"][0, 0] == 100.0
    assert loop.deadline_misses == 0


def test_lockstep_finishes_after_duration(loops):
    loop = loops("lockstep", duration_s=0.02)
    for k in range(2):
        loop.published(k)
        loop.on_load(ShoulderLoad(), loop.t_ns, k)
        loop.on_applied(_applied(0.0, loop.t_ns), k)
        result = loop.advance(k)
    assert result is None and loop.finished and loop.stats()["ticks"] == 2
    assert not loop.ready()


def test_realtime_holds_missing_inputs_counts_misses_and_measures_latency(loops):
    loop = loops("realtime")
    loop.published(0)                                            # tick 0: the handshake
    loop.on_load(ShoulderLoad(0.0, 100.0, 0.0), 0, 1 * MS)
    loop.on_applied(_applied(200.0, 0), 2 * MS)
    loop.advance(3 * MS)
    loop.published(3 * MS)                                       # tick 1 published; only the load answers
    loop.on_load(ShoulderLoad(0.0, 150.0, 0.0), 10 * MS, 4 * MS)
    loop.advance(13 * MS)
    loop.published(13 * MS)                                      # tick 2: nothing answers in time
    loop.on_applied(_applied(300.0, 10 * MS), 15 * MS)           # tick 1's applied, too late
    loop.advance(23 * MS)
    cols, s = loop.log_arrays(), loop.stats()
    assert cols["applied_pw_us"][:, 0].tolist() == [200.0, 200.0, 300.0]   # held; then the newest
    assert cols["load"][:, 1].tolist() == [100.0, 150.0, 150.0]
    assert cols["missed_applied"].tolist() == [False, True, True]
    assert cols["missed_load"].tolist() == [False, False, True]
    assert s["deadline_misses"] == 2 and s["missed_applied"] == 2 and s["missed_handle_wrench"] == 1
    assert s["latency_samples"] == 1 and s["latency_max_ms"] == 12.0     # tick 0 excluded, tick 1 late
    assert s["latency_p50_ms"] == s["latency_p99_ms"] == 12.0 and s["latency_after_flush"] == 0
    assert cols["latency_ns"].tolist() == [-1, 12 * MS, -1]


def test_realtime_catches_up_late_timer_ticks(loops):
    loop = loops("realtime")
    assert loop.realtime_due(0) == 0                            # not started
    loop.published(0)
    loop.on_load(ShoulderLoad(), 0, 0)
    loop.on_applied(_applied(0.0, 0), 0)
    loop.advance(1000 * MS)                                      # handshake over at 1 s wall
    assert loop.realtime_due(1005 * MS) == 0
    assert loop.realtime_due(1010 * MS) == 1
    assert loop.realtime_due(1035 * MS) == 3 and loop.overruns == 2


class _Counting:
    name = "counting"

    def __init__(self, uses_handle_load=True):
        self.calls = []
        self.uses_handle_load = uses_handle_load

    def command(self, m):
        from fes_controller_node.strategy import Stimulation
        self.calls.append(m)
        return Stimulation(np.full(5, 100.0 + len(self.calls)), np.full(5, 30.0))


def _sample(stamp):
    return c.JointSample(np.array([0.1, 1.2, -1.3]), np.array([0.0, 0.5, 0.2]), stamp)


def test_controller_answers_each_stamp_once_and_repeats_the_cached_answer():
    strat = _Counting()
    core = ControllerCore(strat)
    assert core.on_joints(_sample(10 * MS)) is None
    cmd = core.on_load(ShoulderLoad(1.0, 2.0, 3.0), 10 * MS)
    assert cmd is not None and cmd.stamp_ns == 10 * MS and cmd.pulse_width_us[0] == 101.0
    m = strat.calls[0]
    assert m.t_s == 0.0 and m.handle == ShoulderLoad(1.0, 2.0, 3.0)      # the run starts at the first stamp
    assert m.joint_angle_rad == (0.1, 1.2, -1.3)
    # the plant republished the tick: same command, the strategy is not asked again
    assert core.on_joints(_sample(10 * MS)) is None
    assert core.on_load(ShoulderLoad(1.0, 2.0, 3.0), 10 * MS) is cmd
    assert len(strat.calls) == 1 and core.repeated == 1
    # an older stamp is never answered
    core.on_joints(_sample(0))
    assert core.on_load(ShoulderLoad(), 0) is None and core.ignored >= 1
    # the next tick in either order
    assert core.on_load(ShoulderLoad(), 20 * MS) is None
    assert core.on_joints(_sample(20 * MS)).pulse_width_us[0] == 102.0


def test_controller_without_handle_load_answers_from_joint_states_alone():
    strat = _Counting(uses_handle_load=False)
    core = ControllerCore(strat)
    cmd = core.on_joints(_sample(10 * MS))
    assert cmd is not None and cmd.stamp_ns == 10 * MS
    assert strat.calls[0].handle == ShoulderLoad()
    assert core.on_load(ShoulderLoad(1.0, 2.0, 3.0), 10 * MS) is None      # late load: ignored
    assert core.on_joints(_sample(10 * MS)) is cmd and len(strat.calls) == 1


def test_check_param_types_and_ranges():
    p = Param("rate_hz", 100.0, "rate", 1.0, 1000.0)
    assert check_param(p, 100) == 100.0 and isinstance(check_param(p, 100), float)
    for bad in (0.5, 1e4, "100", True, math.nan):
        with pytest.raises(ConfigError, match="parameter rate_hz"):
            check_param(p, bad)
    with pytest.raises(ConfigError, match="one of a, b"):
        check_param(Param("x", "a", "x", choices=("a", "b")), "c")
    with pytest.raises(ConfigError):
        check_param(Param("g", 1.0, "g", 0.0, 5.0, lo_open=True), 0.0)
    with pytest.raises(ConfigError):
        check_param(Param("n", 1, "n", 0, 10), 1.5)


@settings(max_examples=300, deadline=None)
@given(st.floats(-math.pi, math.pi, allow_nan=False))
def test_shoulder_state_trunk_round_trip_is_exact(th):
    """The graph must hand the arm model the same theta3 float as the in-process runner."""
    if th != 0.0 and abs(th) < 1e-300:
        return   # subnormal angles: documented as not exact
    back, _ = c.shoulder_state_from_msg(c.shoulder_state_msg(ShoulderState(0.1, 1.0, th), 0))
    assert back.trunk_rad == th
    qz, qw = c.trunk_quaternion(th)
    assert abs(math.hypot(qz, qw) - 1.0) < 1e-15 and qz == pytest.approx(math.sin(-th / 2), abs=1e-15)


def test_split_ros_args_keeps_the_programs_options_and_hands_the_rest_to_rclpy():
    from fes_graph.cli import split_ros_args
    assert split_ros_args(["-o", "x.mcap", "--ros-args", "-p", "a:=1"]) == (["-o", "x.mcap"], ["--ros-args", "-p", "a:=1"])
    assert split_ros_args(("bag.mcap", "--rate", "2")) == (["bag.mcap", "--rate", "2"], [])
    assert split_ros_args(["--ros-args"]) == ([], ["--ros-args"])


class _FakeInfo:
    def __init__(self, node_name):
        self.node_name = node_name


class _FakeGraph:
    """A node's graph view and one writer's matched count, set by the test; counts queries."""

    def __init__(self):
        self.names, self.matched, self.queries = [], 0, 0

    def get_subscriptions_info_by_topic(self, topic):
        self.queries += 1
        return [_FakeInfo(n) for n in self.names]


class _FakePub:
    topic_name = "/stimulation/command"

    def __init__(self, graph):
        self.graph = graph

    def get_subscription_count(self):
        return self.graph.matched


@pytest.mark.parametrize("recorder", [None, "fes_recorder"])
def test_subscriber_report_does_not_settle_on_a_subscriber_not_yet_named(monkeypatch, recorder):
    """The recorder's subscription listed as _NODE_NAME_UNKNOWN_ (discovery of node names lags
    the endpoint's) with every writer matched: the report must be asked again, or fes-launch
    never sees the recorder by name and the recording never counts as connected."""
    from fes_graph.counting import RECORDER_ENV, UNKNOWN_NODE, PublishCounts

    if recorder is None:
        monkeypatch.delenv(RECORDER_ENV, raising=False)
    else:
        monkeypatch.setenv(RECORDER_ENV, recorder)
    graph = _FakeGraph()
    counts = PublishCounts()
    counts.counted(graph, _FakePub(graph))
    key = "subscribers /stimulation/command"
    graph.names, graph.matched = [UNKNOWN_NODE, "stimulator_driver"], 2
    assert counts.subscriber_report(graph)[key] == f"2 matched of 2: {UNKNOWN_NODE},stimulator_driver"
    graph.names = ["fes_recorder", "stimulator_driver"]              # same matched count, now named
    assert counts.subscriber_report(graph)[key] == "2 matched of 2: fes_recorder,stimulator_driver"
    settled_at = graph.queries
    assert counts.subscriber_report(graph)[key] == "2 matched of 2: fes_recorder,stimulator_driver"
    assert graph.queries == settled_at                               # settled: no graph query
    graph.matched = 3                                                # a change is seen at once
    graph.names = ["fes_recorder", "plant", "stimulator_driver"]
    assert counts.subscriber_report(graph)[key].startswith("3 matched of 3")
    if recorder is not None:      # without the recorder among them a report never settles
        graph.names, graph.matched = ["stimulator_driver"], 1
        counts.subscriber_report(graph)
        before = graph.queries
        counts.subscriber_report(graph)
        assert graph.queries == before + 1
