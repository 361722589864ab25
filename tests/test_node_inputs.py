"""Nodes survive bad input (controller, arm model; ``docs/SAFETY.md``).

Core level (no ROS processes): every malformed or implausible joint_states, handle_wrench and
shoulder_state is rejected, counted under its reason, never reaches the strategy / arm model,
and the next valid message gets the answer an undisturbed core gives; a far-future stamp does
not silence the controller; the sensor timeout is an ERROR.  A property test fuzzes
joint_states.  ROS level: real ``fes-controller-node`` and ``fes-arm-model-node`` processes
are fed the malformed messages and stay up, report the counts in /diagnostics and answer only
the valid ones (processes stopped by pgid at teardown: conftest's ``ros_domain``); a plant node
(in the test process, over DDS) counts and ignores malformed handle_wrench.
"""
from __future__ import annotations

import math
import sys
import time

from builtin_interfaces.msg import Time
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from arm_model_node.arm import ArmModel, ArmParams
from arm_model_node.core import ArmCore
from arm_model_node.reference import MinJerkReference
from fes_controller_node.core import ControllerCore
from fes_controller_node.strategy import Stimulation
from fes_msgs_py import auth, signed
from fes_msgs_py import convert as c
from fes_msgs_py.inputs import InputPolicy
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_msgs_py.validate import REASONS, InputError

MS = 1_000_000
S = 1_000 * MS
T1, T2 = 5 * S, 5 * S + 20 * MS          # two valid ticks [ns]
WALL0 = 1_000 * S                        # realtime: the node's wall clock at stamp 0 [ns]
POS, VEL = (0.1, 1.2, -1.3), (0.0, 0.5, 0.2)


class Spy:
    """A stateful strategy whose answer depends on the measurement and on how often it was asked
    (a bad message reaching it changes every later answer)."""

    name = "spy"

    def __init__(self, uses_handle_load: bool = False) -> None:
        self.uses_handle_load = uses_handle_load
        self.calls: list = []

    def command(self, m) -> Stimulation:
        self.calls.append(m)
        pw = 100.0 + 50.0 * m.joint_angle_rad[1] + 10.0 * m.joint_rate_rad_s[2] + len(self.calls) \
            + 0.01 * m.handle.force_y_n
        return Stimulation(np.full(5, pw), np.full(5, 30.0))


def _clock(stamp_ns: int, sim_time: bool) -> int:
    """The node clock [ns] when a message stamped stamp_ns arrives on time."""
    return stamp_ns if sim_time else WALL0 + stamp_ns


def joints_msg(stamp_ns: int = T1, names=JOINTS, pos=POS, vel=VEL, eff=(), sec: int | None = None,
               nanosec: int | None = None) -> c.JointState:
    msg = c.JointState()
    msg.header.stamp = c.ns_to_time(stamp_ns) if sec is None else Time(sec=sec, nanosec=nanosec)
    msg.name, msg.position, msg.velocity, msg.effort = list(names), list(pos), list(vel), list(eff)
    return msg


BAD = 5 * S + 7 * MS    # the stamp of a bad message: between the valid ticks (answered if it leaked)
NAN, INF = math.nan, math.inf
MALFORMED_JOINTS = [
    ("nan_position", dict(pos=(0.1, NAN, -1.3)), "nan_or_inf"),
    ("nan_velocity", dict(vel=(NAN, 0.5, 0.2)), "nan_or_inf"),
    ("plus_inf", dict(pos=(INF, 1.2, -1.3)), "nan_or_inf"),
    ("minus_inf", dict(vel=(0.0, -INF, 0.2)), "nan_or_inf"),
    ("nan_effort", dict(eff=(1.0, NAN, 2.0)), "nan_or_inf"),
    ("names_reordered", dict(names=("knee", "ankle", "hip")), "names"),
    ("unknown_name", dict(names=("ankle", "knee", "elbow")), "names"),
    ("missing_name", dict(names=("ankle", "knee")), "names"),
    ("duplicated_name", dict(names=("ankle", "knee", "knee")), "names"),
    ("position_too_short", dict(pos=(0.1, 1.2)), "lengths"),
    ("velocity_too_long", dict(vel=(0.0, 0.5, 0.2, 0.3)), "lengths"),
    ("velocity_empty", dict(vel=()), "lengths"),
    ("effort_wrong_length", dict(eff=(1.0, 2.0)), "lengths"),
    ("angle_beyond_pi", dict(pos=(0.1, 1.2, -3.2)), "range"),
    ("angle_in_degrees", dict(pos=(5.7, 68.8, -74.5)), "range"),
    ("rate_too_high", dict(vel=(0.0, 150.0, 0.2)), "range"),
    ("effort_too_large", dict(eff=(0.0, 1e5, 0.0)), "range"),
    ("nanosec_1e9", dict(sec=5, nanosec=1_000_000_000), "stamp"),
    ("negative_sec", dict(sec=-1, nanosec=0), "stamp"),
    ("far_future_stamp", dict(stamp_ns=BAD + 1_000 * S), "stamp_ahead"),
    ("far_past_stamp", dict(stamp_ns=BAD - 3 * S), "stamp_far"),
]


