"""The sensor seam in the graph: the plant's IMUs, fes-imu-estimator, ``fes-launch --sensors imu``.

The graph tests run in the ``ros_domain`` fixture's isolated domain (fes-launch and the nodes it
printed are stopped and killed by pid at teardown).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from fes_launch.launch import launched_children
from fes_msgs_py import convert
from fes_msgs_py.imu import ImuSample, pitch_quaternion
from fes_msgs_py.validate import InputError


def _wait(proc, timeout_s: float) -> int:
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within {timeout_s} s; output:\n{proc.output()[-3000:]}")


def test_imu_message_round_trip_and_refusals():
    s = ImuSample("thigh", pitch_quaternion(-1.5), (0.01, -0.7, 0.02), (9.7, 0.03, -0.5))
    msg = convert.imu_msg(s, 1_230_000_000, orientation_std_rad=0.01, gyro_std_rad_s=0.002, accel_std_m_s2=0.05)
    assert msg.header.frame_id == "imu_thigh" and msg.angular_velocity_covariance[4] == pytest.approx(4e-6)
    back, stamp = convert.imu_from_msg(msg, "thigh")
    assert back == s and stamp == 1_230_000_000
    with pytest.raises(InputError, match="frame_id must be 'imu_shank'") as e:
        convert.imu_from_msg(msg, "shank")
    assert e.value.reason == "names"
    msg.linear_acceleration.z = math.nan
    with pytest.raises(InputError) as e:
        convert.imu_from_msg(msg, "thigh")
    assert e.value.reason == "nan_or_inf"
    msg.linear_acceleration.z = 0.0
    msg.orientation.w = 2.0
    with pytest.raises(InputError, match="unit quaternion"):
        convert.imu_from_msg(msg, "thigh")


def test_lockstep_pdmr_on_estimated_states(launch, tmp_path):
    from bags.reader import open_bag
    from bags.sensors import joint_estimate_error_deg

    bag, summary = tmp_path / "imu.mcap", tmp_path / "summary.json"
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--duration", "2", "--sensors", "imu",
                  "--record", str(bag), "--summary-json", str(summary))
    code = _wait(proc, 120.0)           # start-up alone took 34 s on the loaded 2-core machine
    out = proc.output()
    assert code == 0, out[-3000:]
    assert set(launched_children(out)) == {"recorder", "plant", "arm", "controller", "stimulator", "estimator"}
    s = json.loads(summary.read_text())
    g = s["graph"]
    assert g["finished"] and g["ticks"] == 200 and g["deadline_misses"] == 0
    rec = s["recording"]
    assert rec["lost"] == {} and rec["more_than_published"] == {} and rec["outside_graph"] == {}, rec
    assert "estimator" in rec["published_by_node"] and rec["published"]["/joint_states"] >= 200, rec
    assert "recorded != published" not in out
    reader = open_bag(bag)
    topics = reader.topics
    ticks = {round(k * 1e9 / 100.0) for k in range(200)}
    commands = {convert.stim_command_from_msg(m).stamp_ns for _, m in reader.decoded(["/stimulation/command"])}
    assert ticks <= commands, f"the controller did not answer {len(ticks - commands)} ticks"
    for seg in ("shank", "thigh", "trunk"):
        info = topics[f"/imu/{seg}"]
        assert info.count >= 200
        assert all(q["reliability"] == "best_effort" for q in info.qos_profiles())
    err = joint_estimate_error_deg(bag)
    assert err["stamps"] >= 200
    sys.stderr.write(f"\nPDMR lockstep on IMU estimates: RMS error {err['rms_deg']} deg, max {err['max_abs_deg']} deg; "
                     f"stood up {s['metrics']['stood_up']}\n")
    assert max(err["rms_deg"].values()) < 0.8, err      # measured over 5 s: 0.17 / 0.28 / 0.27 deg


def test_without_plant_the_estimator_turns_best_effort_imu_drivers_into_joint_states(launch, rclpy_context, tmp_path):
    """Real IMU drivers instead of the plant: best-effort Imu with wall-clock stamps in, the
    estimator's joint_states out (same stamps, the driven pose), the controller answering them.
    The drivers cannot sign: the estimator trusts them by name (input_trust publishers)."""
    import time

    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from fes_msgs_py import topics as T
    from fes_msgs_py.joints import joint_from_segment
    from fes_msgs_py.qos import qos_for
    from fes_plant_node.imu import IDEAL_IMU, ImuModel

    params = tmp_path / "trust.yaml"
    params.write_text("imu_estimator:\n  ros__parameters:\n    input_trust: publishers\n"
                      "    input_publishers: fake_imu_drivers\n")
    proc = launch("--mode", "realtime", "--strategy", "pdmr", "--duration", "30", "--sensors", "imu",
                  "--without", "plant", "--without", "arm", "--params-file", str(params),
                  "--log-dir", str(tmp_path / "run"))
    node = rclpy.create_node("fake_imu_drivers", context=rclpy_context)
    pubs = {seg: node.create_publisher(convert.Imu, topic, qos_for(topic)) for seg, topic in T.IMU_TOPICS.items()}
    states: dict[int, np.ndarray] = {}
    commands: set[int] = set()

    def on_joint_states(msg) -> None:
        sample = convert.joint_state_from_msg(msg)
        states.setdefault(sample.stamp_ns, sample.angles_rad)

    node.create_subscription(convert.JointState, T.JOINT_STATES, on_joint_states, qos_for(T.JOINT_STATES))
    node.create_subscription(convert.JointState, T.STIM_COMMAND,
                             lambda m: commands.add(convert.stim_command_from_msg(m).stamp_ns), qos_for(T.STIM_COMMAND))
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    theta = (0.26, -1.57, -0.07)                      # seated: shank 15 deg forward, thigh horizontal
    model = ImuModel(IDEAL_IMU, (0.45, 0.50, 0.50), 9.81)
    sent: list[int] = []
    deadline = time.monotonic() + 60.0

    def seen() -> str:      # what came back, and what the estimator and the controller logged
        logs = "".join(f"\n--- {f.name}:\n{f.read_text()[-1500:]}" for f in sorted((tmp_path / "run").glob("*"))
                       if f.name.startswith(("fes-imu-estimator", "fes-controller-node")))
        return (f"{len(sent)} sent, {len(states)} joint_states, {len(commands)} commands "
                f"({len(commands & set(sent))} of them answer a sent stamp):\n{proc.output()[-1500:]}{logs}")

    while len(commands & set(sent)) < 20:
        assert proc.running(), seen()
        assert time.monotonic() < deadline, seen()
        stamp = time.time_ns()
        for pub, sample in zip(pubs.values(), model.sample(theta, (0, 0, 0), (0, 0, 0), stamp)):
            pub.publish(convert.imu_msg(sample, stamp))
        sent.append(stamp)
        end = time.monotonic() + 0.01
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.002)
    assert set(launched_children(proc.output())) == {"controller", "stimulator", "estimator"}
    answered = [s for s in sent if s in states]
    assert answered and set(states) <= set(sent)               # every estimate carries a driver's stamp
    truth = joint_from_segment(theta)
    assert max(float(np.abs(states[s] - truth).max()) for s in answered) < 1e-9
    node.destroy_node()
