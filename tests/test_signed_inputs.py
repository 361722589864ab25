"""Signed sensor inputs (``fes_msgs_py.signed``), physically impossible inputs
(``fes_msgs_py.plausible``) and the publisher check (``fes_graph.trust.PublisherWatch``), without
a graph: every input topic's tag verifies, survives decoding, and fails for a changed value,
stamp or frame, another key, another topic, a replay, an old or a future one."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, strategies as st

from fes_msgs_py import auth, signed
from fes_msgs_py import convert as c
from fes_msgs_py.imu import ImuSample
from fes_msgs_py.plausible import JointRateCheck, Plausibility
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState

KEY = bytes(range(32))
OTHER_KEY = b"\x07" * 32
S = 1_000_000_000
STAMP = 12 * S + 340_000_000
SENT = STAMP + 1_000_000


def _msg(topic: str, x: float = 0.1):
    """A message of topic as its sender builds it (fes_msgs_py.convert)."""
    if topic == signed.JOINT_STATES:
        return c.joint_state_msg((x, 0.2, -0.3), (1.0, -2.0, 0.5), STAMP)
    if topic == signed.SHOULDER_STATE:
        return c.shoulder_state_msg(ShoulderState(0.2, 0.9 + x, 0.3, 0.1, -0.2, 0.4), STAMP)
    if topic == signed.HANDLE_WRENCH:
        return c.shoulder_load_msg(ShoulderLoad(10.0 * x, 200.0, -5.0), STAMP)
    q = (0.0, math.sin(x / 2), 0.0, math.cos(x / 2))
    return c.imu_msg(ImuSample("shank", q, (0.0, x, 0.0), (0.5, 0.0, 9.8)), STAMP)


TOPICS = (signed.JOINT_STATES, signed.SHOULDER_STATE, signed.HANDLE_WRENCH, "imu/shank")
DECODERS = {signed.JOINT_STATES: lambda m: c.joint_state_from_msg(m).angles_rad.tolist(),
            signed.SHOULDER_STATE: lambda m: c.shoulder_state_from_msg(m)[0],
            signed.HANDLE_WRENCH: lambda m: c.shoulder_load_from_msg(m)[0],
            "imu/shank": lambda m: c.imu_from_msg(m, "shank")[0]}


def _verifier(topic: str, key: bytes = KEY) -> auth.Verifier:
    return auth.Verifier(key, topic, max_age_s=0.25, max_future_s=0.5)


def _set(path: str, value):
    """A mutator setting msg.<path> (dotted; 'name[0]' style for list elements) to value."""
    def mutate(msg):
        *head, last = path.split(".")
        obj = msg
        for part in head:
            obj = getattr(obj, part)
        if last.endswith("]"):
            field, idx = last[:-1].split("[")
            seq = list(getattr(obj, field))
            seq[int(idx)] = value
            setattr(obj, field, seq)
        else:
            setattr(obj, last, value)
    return mutate


#: topic -> the fields a stranger could change (each must break the tag).
TAMPER = {
    signed.JOINT_STATES: ["position[0]", "velocity[2]", "name[1]", "header.stamp.nanosec", "header.stamp.sec"],
    signed.SHOULDER_STATE: ["pose.pose.position.x", "pose.pose.orientation.z", "twist.twist.linear.y",
                            "twist.twist.angular.z", "child_frame_id", "header.stamp.nanosec"],
    signed.HANDLE_WRENCH: ["wrench.force.x", "wrench.force.y", "wrench.torque.z", "header.stamp.sec"],
    "imu/shank": ["angular_velocity.y", "linear_acceleration.x", "orientation.w", "header.stamp.nanosec"],
}


@pytest.mark.parametrize("topic", TOPICS)
def test_signed_input_verifies_and_decodes_as_before(topic):
    plain = _msg(topic)
    msg = signed.sign(auth.Signer(KEY, topic), _msg(topic), SENT)
    frame, tag = signed.split_frame(msg.header.frame_id)
    assert frame == plain.header.frame_id and auth.parse_tag(tag) is not None
    assert signed.problem(_verifier(topic), msg, SENT + 10_000_000) is None
    assert DECODERS[topic](msg) == DECODERS[topic](plain)          # the tag changes no decoded value


@pytest.mark.parametrize("topic", TOPICS)
def test_unsigned_wrong_key_other_topic_replayed_stale_future_are_refused(topic):
    v = _verifier(topic)
    assert signed.problem(v, _msg(topic), SENT).startswith("unsigned")
    assert signed.problem(v, signed.sign(auth.Signer(OTHER_KEY, topic), _msg(topic), SENT), SENT).startswith("bad_mac")
    other = next(t for t in TOPICS if t != topic)           # the same content, the tag of another topic's key
    forged = _msg(topic)
    frame = forged.header.frame_id
    tag = auth.Signer(KEY, other).sign(*signed.content(topic, forged, frame), SENT)
    forged.header.frame_id = f"{frame} {tag}".strip()
    assert signed.problem(v, forged, SENT).startswith("bad_mac")
    signer = auth.Signer(KEY, topic)
    good = signed.sign(signer, _msg(topic), SENT)
    assert signed.problem(v, good, SENT) is None
    assert signed.problem(v, good, SENT).startswith("replayed")       # the same message again
    assert signed.problem(v, signed.sign(signer, _msg(topic), SENT - S), SENT).startswith("stale")
    assert signed.problem(v, signed.sign(signer, _msg(topic), SENT + S), SENT).startswith("future")
    assert v.counts.accepted == 1 and sum(v.counts.rejected.values()) == 6
    with pytest.raises(ValueError, match="not a signed input topic"):
        signed.content("stimulation/command", _msg(topic), "")


@pytest.mark.parametrize("topic, field", [(t, f) for t, fs in TAMPER.items() for f in fs])
@given(delta=st.floats(min_value=1e-9, max_value=1e3, allow_nan=False))
def test_any_changed_field_breaks_the_tag(topic, field, delta):
    msg = signed.sign(auth.Signer(KEY, topic), _msg(topic), SENT)
    obj_path = field
    current = _get(msg, obj_path)
    if isinstance(current, str):
        new = current + "x"
    elif isinstance(current, int):
        new = current + 1 + int(delta) % 1000
    else:
        new = current + delta if current + delta != current else current + 1.0
    _set(obj_path, new)(msg)
    assert signed.problem(_verifier(topic), msg, SENT).startswith("bad_mac")


def _get(msg, path: str):
    obj = msg
    for part in path.split("."):
        if part.endswith("]"):
            field, idx = part[:-1].split("[")
            obj = list(getattr(obj, field))[int(idx)]
        else:
            obj = getattr(obj, part)
    return obj


@given(frame=st.text(alphabet=st.characters(codec="ascii", exclude_characters="\x00"), max_size=30))
def test_split_frame_gives_the_frame_back(frame):
    signer = auth.Signer(KEY, signed.HANDLE_WRENCH)
    msg = c.shoulder_load_msg(ShoulderLoad(1.0, 2.0, 3.0), STAMP)
    msg.header.frame_id = frame
    if "fes-auth1 " in frame:
        return                              # a frame holding the tag prefix is not a frame
    assert signed.split_frame(frame) == (frame, "")
    signed.sign(signer, msg, SENT)
    got, tag = signed.split_frame(msg.header.frame_id)
    assert got == frame and tag.startswith("fes-auth1 seq=")
    assert signed.problem(_verifier(signed.HANDLE_WRENCH), msg, SENT) is None


def test_unreadable_content_is_counted_as_malformed():
    v = _verifier(signed.JOINT_STATES)

    class Broken:
        class header:                       # noqa: N801 - a message-like object
            frame_id = "fes-auth1 seq=1 sent=0 mac=" + "0" * 64
            stamp = None
    assert signed.problem(v, Broken(), SENT).startswith("malformed")
    assert v.counts.rejected["malformed"] == 1


# ------------------------------------------------------------------------------ plausibility


def test_handle_loads_beyond_the_arms_are_impossible():
    b = Plausibility()
    assert b.load_problem(ShoulderLoad(82.0, 330.0, 78.0)) is None            # the arm model's limits
    assert b.load_problem(ShoulderLoad(-123.0, -495.0, -117.0)) is None       # + 50 %
    assert "F_y" in b.load_problem(ShoulderLoad(0.0, 2000.0, 0.0))            # the stranger
    assert "F_x" in b.load_problem(ShoulderLoad(123.5, 0.0, 0.0))
    assert "M" in b.load_problem(ShoulderLoad(0.0, 0.0, -118.0))
    with pytest.raises(ValueError, match="handle_force_y_max_n"):
        Plausibility(handle_force_y_max_n=0.0)


@given(amp=st.floats(0.01, 1.5), freq_hz=st.floats(0.05, 3.0), rate_hz=st.sampled_from([50.0, 100.0, 250.0]))
def test_rates_that_fit_the_angles_pass(amp, freq_hz, rate_hz):
    """A smooth movement (up to 1.5 rad at 3 Hz, faster than standing up) sampled exactly."""
    check = JointRateCheck(Plausibility())
    w = 2 * math.pi * freq_hz
    for k in range(int(rate_hz)):
        t = k / rate_hz
        ang = (amp * math.sin(w * t), -amp * math.cos(w * t), 0.5 * amp * math.sin(2 * w * t))
        rate = (amp * w * math.cos(w * t), amp * w * math.sin(w * t), amp * w * math.cos(2 * w * t))
        stamp = round(t * 1e9)
        assert check.problem(stamp, ang, rate) is None, (k, ang, rate)
        check.accepted(stamp, ang, rate)


def test_rates_that_do_not_fit_the_angles_are_impossible():
    check = JointRateCheck(Plausibility())
    check.accepted(0, (0.0, 1.5, 0.0), (0.0, 0.0, 0.0))
    # 10 ms later the knee is 0.2 rad further with no rate: impossible
    why = check.problem(10_000_000, (0.0, 1.7, 0.0), (0.0, 0.0, 0.0))
    assert why is not None and why.startswith("knee")
    # the same change with the rate that makes it: fine; a republished stamp is not compared
    assert check.problem(10_000_000, (0.0, 1.7, 0.0), (0.0, 20.0, 0.0)) is None
    assert check.problem(0, (3.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None
    assert check.problem(300_000_000, (0.0, 0.2, 0.0), (0.0, 0.0, 0.0)) is None     # a gap > 0.25 s


# ------------------------------------------------------------------------------- publishers


def test_publisher_watch_names_strangers_and_waits_for_unnamed_ones():
    from fes_graph.trust import UNKNOWN_NODE, Endpoint, PublisherWatch

    w = PublisherWatch("/joint_states", ["fake_sensors"], grace_s=2.0)
    plant = Endpoint("fake_sensors", "/", (1,))
    assert w.judge([plant], 0) == (None, True)
    found, ok = w.judge([plant, Endpoint("rogue", "/", (2,))], 0)
    assert not ok and found == ("/joint_states: published by node '/rogue', not an expected publisher "
                                "(fake_sensors)", "/rogue")
    unnamed = Endpoint(UNKNOWN_NODE, "/", (3,))
    assert w.judge([plant, unnamed], 10 * S) == (None, False)       # not identified yet: refuse, wait
    assert w.judge([plant, unnamed], 11 * S) == (None, False)
    found, _ = w.judge([plant, unnamed], 12 * S + 1)
    assert found is not None and UNKNOWN_NODE in found[0] and "2.0 s" in found[0]
    clock = PublisherWatch("/clock", ["plant"], single=True)
    assert clock.judge([Endpoint("plant", "/", (4,))], 0) == (None, True)
    found, _ = clock.judge([Endpoint("plant", "/", (4,)), Endpoint("plant", "/", (5,))], 0)
    assert found is not None and found[0].startswith("/clock: 2 publishers")    # even under the plant's name
    assert clock.judge([Endpoint("plant", "/", (4,)), Endpoint(UNKNOWN_NODE, "/", (6,))], 0) == (None, False)
    found, _ = clock.judge([Endpoint("plant", "/", (4,)), Endpoint("rogue", "/", (6,))], S)
    assert found == ("/clock: published by node '/rogue', not an expected publisher (plant)", "/rogue")


# ----------------------------------------------------------------------------- fake sensors


@pytest.mark.parametrize("with_key", [True, False], ids=["signed", "unsigned"])
def test_fake_sensor_driver_signs_with_the_run_key_or_not_at_all(rclpy_context, tmp_path, with_key):
    """fes-fake-sensors with auth_key_file: every joint_states, shoulder_state and handle_wrench
    verifies with the run's key; without: unsigned (a third-party driver, publishers trust)."""
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from fes_launch.fake_sensors import FakeSensorsNode
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import SENSOR_DRIVER_QOS

    key_file = auth.new_key_file(tmp_path / "k")
    overrides = [Parameter("wait_for_node", value=""), Parameter("trajectory_s", value=0.5)]
    if with_key:
        overrides.append(Parameter("auth_key_file", value=str(key_file)))
    driver = FakeSensorsNode(context=rclpy_context, parameter_overrides=overrides)
    listener = Node("listener", context=rclpy_context)
    topics = (T.JOINT_STATES, T.SHOULDER_STATE, T.HANDLE_WRENCH)
    # the signature is the subject, not the age: the receiver here is this (busy) test process,
    # which was not scheduled for 3.2 s once under two busy loops ("stale: sent 3.259 s ago")
    verifiers = {t: auth.Verifier(auth.load_key(key_file), t, 60.0, 60.0) for t in topics}
    results: dict[str, list] = {t: [] for t in topics}
    for t in topics:
        listener.create_subscription(T.msg_type(t), t, lambda m, t=t: results[t].append(
            signed.problem(verifiers[t], m, time.time_ns())), SENSOR_DRIVER_QOS)
    ex = SingleThreadedExecutor(context=rclpy_context)
    for n in (driver, listener):
        ex.add_node(n)
    try:
        end = time.monotonic() + 20.0
        while min(len(r) for r in results.values()) < 10 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        listener.destroy_node()
        driver.destroy_node()
    for t, got in results.items():
        assert len(got) >= 10, (t, len(got))
        if with_key:
            assert got == [None] * len(got), (t, [g for g in got if g][:3])
        else:
            assert all(g is not None and g.startswith("unsigned") for g in got), (t, got[:3])