def _controller(sim_time: bool, uses_handle_load: bool = False) -> tuple[ControllerCore, Spy]:
    spy = Spy(uses_handle_load)
    return ControllerCore(spy, InputPolicy(sim_time=sim_time), start_steady_ns=0), spy


def _feed(core: ControllerCore, msg, clock_ns: int, steady_ns: int = 0):
    return core.on_joints_input(c.decoded(c.joint_state_from_msg, msg), clock_ns, steady_ns)


@pytest.mark.parametrize("sim_time", [True, False], ids=["lockstep", "realtime"])
@pytest.mark.parametrize("kwargs, reason", [(k, r) for _, k, r in MALFORMED_JOINTS],
                         ids=[n for n, _, _ in MALFORMED_JOINTS])
def test_malformed_joint_states_are_rejected_counted_and_leave_the_strategy_alone(kwargs, reason, sim_time):
    assert len(MALFORMED_JOINTS) >= 14
    core, spy = _controller(sim_time)
    ref, ref_spy = _controller(sim_time)
    assert _feed(core, joints_msg(T1), _clock(T1, sim_time)) == _feed(ref, joints_msg(T1), _clock(T1, sim_time))
    bad = {"stamp_ns": BAD, **kwargs}
    assert _feed(core, joints_msg(**bad), _clock(BAD, sim_time)) is None
    assert core.joints_in.rejected == {r: int(r == reason) for r in REASONS}
    assert core.joints_in.last_rejection.startswith(f"{reason}: ")
    assert len(spy.calls) == 1 and core.answered == 1
    cmd, expected = (_feed(k, joints_msg(T2), _clock(T2, sim_time)) for k in (core, ref))
    assert cmd is not None and cmd == expected and cmd.stamp_ns == T2
    assert [m.t_s for m in spy.calls] == [m.t_s for m in ref_spy.calls]


@pytest.mark.parametrize("sim_time", [True, False], ids=["lockstep", "realtime"])
def test_a_far_future_stamp_does_not_silence_the_controller(sim_time):
    core, spy = _controller(sim_time)
    assert _feed(core, joints_msg(T1), _clock(T1, sim_time)) is not None
    far = T1 + 10_000 * S
    assert _feed(core, joints_msg(far), _clock(T1 + 10 * MS, sim_time)) is None
    for k in range(1, 4):                                     # the next normal ticks are answered
        t = T1 + k * 20 * MS
        cmd = _feed(core, joints_msg(t), _clock(t, sim_time))
        assert cmd is not None and cmd.stamp_ns == t
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.ignored == 0 and len(spy.calls) == 4


def test_stamp_skew_limits_in_lockstep_and_realtime():
    core, _ = _controller(True)
    assert _feed(core, joints_msg(T1 - S), T1) is not None              # exactly max skew behind
    assert _feed(core, joints_msg(T1 - S - 40 * MS), T1) is None        # beyond it
    assert core.joints_in.rejected["stamp_far"] == 1
    assert _feed(core, joints_msg(T1 + 50 * MS), T1) is None            # ahead, within max_stamp_ahead_s: held
    assert _feed(core, joints_msg(T1 + 90 * MS), T1) is None            # beyond it: refused
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.joints_in.held == 1
    rt, _ = _controller(False)
    assert _feed(rt, joints_msg(T1), 123 * S) is not None               # the first stamp sets the offset
    # the start handshake: tick T1 again 0.5 s later (accepted: re-learns the offset), then T2
    assert _feed(rt, joints_msg(T1), 123 * S + 500 * MS) is not None
    assert _feed(rt, joints_msg(T2), 123 * S + 520 * MS) is not None
    assert _feed(rt, joints_msg(T2 + 1_500 * MS), 123 * S + 540 * MS) is None   # 1.5 s ahead
    assert "ahead of" in rt.joints_in.last_rejection and "smallest accepted offset" in rt.joints_in.last_rejection


