"""Conventions for hardware (issue 12, item 4; docs/HARDWARE.md): wall-clock stamps with patterns
timed from the run's start, best-effort sensor inputs, fes-launch's options without a plant.

The ROS-level test starts one fes-controller-node through the ``ros_domain`` fixture (own
ROS_DOMAIN_ID, localhost discovery; stopped by its pgid at teardown, also on failure).
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from fes_controller_node.core import ControllerCore
from fes_controller_node.strategy import OpenLoop
from fes_msgs_py import convert as c
from fes_msgs_py.inputs import InputPolicy
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import stimulation_command
from fes_msgs_py.timebase import RunStart, tick_ns
from fes_plant_node.loop import PlantLoop

MS = 1_000_000
WALL = 1_765_000_000 * 1_000 * MS        # a wall-clock stamp of December 2025 [ns]
POS, VEL = (0.1, 1.2, -1.3), (0.0, 0.5, 0.2)


def _open_loop_pulses(stamps: list[int], clock_offset_ns: int) -> np.ndarray:
    core = ControllerCore(OpenLoop(), InputPolicy(sim_time=False))
    rows = []
    for s in stamps:
        cmd = core.on_joints_input(c.joint_state_from_msg(c.joint_state_msg(POS, VEL, s)), s + clock_offset_ns, s)
        assert cmd is not None and cmd.stamp_ns == s
        rows.append(cmd.pulse_width_us)
    return np.array(rows)


def test_open_loop_with_wall_stamps_starts_at_the_beginning_of_its_pattern():
    ticks = [tick_ns(k, 100.0) for k in range(200)]
    from_zero = _open_loop_pulses(ticks, 0)
    wall = _open_loop_pulses([WALL + t for t in ticks], 3 * MS)
    assert np.array_equal(wall, from_zero)                     # the same pattern, bit for bit
    assert not wall[:101].any()                                # off until start_s = 1.0 s ...
    assert wall[180, 0] == pytest.approx(450.0) and 0 < wall[140, 0] < 450.0     # ... then the ramp


def test_run_start_counts_from_the_first_stamp_and_keeps_lockstep_floats():
    run = RunStart()
    assert run.seconds(WALL + 7 * MS) == 0.0 and run.start_ns == WALL + 7 * MS
    assert run.seconds(WALL + 1_007 * MS) == 1.0
    lock = RunStart()
    assert [lock.seconds(tick_ns(k, 100.0)) for k in range(500)] == [tick_ns(k, 100.0) * 1e-9 for k in range(500)]


def test_realtime_plant_stamps_are_ros_time_and_its_log_plant_time():
    loop = PlantLoop("realtime", 100.0, duration_s=0.05)
    with pytest.raises(RuntimeError):
        PlantLoop("lockstep", 100.0).start_stamps(WALL)
    loop.start_stamps(WALL)
    for k in range(5):
        stamp = WALL + tick_ns(k, 100.0)
        assert loop.stamp_ns == stamp and loop.t_ns == tick_ns(k, 100.0)
        loop.published(k * 10 * MS)
        loop.on_load(ShoulderLoad(1.0, 2.0, 3.0), stamp, k * 10 * MS + 1)
        loop.on_applied(stimulation_command([100.0, 0, 0, 0, 0], [30.0, 0, 0, 0, 0], stamp), k * 10 * MS + 2)
        loop.advance(k * 10 * MS + 3)
    with pytest.raises(RuntimeError):
        loop.start_stamps(WALL)                  # not once the ticks are stamped
    cols, stats = loop.log_arrays(), loop.stats()
    assert cols["t_ns"].tolist() == cols["input_stamp_ns"].tolist() == [tick_ns(k, 100.0) for k in range(5)]
    assert stats["stamp_epoch_ns"] == WALL and loop.deadline_misses == 0 and loop.stale == 0
    assert cols["latency_ns"].tolist() == [-1, 2, 2, 2, 2]      # tick 0 (the handshake) excluded


def test_sensor_topics_are_read_best_effort_in_realtime_and_reliably_in_lockstep():
    from rclpy.qos import ReliabilityPolicy as R

    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import SENSOR_DRIVER_QOS, qos_for, subscription_qos
    assert SENSOR_DRIVER_QOS.reliability == R.BEST_EFFORT
    for topic in (T.JOINT_STATES, T.SHOULDER_STATE, T.HANDLE_WRENCH, "/run1/joint_states"):
        assert subscription_qos(topic, sim_time=False).reliability == R.BEST_EFFORT
        assert subscription_qos(topic, sim_time=True).reliability == R.RELIABLE
        assert qos_for(topic).reliability == R.RELIABLE                  # what the graph publishes
    for topic in (T.STIM_COMMAND, T.STIM_APPLIED, T.DIAGNOSTICS, T.ESTOP):
        for sim in (False, True):
            q = subscription_qos(topic, sim, depth=1000)
            assert (q.reliability, q.durability, q.depth) == (R.RELIABLE, qos_for(topic).durability, 1000)


def test_fake_sensor_schedule_sits_until_the_rise_then_follows_the_run_and_stands():
    from fes_sim.fake_sensors import SampleSchedule, rising_trajectory
    samples = rising_trajectory("pdmr", 3.0, 50.0)                # upright at 2.65 s (README Results)
    assert len(samples) == 150
    lift = [s.joint_angle_rad[1] for s in samples]                # knee flexion [rad]
    assert lift[0] > 1.2 and lift[-1] < 0.5 * lift[0]            # seated at first, extended at the end
    sched = SampleSchedule(samples, 50.0, seated_s=0.2)
    assert all(sched.sample(n) is samples[0] for n in range(30))     # before the rise
    sched.rise(30)
    sched.rise(40)                                                # the first call counts
    assert [sched.sample(n) for n in (30, 40, 41, 60, 189, 500)] == [samples[0], samples[0], samples[1],
                                                                      samples[20], samples[149], samples[149]]
    with pytest.raises(ValueError, match="seated_s"):
        SampleSchedule(samples, 50.0, seated_s=-1.0)


@pytest.mark.parametrize("argv, needle", [
    (["--without", "plant", "--without", "arm"], "--without plant needs --strategy, --domain-id, --duration"),
    (["--without", "plant", "--strategy", "pdmr", "--domain-id", "7"], "needs --duration"),
    (["--without", "plant", "--mode", "lockstep", "--strategy", "pdmr", "--domain-id", "7", "--duration", "3"],
     "--mode lockstep needs the plant"),
    (["--static-peer", "a;b"], "--static-peer must be one host"),
])
def test_launch_without_plant_wants_what_it_must_not_guess(argv, needle, capsys):
    from fes_launch.launch import main
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1, err


def test_discovery_option_sets_the_range_and_static_peers():
    from fes_launch.launch import build_parser, discovery_env
    args = build_parser().parse_args([])
    assert args.discovery == "localhost" and args.static_peer == []
    assert discovery_env("localhost", []) == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": ""}
    assert discovery_env("subnet", ["10.0.0.7", "sensors.local"]) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_STATIC_PEERS": "10.0.0.7;sensors.local"}


def test_best_effort_wall_stamped_joint_states_reach_the_controller(ros_domain, rclpy_context):
    """A sensor driver's QoS (qos_profile_sensor_data) and wall stamps: a realtime open_loop
    controller answers them (counted), from the beginning of its pattern."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from fes_graph.realtime import PRIORITIES
    from fes_launch.processes import script_argv
    from fes_msgs_py import auth, signed
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import SENSOR_DRIVER_QOS, subscription_qos

    ctl = ros_domain.start(script_argv("fes-controller-node", "fes_controller_node.node", "--ros-args",
                                       "-p", "strategy:=open_loop", "-p", "use_sim_time:=false",
                                       "-p", f"auth_key_file:={ros_domain.key_file}",
                                       # as fes-launch schedules it: not starved past its stamp window
                                       "-p", f"rt_priority:={PRIORITIES['controller']}"), name="controller")
    node = rclpy.create_node("fake_driver", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    pub = node.create_publisher(c.JointState, T.JOINT_STATES, SENSOR_DRIVER_QOS)
    signer = auth.Signer(ros_domain.key, T.JOINT_STATES)      # a driver that signs (input_trust signed)
    commands: list = []
    node.create_subscription(c.JointState, T.STIM_COMMAND, lambda m: commands.append(c.stim_command_from_msg(m)),
                             subscription_qos(T.STIM_COMMAND, False, depth=1000))    # the test reads late
    try:
        deadline = time.monotonic() + 30.0
        while not (pub.get_subscription_count() > 0 and node.count_publishers(T.STIM_COMMAND) > 0):
            assert ctl.running() and time.monotonic() < deadline, ctl.output()[-3000:]
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)          # the reader's side of discovery may lag the writer's match
        sent = []
        for _ in range(150):     # 1.5 s at 100 Hz, stamped with the wall clock
            sent.append(time.time_ns())
            pub.publish(signed.sign(signer, c.joint_state_msg(POS, VEL, sent[-1]), sent[-1]))
            ex.spin_once(timeout_sec=0.0)
            time.sleep(0.01)
        end = time.monotonic() + 2.0
        while time.monotonic() < end and (not commands or commands[-1].stamp_ns != sent[-1]):
            ex.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
    stamps = [cmd.stamp_ns for cmd in commands]
    pw = np.array([cmd.pulse_width_us for cmd in commands])
    run_s = (np.array(stamps) - stamps[0]) * 1e-9 if stamps else np.array([])
    print(f"\nbest-effort joint_states: {len(sent)} sent, {len(commands)} commands back, "
          f"max pulse width {pw.max() if len(pw) else 0:.0f} us at run time {run_s[-1] if stamps else 0:.2f} s")
    assert len(commands) >= 0.8 * len(sent) and set(stamps) <= set(sent)
    assert stamps[0] <= sent[20]                                  # answered from (nearly) the first sample
    assert not pw[run_s < 1.0].any()                              # open_loop: off for its first second ...
    assert pw[run_s > 1.3, 0].max() > 100.0                       # ... then ramping up
