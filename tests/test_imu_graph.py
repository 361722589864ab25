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
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--duration", "3", "--sensors", "imu",
                  "--record", str(bag), "--summary-json", str(summary))
    code = _wait(proc, 80.0)
    out = proc.output()
    assert code == 0, out[-3000:]
    assert set(launched_children(out)) == {"recorder", "plant", "arm", "controller", "stimulator", "estimator"}
    s = json.loads(summary.read_text())
    g = s["graph"]
    assert g["finished"] and g["ticks"] == 300 and g["deadline_misses"] == 0
    assert s["recording"]["lost"] == {}, s["recording"]
    reader = open_bag(bag)
    topics = reader.topics
    ticks = {round(k * 1e9 / 100.0) for k in range(300)}
    commands = {convert.stim_command_from_msg(m).stamp_ns for _, m in reader.decoded(["/stimulation/command"])}
    assert ticks <= commands, f"the controller did not answer {len(ticks - commands)} ticks"
    for seg in ("shank", "thigh", "trunk"):
        info = topics[f"/imu/{seg}"]
        assert info.count >= 300
        assert all(q["reliability"] == "best_effort" for q in info.qos_profiles())
    err = joint_estimate_error_deg(bag)
    assert err["stamps"] >= 300
    sys.stderr.write(f"\nPDMR lockstep on IMU estimates: RMS error {err['rms_deg']} deg, max {err['max_abs_deg']} deg; "
                     f"stood up {s['metrics']['stood_up']}\n")
    assert max(err["rms_deg"].values()) < 1.5, err