def test_a_repeated_stamp_gets_the_cached_answer_only_when_valid():
    core, spy = _controller(True)
    cmd = _feed(core, joints_msg(T1), T1)
    assert _feed(core, joints_msg(T1, pos=(NAN, 1.2, -1.3)), T1) is None
    assert _feed(core, joints_msg(T1), T1) is cmd and len(spy.calls) == 1 and core.repeated == 1


def test_diagnostics_warn_on_recent_rejections_and_error_on_sensor_timeout():
    core, _ = _controller(True)
    level, message, values = core.status(100 * MS)
    assert level == 0 and values["joint_states_rejected"] == 0 and values["joint_states_last_rejection"] == "-"
    _feed(core, joints_msg(T1), T1, steady_ns=200 * MS)
    _feed(core, joints_msg(T1, pos=(0.1, 1.2, 9.0)), T1, steady_ns=300 * MS)
    level, message, values = core.status(400 * MS)
    assert level == 1 and "1 joint_states rejected, last range: joint_states.position[hip]" in message
    assert values["joint_states_rejected"] == 1 and values["joint_states_rejected_range"] == 1
    level, message, _ = core.status(200 * MS + 600 * MS)               # 0.6 s without valid input
    assert level == 2 and message.startswith("no valid joint_states for 0.6 s")
    _feed(core, joints_msg(T2), T2, steady_ns=900 * MS)               # valid input returns
    assert core.status(1_000 * MS)[0] == 1                            # the rejection is still recent
    assert core.status(5_400 * MS)[0] == 2                            # silent again
    fresh, _ = _controller(True)
    assert fresh.status(600 * MS)[1].startswith("no valid joint_states for 0.6 s (none yet)")


def test_decoded_returns_the_reason_and_the_message_instead_of_raising():
    err = c.decoded(c.joint_state_from_msg, joints_msg(pos=(0.1, 1.2, 9.0)))
    assert isinstance(err, InputError) and err.reason == "range" and "joint_states.position[hip]" in str(err)
    other = c.decoded(lambda m: float("x"), None)                   # any other ValueError
    assert isinstance(other, InputError) and other.reason == "invalid"
    assert c.decoded(c.joint_state_from_msg, joints_msg(T1)).stamp_ns == T1
    with pytest.raises(ValueError, match="reason must be one of"):
        InputError("x", "bad_reason")
    with pytest.raises(ValueError, match="max_stamp_skew_s must be > 0"):
        InputPolicy(max_stamp_skew_s=0.0)


def _wrench(stamp_ns: int, fy: float = 100.0, tz: float = 0.0) -> c.WrenchStamped:
    msg = c.shoulder_load_msg(ShoulderLoad(1.0, 50.0, 2.0), stamp_ns)
    msg.wrench.force.y, msg.wrench.torque.z = fy, tz
    return msg


@pytest.mark.parametrize("msg, reason", [
    (_wrench(T1, fy=NAN), "nan_or_inf"),
    (_wrench(T1, fy=-INF), "nan_or_inf"),
    (_wrench(T1, fy=2e4), "range"),
    (_wrench(T1 + 100 * S), "stamp_ahead"),
], ids=["nan", "minus_inf", "force_range", "far_stamp"])
def test_malformed_handle_wrench_is_rejected_before_the_pairing(msg, reason):
    core, spy = _controller(True, uses_handle_load=True)
    assert _feed(core, joints_msg(T1), T1) is None                   # waits for the load
    assert core.on_load_input(c.decoded(c.shoulder_load_from_msg, msg), T1, 0) is None
    assert core.load_in.rejected[reason] == 1 and spy.calls == []
    cmd = core.on_load_input(c.decoded(c.shoulder_load_from_msg, _wrench(T1)), T1, 0)
    assert cmd is not None and spy.calls[0].handle.force_y_n == 100.0


