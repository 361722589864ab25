"""fes_msgs_py.convert: round trips, exact time, validation errors."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from fes_msgs_py import convert as c
from fes_msgs_py import topics as T
from fes_msgs_py import qos
from fes_msgs_py.channels import CHANNELS
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_msgs_py.stimulation import StimulationCommand, zero_command
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.safety import limit_problems

fin = dict(allow_nan=False, allow_infinity=False)
stamps = st.integers(min_value=0, max_value=(2**31 - 1) * 10**9 + 999_999_999)


# ---------------------------------------------------------------------------------- time

@given(stamps)
def test_ns_time_roundtrip_exact(t_ns):
    msg = c.ns_to_time(t_ns)
    assert 0 <= msg.nanosec < 10**9
    assert c.time_to_ns(msg) == t_ns


@given(st.integers(min_value=0, max_value=10_000_000))
def test_tick_times_do_not_drift(k):
    # 100 Hz ticks computed as k * 0.01 s land exactly on k * 10 ms
    assert c.seconds_to_ns(k * 0.01) == k * 10_000_000
    assert c.time_to_ns(c.seconds_to_time(k * 0.001)) == k * 1_000_000


def test_seconds_to_ns_is_round():
    assert c.seconds_to_ns(0.1 + 0.2) == 300_000_000  # 0.30000000000000004 s
    assert c.seconds_to_ns(1.9999999996) == 2_000_000_000
    assert c.clock_from_msg(c.clock_msg(123_456_789_012)) == 123_456_789_012


@pytest.mark.parametrize("bad", [-1e-9 * 10, math.nan, math.inf, -5.0])
def test_seconds_to_ns_rejects(bad):
    with pytest.raises(ValueError, match="t_s"):
        c.seconds_to_ns(bad)


def test_time_rejects_negative_and_bad_nanosec():
    with pytest.raises(ValueError, match="t_ns"):
        c.ns_to_time(-1)
    t = c.ns_to_time(5)
    t.sec = -1
    with pytest.raises(ValueError, match="stamp.sec"):
        c.time_to_ns(t)
    with pytest.raises(ValueError, match="t_ns"):
        c.ns_to_time(2**31 * 10**9)


# ------------------------------------------------------------------------------- joints

angles = st.floats(-math.pi, math.pi, **fin)
rates = st.floats(-100.0, 100.0, **fin)


@given(st.lists(angles, min_size=3, max_size=3), st.lists(rates, min_size=3, max_size=3), stamps)
def test_joint_state_roundtrip(a, r, t):
    msg = c.joint_state_msg(a, r, t)
    assert list(msg.name) == list(JOINTS)
    s = c.joint_state_from_msg(msg)
    assert s.stamp_ns == t and s.moments_nm is None
    np.testing.assert_array_equal(s.angles_rad, a)
    np.testing.assert_array_equal(s.rates_rad_s, r)


def test_joint_state_validation():
    good = c.joint_state_msg([0.0, 1.5, -1.5], [0.0, 0.0, 0.0], 0)
    bad = c.joint_state_msg([0.0, 1.5, -1.5], [0.0, 0.0, 0.0], 0)
    bad.name = ["knee", "ankle", "hip"]
    with pytest.raises(ValueError, match=r"joint_states.name .*'knee', 'ankle'"):
        c.joint_state_from_msg(bad)
    bad = c.joint_state_msg([0.0, 1.5, -1.5], [0.0, 0.0, 0.0], 0)
    bad.position = [0.0, 90.0, -1.0]  # degrees by mistake
    with pytest.raises(ValueError, match=r"joint_states.position\[knee\].*90"):
        c.joint_state_from_msg(bad)
    bad.position = [0.0, 1.0]
    with pytest.raises(ValueError, match="joint_states.position must have 3 values"):
        c.joint_state_from_msg(bad)
    bad = c.joint_state_msg([0.0, 1.5, -1.5], [0.0, 0.0, 0.0], 0)
    bad.velocity = [0.0, math.nan, 0.0]
    with pytest.raises(ValueError, match=r"velocity\[knee\] must be finite, got nan"):
        c.joint_state_from_msg(bad)
    with pytest.raises(ValueError, match=r"angles_rad\[hip\]"):
        c.joint_state_msg([0.0, 0.0, math.inf], [0.0] * 3, 0)
    assert c.joint_state_from_msg(good).angles_rad[1] == 1.5


# ----------------------------------------------------------------------------- shoulder

@given(st.floats(-3, 3, **fin), st.floats(-3, 3, **fin), st.floats(-math.pi, math.pi, **fin),
       st.floats(-20, 20, **fin), st.floats(-20, 20, **fin), st.floats(-100, 100, **fin), stamps)
def test_shoulder_state_roundtrip(x, y, th, xd, yd, thd, t):
    s = ShoulderState(x, y, th, xd, yd, thd)
    back, t2 = c.shoulder_state_from_msg(c.shoulder_state_msg(s, t))
    assert t2 == t
    assert (back.x_m, back.y_m, back.x_dot_m_s, back.y_dot_m_s, back.trunk_dot_rad_s) == (x, y, xd, yd, thd)
    # angle equal modulo 2 pi (pi and -pi are the same orientation)
    d = math.remainder(back.trunk_rad - th, 2 * math.pi)
    assert abs(d) < 1e-12


def test_shoulder_state_sign_mapping():
    # leaning forward (theta3 > 0) is a clockwise (negative z) rotation
    msg = c.shoulder_state_msg(ShoulderState(0.1, 1.3, 0.5, 0.0, 0.0, 0.2), 0)
    q = msg.pose.pose.orientation
    assert q.z < 0 and q.w > 0 and 2 * math.atan2(q.z, q.w) == pytest.approx(-0.5)
    assert msg.twist.twist.angular.z == -0.2
    assert msg.header.frame_id == T.FRAME_ID


def test_shoulder_state_rejects_non_planar():
    msg = c.shoulder_state_msg(ShoulderState(0.1, 1.3, 0.5), 0)
    msg.pose.pose.orientation.x = 0.1
    with pytest.raises(ValueError, match="rotation about z"):
        c.shoulder_state_from_msg(msg)
    msg = c.shoulder_state_msg(ShoulderState(0.1, 1.3, 0.5), 0)
    msg.pose.pose.orientation.w = 0.0
    msg.pose.pose.orientation.z = 0.0
    with pytest.raises(ValueError, match="unit quaternion"):
        c.shoulder_state_from_msg(msg)
    msg = c.shoulder_state_msg(ShoulderState(0.1, 1.3, 0.5), 0)
    msg.pose.pose.position.y = 1300.0  # mm by mistake
    with pytest.raises(ValueError, match=r"position.y .*1300"):
        c.shoulder_state_from_msg(msg)


# ------------------------------------------------------------------------------ wrenches

forces = st.floats(-10000, 10000, **fin)
moments = st.floats(-2000, 2000, **fin)


@given(forces, forces, moments, stamps)
def test_shoulder_load_roundtrip_and_sign(fx, fy, m, t):
    msg = c.shoulder_load_msg(ShoulderLoad(fx, fy, m), t)
    assert msg.wrench.torque.z == -m
    back, t2 = c.shoulder_load_from_msg(msg)
    assert (back.force_x_n, back.force_y_n, back.moment_nm, t2) == (fx, fy, m, t)


@given(forces, st.floats(1.0, 2000, **fin), st.floats(-0.3, 0.3, **fin), stamps)
def test_reaction_roundtrip_cop(fx, fy, cop, t):
    r = c.reaction_from_msg(c.reaction_msg(fx, fy, t, cop_x_m=cop))
    assert (r.force_x_n, r.force_y_n, r.stamp_ns) == (fx, fy, t)
    assert r.cop_x_m == pytest.approx(cop, abs=1e-12)


def test_wrench_validation():
    msg = c.shoulder_load_msg(ShoulderLoad(1.0, 2.0, 3.0), 0)
    msg.wrench.force.z = math.nan
    with pytest.raises(ValueError, match=r"handle_wrench.wrench.force.z must be finite"):
        c.shoulder_load_from_msg(msg)
    with pytest.raises(ValueError, match="not both"):
        c.reaction_msg(1.0, 1.0, 0, torque_z_nm=1.0, cop_x_m=0.1)
    with pytest.raises(ValueError, match="force_y_n"):
        c.reaction_msg(1.0, 1e6, 0)


# --------------------------------------------------------------------------- stimulation

pw = st.floats(0, 500, **fin)
fr = st.one_of(st.just(0.0), st.floats(1, 50, **fin))
cur = st.floats(0, 130, **fin)
five = lambda s: st.lists(s, min_size=5, max_size=5)  # noqa: E731


@given(five(pw), five(fr), five(cur), stamps)
def test_stim_command_roundtrip(p, f, i, t):
    cmd = StimulationCommand.from_arrays(p, f, i, t)
    msg = c.stim_command_msg(cmd)
    assert list(msg.name) == list(CHANNELS)
    assert list(msg.position) == p and list(msg.velocity) == f and list(msg.effort) == i
    assert c.time_to_ns(msg.header.stamp) == t
    assert c.stim_command_from_msg(msg, extra_check=lambda cmd: limit_problems(cmd, DeviceLimits())) == cmd


def test_stim_command_validation_messages():
    msg = c.stim_command_msg(zero_command(7))
    msg.name = ["gluteal", "quadriceps", "hamstrings", "triceps_surae", "biceps"]
    with pytest.raises(ValueError, match=r"unknown channel\(s\) \['biceps'\]"):
        c.stim_command_from_msg(msg)
    msg = c.stim_command_msg(zero_command(7))
    msg.position = [0.0] * 4
    with pytest.raises(ValueError, match="pulse_width_us: length must be 5.*got 4"):
        c.stim_command_from_msg(msg)
    msg = c.stim_command_msg(zero_command(7))
    msg.effort = [0.0, 0.0, 200.0, 0.0, 0.0]
    c.stim_command_from_msg(msg)  # shape fine; limits only when asked
    with pytest.raises(ValueError, match=r"current_ma\[hamstrings\].*200"):
        c.stim_command_from_msg(msg, extra_check=lambda cmd: limit_problems(cmd, DeviceLimits()))
    # check=False never raises and carries the content for the gate
    msg.name = ["x"]
    cmd = c.stim_command_from_msg(msg, check=False)
    assert cmd.channels == ("x",) and cmd.current_ma[2] == 200.0
    with pytest.raises(ValueError, match="current_ma"):
        c.stim_command_msg(StimulationCommand((0.0,) * 5, (0.0,) * 5, (math.nan,) * 5, 0))


# ------------------------------------------------------------------ muscles, figure, diag

def nine(elem):
    return st.lists(elem, min_size=9, max_size=9)


@given(nine(st.floats(0, 1, **fin)), nine(st.floats(0, 1, **fin)), nine(st.floats(0, 1e5, **fin)), stamps)
def test_muscles_roundtrip(a, fit, force, t):
    from fes_msgs_py.channels import MUSCLE_GROUPS
    m = c.muscles_from_msg(c.muscles_msg(a, fit, force, t))
    assert m.names == MUSCLE_GROUPS and len(m.names) == 9 and m.stamp_ns == t
    np.testing.assert_array_equal(m.activation, a)
    np.testing.assert_array_equal(m.fitness, fit)
    np.testing.assert_array_equal(m.force_n, force)


def test_muscles_validation():
    with pytest.raises(ValueError, match=r"activation\[gluteus_maximus\] must be in \[0, 1\]"):
        c.muscles_msg([0, 1.5] + [0] * 7, [1] * 9, [0] * 9, 0)
    with pytest.raises(ValueError, match=r"force_n\[iliopsoas\]"):
        c.muscles_msg([0] * 9, [1] * 9, [-1] + [0] * 8, 0)
    with pytest.raises(ValueError, match=r"activation\[quadriceps\]"):     # names given: channels
        c.muscles_msg([0, 1.5, 0, 0, 0], [1] * 5, [0] * 5, 0, names=CHANNELS)


def test_diagnostics_roundtrip():
    st_ = c.diagnostic_status("x: y", c.DIAG_WARN, "hello", {"a": 1, "b": "two"}, "hw")
    arr = c.diagnostic_array(5, [st_])
    (d,) = c.diagnostics_from_msg(arr)
    assert (d.name, d.level, d.message, d.values, d.hardware_id) == ("x: y", 1, "hello", {"a": "1", "b": "two"}, "hw")
    with pytest.raises(ValueError, match="level"):
        c.diagnostic_status("x", 7, "m")
    assert c.estop_from_msg(c.estop_msg(True)) is True


# ------------------------------------------------------------------------- topics / qos

def test_graph_topics_types_import_and_qos():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    for topic, type_str in T.GRAPH_TOPICS.items():
        cls = T.msg_type(topic)
        assert type_str.endswith("/" + cls.__name__)
        p = qos.qos_for(topic)
        sensor = topic in T.IMU_TOPICS.values()       # IMUs: best effort, as IMU drivers publish
        assert p.reliability == (ReliabilityPolicy.BEST_EFFORT if sensor else ReliabilityPolicy.RELIABLE)
    assert qos.qos_for(T.STIM_COMMAND).depth == 10
    assert qos.qos_for(T.ESTOP).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.qos_for("/run1/stimulation/applied") is qos.TICK_QOS
    assert qos.qos_for("/run1/imu/trunk") is qos.SENSOR_QOS
    assert not any(t.startswith("/") for t in T.GRAPH_TOPICS if t not in (T.CLOCK, T.DIAGNOSTICS))
    with pytest.raises(ValueError, match="not a graph topic"):
        qos.qos_for("chatter")