def test_unused_handle_wrench_silence_is_no_error_but_its_rejections_are_reported():
    core, _ = _controller(True)                                      # pdmr-like: no handle load
    _feed(core, joints_msg(T1), T1, steady_ns=1_000 * MS)
    assert core.status(1_100 * MS)[0] == 0
    core.on_load_input(c.decoded(c.shoulder_load_from_msg, _wrench(T1, fy=NAN)), T1, 1_100 * MS)
    level, _, values = core.status(1_200 * MS)
    assert level == 1 and values["handle_wrench_rejected_nan_or_inf"] == 1


def _shoulder(stamp_ns: int = T1, **fields) -> c.Odometry:
    msg = c.shoulder_state_msg(ShoulderState(0.3, 1.1, 0.4), stamp_ns)
    for path, value in fields.items():
        obj = msg
        *parents, leaf = path.split(".")
        for p in parents:
            obj = getattr(obj, p)
        setattr(obj, leaf, value)
    return msg


MALFORMED_SHOULDER = [
    ("nan_x", dict(**{"pose.pose.position.x": NAN}), "nan_or_inf"),
    ("inf_rate", dict(**{"twist.twist.angular.z": INF}), "nan_or_inf"),
    ("y_in_mm", dict(**{"pose.pose.position.y": 1100.0}), "range"),
    ("speed", dict(**{"twist.twist.linear.x": 50.0}), "range"),
    ("tilted", dict(**{"pose.pose.orientation.x": 0.3}), "orientation"),
    ("not_unit", dict(**{"pose.pose.orientation.w": 2.0}), "orientation"),
    ("nanosec", dict(**{"header.stamp.nanosec": 1_000_000_000}), "stamp"),
    ("far_future", dict(**{"header.stamp.sec": 5 + 1_000}), "stamp_ahead"),
]


@pytest.mark.parametrize("sim_time", [True, False], ids=["lockstep", "realtime"])
@pytest.mark.parametrize("fields, reason", [(f, r) for _, f, r in MALFORMED_SHOULDER],
                         ids=[n for n, _, _ in MALFORMED_SHOULDER])
def test_malformed_shoulder_state_is_rejected_and_never_answered(fields, reason, sim_time):
    cores = [ArmCore(ArmModel(ArmParams(), MinJerkReference()), InputPolicy(sim_time=sim_time)) for _ in range(2)]

    def feed(core, msg, stamp):
        return core.on_shoulder_input(c.decoded(c.shoulder_state_from_msg, msg), _clock(stamp, sim_time), 0)

    first = [feed(k, _shoulder(T1), T1) for k in cores]
    assert first[0] is not None and first[0] == first[1]
    assert feed(cores[0], _shoulder(T1 + 10 * MS, **fields), T1 + 10 * MS) is None
    assert cores[0].shoulder_in.rejected == {r: int(r == reason) for r in REASONS} and cores[0].answered == 1
    after = [feed(k, _shoulder(T2), T2) for k in cores]
    assert after[0] is not None and after[0] == after[1]
    level, _, values = cores[0].status(0)
    assert level == 1 and values["shoulder_state_rejected"] == 1


# --------------------------------------------------------------------------------- fuzzing

_NAMES = st.sampled_from(JOINTS + ("elbow", "", "Knee", "hip "))
_FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-4.0, 4.0),
                    st.sampled_from([1e308, -1e308, 5e-324, 101.0, -3.1416, 2000.5]))
_LISTS = st.lists(_FLOATS, max_size=5)
CLOCK = 5 * S


def _fate(names, pos, vel, eff, sec, nanosec) -> str:
    """An independent statement of what a lockstep controller at node clock CLOCK does with a
    joint_states: "answered" (well formed, stamped within max_stamp_skew_s 1 s behind the clock up
    to the clock), "held" (stamped ahead by at most max_stamp_ahead_s 0.05 s: answered once
    /clock reaches it, neither answered nor rejected now) or "rejected"."""
    finite = all(math.isfinite(x) for x in (*pos, *vel, *eff))
    ok = (list(names) == list(JOINTS) and len(pos) == 3 and len(vel) == 3 and len(eff) in (0, 3)
          and finite and all(abs(x) <= math.pi for x in pos) and all(abs(x) <= 100.0 for x in vel)
          and all(abs(x) <= 2000.0 for x in eff) and sec >= 0 and nanosec < 10**9)
    ahead = sec * S + nanosec - CLOCK
    if ok and -S <= ahead <= 0:
        return "answered"
    return "held" if ok and 0 < ahead <= 50 * MS else "rejected"


@settings(max_examples=400, deadline=None)
@given(names=st.one_of(st.just(JOINTS), st.lists(_NAMES, max_size=5)),
       pos=st.one_of(_LISTS, st.lists(st.floats(-3.2, 3.2), min_size=3, max_size=3)),
       vel=st.one_of(_LISTS, st.lists(st.floats(-120.0, 120.0), min_size=3, max_size=3)),
       eff=st.one_of(st.just([]), _LISTS),
       sec=st.one_of(st.integers(3, 7), st.integers(-2**31, 2**31 - 1)),
       nanosec=st.one_of(st.integers(0, 10**9 - 1), st.integers(0, 2**32 - 1)))
def test_fuzzed_joint_states_never_raise_and_only_valid_ones_are_answered(names, pos, vel, eff, sec, nanosec):
    core, spy = _controller(True)
    msg = joints_msg(names=names, pos=pos, vel=vel, eff=eff, sec=sec, nanosec=nanosec)
    cmd = _feed(core, msg, CLOCK)
    fate = _fate(names, pos, vel, eff, sec, nanosec)
    assert (cmd is not None) == (fate == "answered") == (len(spy.calls) == 1)
    assert sum(core.joints_in.rejected.values()) == (1 if fate == "rejected" else 0)
    assert core.joints_in.held == (1 if fate == "held" else 0)


# ------------------------------------------------------------------------------- ROS level

class _Probe:
    """Test-side rclpy node: publishes one input topic of a node process, records its answers
    (by stamp) and its /diagnostics."""

    def __init__(self, ctx, proc, in_topic: str, in_type, out_topic: str, out_type, diag_prefix: str,
                 key: bytes) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from fes_msgs_py.qos import qos_for

        self.proc = proc
        self.node = rclpy.create_node(f"probe_{diag_prefix}", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self._pub = self.node.create_publisher(in_type, in_topic, qos_for(in_topic))
        self._signer = auth.Signer(key, in_topic)        # signed as the plant signs it (input_trust signed)
        self.out_topic = out_topic
        self.answers: list[int] = []
        self.diags: list = []
        self._sub = self.node.create_subscription(out_type, out_topic,
                                                  lambda m: self.answers.append(c.time_to_ns(m.header.stamp)),
                                                  qos_for(out_topic))
        self.node.create_subscription(c.DiagnosticArray, "/diagnostics", self._on_diag, qos_for("/diagnostics"))
        self.prefix = diag_prefix

    def _on_diag(self, msg) -> None:
        self.diags.extend(d for d in c.diagnostics_from_msg(msg) if d.name.startswith(self.prefix))

    def spin_until(self, pred, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not pred():
            assert self.proc.running(), f"{self.prefix} died:\n{self.proc.output()[-3000:]}"
            self.ex.spin_once(timeout_sec=0.02)
        return pred()

    def publish(self, msg) -> None:
        """msg signed with the run's key (wall clock: realtime), then published."""
        self._pub.publish(signed.sign(self._signer, msg, time.time_ns()))

    def up(self) -> bool:
        """Both directions matched (DDS-matched counts, not the graph cache) and /diagnostics heard."""
        return self._pub.get_subscription_count() > 0 and self._sub.get_publisher_count() > 0 and bool(self.diags)


def _run_inputs(probe: _Probe, valid_msg, cases, topic: str, t0: float) -> None:
    """A valid message (realtime: it anchors the stamp offset), every malformed case, five valid
    ones; then: still alive, every valid one answered and nothing else, /diagnostics WARN with
    the counts sent per reason."""

    def now_stamp() -> int:
        """Plant-like stamps: 100 s + wall time since t0, on a 20 ms tick."""
        return (100 * S + round((time.monotonic() - t0) * 1e9)) // (20 * MS) * (20 * MS)

    # the first valid one again (a new stamp) every 2 s until one is answered: a match seen from
    # one side may not be complete on the other yet (CI: the first one went unanswered for 5 s)
    firsts: list[int] = []
    for _ in range(5):
        firsts.append(now_stamp())
        probe.publish(valid_msg(firsts[-1]))
        if probe.spin_until(lambda: bool(set(firsts) & set(probe.answers)), 2.0):
            break
    assert set(firsts) & set(probe.answers), probe.proc.output()[-3000:]
    sent: dict[str, int] = {}
    for k, (make, reason) in enumerate(cases):
        probe.publish(make(now_stamp() + 1 + k))            # + k ns: never a valid tick's stamp
        sent[reason] = sent.get(reason, 0) + 1
        probe.spin_until(lambda: False, 0.03)
    valid = []
    for _ in range(5):
        probe.spin_until(lambda: False, 0.04)
        valid.append(now_stamp())
        probe.publish(valid_msg(valid[-1]))
    # readiness waits: they end as soon as the answers are in (the bound only ends a failure)
    assert probe.spin_until(lambda: set(valid) <= set(probe.answers), 60.0), \
        (probe.diags[-1] if probe.diags else "no diagnostics", probe.proc.output()[-3000:])
    assert probe.spin_until(lambda: probe.diags and probe.diags[-1].values.get(f"{topic}_rejected") == str(len(cases)),
                            60.0), probe.diags[-1] if probe.diags else "no diagnostics"
    d = probe.diags[-1]
    assert d.level == 1 and f"{len(cases)} {topic} rejected" in d.message, d
    assert {r: int(d.values[f"{topic}_rejected_{r}"]) for r in REASONS} == {r: sent.get(r, 0) for r in REASONS}
    n_first = len(probe.answers) - len(valid)                 # nothing answered a bad message
    assert probe.answers[n_first:] == valid and set(probe.answers[:n_first]) <= set(firsts), probe.answers
    assert probe.proc.running()


def _bad_joints(kwargs: dict, reason: str):
    """A malformed joint_states at stamp s (stamp_ahead: 1000 s ahead; stamp_far: 3 s behind)."""
    def make(s: int):
        shift = {"stamp_ahead": 1_000 * S, "stamp_far": -3 * S}.get(reason, 0)
        return joints_msg(**{**kwargs, "stamp_ns": s + shift})
    return make


def _bad_shoulder(fields: dict):
    return lambda s: _shoulder(s, **fields)


def test_controller_and_arm_model_processes_survive_malformed_input(ros_domain, rclpy_context, tmp_path):
    """Real fes-controller-node (pdmr, realtime, 50 Hz) and fes-arm-model-node processes fed
    every malformed joint_states / shoulder_state case (started together: one startup time)."""
    from fes_launch.processes import script_argv
    from fes_msgs_py import topics as T
    from fes_msgs_py.auth import load_key, new_key_file
    from fes_graph.realtime import PRIORITIES

    common = ["-p", "use_sim_time:=false", "-p", "diagnostics_period_s:=0.2",
              "-p", "sensor_timeout_s:=30.0"]                     # the level shows rejections, not silence
    key = new_key_file(tmp_path / "k")
    common += ["-p", f"auth_key_file:={key}"]
    # scheduled as fes-launch schedules them (SCHED_FIFO where allowed, else a warning and the
    # default): at SCHED_OTHER beside two busy loops and the other workers' FIFO graphs, a node
    # was starved for more than its 1-s stamp window, and refused the valid inputs as stale
    ctl = ros_domain.start(script_argv("fes-controller-node", "fes_controller_node.node", "--ros-args",
                                       "-p", "strategy:=pdmr", "-p", "rate_hz:=50", *common,
                                       "-p", f"rt_priority:={PRIORITIES['controller']}"), name="controller")
    arm = ros_domain.start(script_argv("fes-arm-model-node", "arm_model_node.node", "--ros-args", *common,
                                       "-p", f"rt_priority:={PRIORITIES['arm']}"), name="arm_model")
    t0 = time.monotonic()
    probes = [_Probe(rclpy_context, ctl, T.JOINT_STATES, c.JointState, T.STIM_COMMAND, c.JointState, "controller",
                     load_key(key)),
              _Probe(rclpy_context, arm, T.SHOULDER_STATE, c.Odometry, T.HANDLE_WRENCH, c.WrenchStamped, "arm_model",
                     load_key(key))]
    try:
        for p in probes:
            # start-up: waited while the process lives (spin_until fails at once if it dies); a
            # loaded 2-core machine took up to 34 s, and 15 s failed there (issue 24)
            assert p.spin_until(p.up, 180.0), f"{p.prefix} not up:\n{p.proc.output()[-3000:]}"
        _run_inputs(probes[0], lambda s: joints_msg(s), [(_bad_joints({"stamp_ns": BAD, **k}, r), r)
                                                        for _, k, r in MALFORMED_JOINTS], "joint_states", t0)
        _run_inputs(probes[1], lambda s: _shoulder(s), [(_bad_shoulder(f), r) for _, f, r in MALFORMED_SHOULDER],
                    "shoulder_state", t0)
        sys.stderr.write(f"\nnode input test: {time.monotonic() - t0:.1f} s after the start\n")
    finally:
        for p in probes:
            p.node.destroy_node()
        ros_domain.stop_all()


def test_plant_node_counts_and_ignores_malformed_handle_wrench_over_dds(rclpy_context, tmp_path):
    """A plant node (in this process, over DDS) fed NaN, -inf and out-of-range handle_wrench:
    each is counted under handle_wrench and never becomes a load; a valid one is taken (the
    plant's /diagnostics level is WARN with the count)."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from fes_msgs_py import topics as T
    from fes_msgs_py.auth import new_key_file
    from fes_msgs_py.qos import qos_for
    from fes_plant_node.node import PlantNode

    key_file = new_key_file(tmp_path / "k")
    plant = PlantNode(context=rclpy_context, parameter_overrides=[
        Parameter("auth_key_file", value=str(key_file)),
        Parameter("min_joint_states_subscribers", value=0),           # tick 0 out at once, then it
        Parameter("min_shoulder_state_subscribers", value=0)])        # waits: inputs of tick 0 only
    sender = Node("stranger", context=rclpy_context)
    pub = sender.create_publisher(c.WrenchStamped, T.HANDLE_WRENCH, qos_for(T.HANDLE_WRENCH))
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in (plant, sender):
        ex.add_node(n)

    def spin_until(cond, timeout_s):
        end = time.monotonic() + timeout_s
        while not cond() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        return cond()

    try:
        assert spin_until(lambda: pub.get_subscription_count() >= 1 and plant._plant_started, 10.0)
        bad = [_wrench(0, fy=NAN), _wrench(0, fy=-INF), _wrench(0, fy=2e4), _wrench(0, tz=NAN)]
        for msg in bad:
            pub.publish(msg)
        assert spin_until(lambda: plant.loop.inputs_rejected.get(T.HANDLE_WRENCH, 0) == len(bad), 5.0), \
            plant.loop.inputs_rejected
        assert plant.loop._load == {}                                  # none became a load
        level, message, values = plant._status()
        assert level == c.DIAG_WARN and values["inputs_rejected"] == len(bad), message
        assert "handle_wrench" in values["last_input_rejection"]
        signer = auth.Signer(auth.load_key(key_file), T.HANDLE_WRENCH)      # the arm model's signature
        pub.publish(signed.sign(signer, _wrench(0), plant._signing_clock_ns()))   # valid: decoded, not counted
        spin_until(lambda: False, 0.3)
        assert plant.loop.inputs_rejected[T.HANDLE_WRENCH] == len(bad)
        pub.publish(_wrench(0))                                        # valid but unsigned: refused, counted
        assert spin_until(lambda: plant.loop.inputs_rejected[T.HANDLE_WRENCH] == len(bad) + 1, 5.0)
        assert "unsigned" in plant.loop.last_input_rejection
    finally:
        ex.shutdown()
        sender.destroy_node()
        plant.destroy_node()


def test_a_late_first_sample_does_not_lock_the_ahead_check_closed():
    """Realtime: the first accepted stamp came 140 ms late (as the IMU estimator's first sample on
    CI), every later one at once. They were refused as stamp_ahead for good (2467 of 2473); now
    RELEARN_AHEAD_RUN agreeing refusals in a row re-learn the reference and the rest are accepted.
    A lone stamp 0.9 s ahead is still refused and moves nothing."""
    from fes_msgs_py.inputs import RELEARN_AHEAD_RUN, StampCheck
    ms = 1_000_000
    check = StampCheck(max_skew_s=0.5, sim_time=False, max_ahead_s=0.05)
    wall = 1_797_892_824_000 * ms
    check.accepted(wall - 140 * ms, wall)                              # the late first one
    refused = []
    for k in range(1, 60):                                             # prompt ones, 10 ms apart, 1 ms latency
        now = wall + k * 10 * ms
        if check.ahead_problem(now - ms, now) is None:
            check.accepted(now - ms, now)
        else:
            check.refused_ahead(now - ms, now)
            refused.append(k)
    assert refused == list(range(1, RELEARN_AHEAD_RUN + 1))
    now = wall + 700 * ms
    assert check.ahead_problem(now + 900 * ms, now) is not None        # a spoofed one: refused
    check.refused_ahead(now + 900 * ms, now)
    check.accepted(now + 9 * ms, now + 10 * ms)                        # the sender's next: the run is broken
    assert check.ahead_problem(now + 20 * ms, now + 21 * ms) is None
    assert check.ahead_problem(now + 930 * ms, now + 30 * ms) is not None


def _tagged_input(node: str):
    """(guard, answered(), feed(stamp_ns, sent_ns or None unsigned, clock_ns, steady_ns)) of a
    realtime controller's joint_states or arm model's shoulder_state, decoded as its node does."""
    from fes_msgs_py import topics as T
    if node == "controller":
        core, _ = _controller(sim_time=False)
        topic, decode = T.JOINT_STATES, c.joint_state_from_msg
        make = lambda stamp: c.joint_state_msg([0.1, 1.2, -1.3], [0.0, 0.5, 0.2], stamp)    # noqa: E731
        on, guard, answered = core.on_joints_input, core.joints_in, lambda: core.answered
    else:
        arm = ArmCore(ArmModel(ArmParams(), MinJerkReference()), InputPolicy(sim_time=False))
        topic, decode, make = T.SHOULDER_STATE, c.with_tag_times(c.shoulder_state_from_msg), _shoulder
        on, guard, answered = arm.on_shoulder_input, arm.shoulder_in, lambda: arm.answered
    signer = auth.Signer(b"k" * 32, topic)

    def feed(stamp_ns: int, sent_ns: int | None, clock_ns: int, steady_ns: int) -> None:
        msg = make(stamp_ns)
        on(c.decoded(decode, msg if sent_ns is None else signed.sign(signer, msg, sent_ns)), clock_ns, steady_ns)
    return guard, answered, feed


@pytest.mark.parametrize("node", ["controller", "arm_model"])
def test_a_late_first_sample_refuses_no_signed_input_after_it(node):
    """Realtime, the node starved when it read its first input (accepted 140 ms after its stamp,
    then every one at once): judged against the wall clock less that 140 ms, each prompt one was
    "ahead" and RELEARN_AHEAD_RUN of them refused (the controller on CI beside two busy loops: 10,
    no command for 0.2 s).  Signed, each is judged in its sender's clock (its tag's sent time less
    the smallest lag from stamping to signing): none is refused, and the first prompt one
    re-learns the wall-clock reference for an unsigned sender on the same time base.  A signed
    stamp 0.9 s ahead of its own sent time is still refused (one whose stamps and sent times lie
    on different time bases: test_controller_and_arm_model_processes_survive_malformed_input)."""
    ms = 1_000_000
    guard, answered, feed = _tagged_input(node)
    wall = 1_797_892_824_000 * ms
    feed(wall - 140 * ms, wall - 139 * ms, wall, 0)                    # the late first one
    for k in range(1, 60):                                             # prompt ones, 10 ms apart, 1 ms latency
        now = wall + k * 10 * ms
        feed(now - ms, now - ms + 200_000, now, k)
    assert guard.rejected["stamp_ahead"] == 0 and answered() == 60
    now = wall + 700 * ms
    feed(now - ms, None, now, 70)                                      # an unsigned one, prompt: accepted
    assert guard.rejected["stamp_ahead"] == 0 and answered() == 61
    feed(now + 900 * ms, now + 9 * ms, now + 10 * ms, 71)              # ahead of its own sent time
    assert "(its tag's sent time - smallest accepted lag;" in guard.last_rejection
    feed(now + 950 * ms, None, now + 20 * ms, 72)                      # ahead of the wall-clock reference
    assert guard.rejected["stamp_ahead"] == 2 and answered() == 61
