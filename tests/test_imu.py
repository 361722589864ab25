"""The emulated IMUs (fes_plant_node.imu) and the joint-angle estimator (fes_imu_estimator): physics
of what an IMU measures, noise and bias statistics, determinism, the filter's errors on a static
pose and on a standing-up-like trajectory, and the node loop's pairing by stamp."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fes_imu_estimator.core import EstimatorCore
from fes_imu_estimator.estimator import FilterParams, SegmentAngleEstimator
from fes_msgs_py.imu import (SEGMENTS, ImuSample, inclination_from_gravity, mount_accelerations_m_s2,
                             pitch_from_quaternion)
from fes_msgs_py.joints import joint_from_segment
from fes_msgs_py.validate import InputError
from fes_plant_node.imu import IDEAL_IMU, ImuModel, ImuParams

G = 9.81
CHAIN = (0.45, 0.50, 0.50)           # Table IV shank, thigh; MODEL.md hip -> shoulder
DEG = math.pi / 180.0
RATE_HZ = 100.0


def _mounts(params: ImuParams) -> tuple[float, float, float]:
    return tuple(f * length for f, length in zip(params.mount_fractions, CHAIN))  # type: ignore[return-value]


angle = st.floats(-math.pi / 2 - 0.3, math.pi / 2, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(th=st.tuples(angle, angle, angle))
def test_static_pose_accelerometer_reads_the_gravity_reaction_in_the_sensor_frame(th):
    s = ImuModel(IDEAL_IMU, CHAIN, G).sample(th, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)
    for i, smp in enumerate(s):
        ax, ay, az = smp.linear_acceleration_m_s2
        assert (ax, ay, az) == pytest.approx((-G * math.sin(th[i]), 0.0, G * math.cos(th[i])), abs=1e-12)
        assert math.hypot(ax, ay, az) == pytest.approx(G, abs=1e-12)
        assert smp.angular_velocity_rad_s == (0.0, 0.0, 0.0)
        assert pitch_from_quaternion(smp.orientation_xyzw) == pytest.approx(th[i], abs=1e-12)
        assert inclination_from_gravity(ax, az) == pytest.approx(th[i], abs=1e-12)


def test_static_pose_with_noise_has_the_magnitude_of_gravity_within_the_noise():
    p = ImuParams(seed=3)
    model = ImuModel(p, CHAIN, G)
    th = (0.26, -1.57, -0.06)
    mags = np.array([[math.hypot(*s.linear_acceleration_m_s2) for s in model.sample(th, (0, 0, 0), (0, 0, 0), k)]
                     for k in range(2000)])
    assert np.abs(mags - G).max() < 5 * p.accel_noise_std_m_s2
    assert abs(mags.mean() - G) < 4 * p.accel_noise_std_m_s2 / math.sqrt(mags.size)
    assert mags.std() == pytest.approx(p.accel_noise_std_m_s2, rel=0.1)


def test_pure_rotation_at_constant_rate_gyro_equals_the_rate_and_the_point_feels_the_centripetal_term():
    omega = (0.7, -1.3, 2.1)
    s = ImuModel(IDEAL_IMU, CHAIN, G).sample((0.0, 0.0, 0.0), omega, (0.0, 0.0, 0.0), 0)
    assert [x.angular_velocity_rad_s for x in s] == [(0.0, w, 0.0) for w in omega]
    # all segments vertical: every point's acceleration is down the chain, -sum(l w^2)
    r = _mounts(IDEAL_IMU)
    down = [r[0] * omega[0] ** 2,
            CHAIN[0] * omega[0] ** 2 + r[1] * omega[1] ** 2,
            CHAIN[0] * omega[0] ** 2 + CHAIN[1] * omega[1] ** 2 + r[2] * omega[2] ** 2]
    for smp, d in zip(s, down):
        assert smp.linear_acceleration_m_s2 == pytest.approx((0.0, 0.0, G - d), abs=1e-12)


def test_tangential_term_of_an_angular_acceleration():
    alpha = 3.0
    s = ImuModel(IDEAL_IMU, CHAIN, G).sample((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (alpha, 0.0, 0.0), 0)
    r = _mounts(IDEAL_IMU)
    # the shank turning forward pushes every point above the ankle forward (+x sensor axis)
    assert [x.linear_acceleration_m_s2[0] for x in s] == pytest.approx([r[0] * alpha, CHAIN[0] * alpha,
                                                                         CHAIN[0] * alpha])


def _positions(th: np.ndarray, mount: tuple[float, ...]) -> np.ndarray:
    u = np.stack([np.sin(th), np.cos(th)], axis=-1)
    lower = np.concatenate([np.zeros((*th.shape[:-1], 1, 2)),
                            np.cumsum(np.asarray(CHAIN)[:, None] * u, axis=-2)[..., :-1, :]], axis=-2)
    return lower + np.asarray(mount)[:, None] * u


def test_mount_acceleration_is_the_second_derivative_of_the_mounting_point():
    t, h = 0.9, 1e-4
    traj = _trajectory(np.array([t - h, t, t + h]))
    mount = _mounts(IDEAL_IMU)
    pos = _positions(traj[0], mount)
    numeric = (pos[2] - 2 * pos[1] + pos[0]) / h ** 2
    analytic = mount_accelerations_m_s2(traj[0][1], traj[1][1], traj[2][1], CHAIN, mount)
    assert np.abs(analytic).max() > 1.0            # a real acceleration, not zero = zero
    assert analytic == pytest.approx(numeric, abs=2e-3)


def _sample_bytes(seed: int) -> bytes:
    model = ImuModel(ImuParams(seed=seed), CHAIN, G)
    th, om, al = _trajectory(np.arange(50) / RATE_HZ)
    return b"".join(np.array([s.orientation_xyzw + s.angular_velocity_rad_s + s.linear_acceleration_m_s2
                              for s in model.sample(th[k], om[k], al[k], k)]).tobytes() for k in range(50))


def test_same_seed_same_bytes_and_another_seed_other_bytes():
    assert _sample_bytes(7) == _sample_bytes(7)
    assert _sample_bytes(7) != _sample_bytes(8)


def test_a_republished_stamp_gets_the_same_samples_and_draws_no_noise():
    a, b = ImuModel(ImuParams(seed=1), CHAIN, G), ImuModel(ImuParams(seed=1), CHAIN, G)
    first = a.sample((0.1, -1.5, 0.0), (0, 0, 0), (0, 0, 0), 0)
    assert a.sample((0.1, -1.5, 0.0), (0, 0, 0), (0, 0, 0), 0) is first
    b.sample((0.1, -1.5, 0.0), (0, 0, 0), (0, 0, 0), 0)
    assert a.sample((0.1, -1.5, 0.0), (0, 0, 0), (0, 0, 0), 10) == b.sample((0.1, -1.5, 0.0), (0, 0, 0), (0, 0, 0), 10)


def test_gyro_bias_is_constant_per_run_and_the_noise_has_its_std():
    p = ImuParams(seed=11)
    model = ImuModel(p, CHAIN, G)
    gyro = np.array([[s.angular_velocity_rad_s for s in model.sample((0, 0, 0), (0.5, 0.5, 0.5), (0, 0, 0), k)]
                     for k in range(4000)])                              # (k, segment, axis)
    err = gyro - np.array([0.0, 0.5, 0.0])
    assert np.abs(model.gyro_bias_rad_s).max() > 0.05 * p.gyro_bias_std_rad_s
    assert err.mean(axis=0) == pytest.approx(model.gyro_bias_rad_s, abs=4 * p.gyro_noise_std_rad_s / math.sqrt(4000))
    assert err.std(axis=0) == pytest.approx(np.full((3, 3), p.gyro_noise_std_rad_s), rel=0.1)


def test_bad_parameters_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="ImuParams.gyro_noise_std_rad_s"):
        ImuParams(gyro_noise_std_rad_s=-1.0)
    with pytest.raises(ValueError, match="chain_m"):
        ImuModel(IDEAL_IMU, (0.45, 0.0, 0.5), G)
    with pytest.raises(ValueError, match="segment must be one of"):
        ImuSample("arm", (0, 0, 0, 1), (0, 0, 0), (0, 0, 0))


# ------------------------------------------------------------------------------ estimator

def _minjerk(tau: np.ndarray):
    tau = np.clip(tau, 0.0, 1.0)
    return 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5, 30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4, \
        60 * tau - 180 * tau ** 2 + 120 * tau ** 3


def _trajectory(t: np.ndarray):
    """A standing-up-like movement (segment angles [rad], rates, accelerations; shape (n, 3)):
    seated (15 deg, -90 deg, -4 deg), the trunk leaning 35 deg forward and back while shank and
    thigh rise to upright between 0.5 s and 2.0 s."""
    T, t0 = 1.5, 0.5
    s, ds, dds = _minjerk((t - t0) / T)
    inside = (t >= t0) & (t <= t0 + T)
    ds, dds = ds * inside / T, dds * inside / T ** 2
    a1, a2, a3 = 15 * DEG, -90 * DEG, 35 * DEG
    th = np.stack([a1 * (1 - s), a2 * (1 - s), -4 * DEG * (1 - s) + a3 * np.sin(np.pi * s)], axis=1)
    om = np.stack([-a1 * ds, -a2 * ds, 4 * DEG * ds + a3 * np.pi * np.cos(np.pi * s) * ds], axis=1)
    al = np.stack([-a1 * dds, -a2 * dds, 4 * DEG * dds
                   + a3 * np.pi * (np.cos(np.pi * s) * dds - np.pi * np.sin(np.pi * s) * ds ** 2)], axis=1)
    return th, om, al


def _estimate_run(imu: ImuParams, filt: FilterParams, duration_s: float = 3.0, static: bool = False):
    t = np.arange(round(duration_s * RATE_HZ)) / RATE_HZ
    th, om, al = _trajectory(np.zeros_like(t) if static else t)
    if static:
        om, al = np.zeros_like(om), np.zeros_like(al)
    model = ImuModel(imu, CHAIN, G)
    est = SegmentAngleEstimator(CHAIN, _mounts(imu), G, filt)
    out = np.array([est.step(model.sample(th[k], om[k], al[k], round(t[k] * 1e9)), round(t[k] * 1e9)).joint_angle_rad
                    for k in range(len(t))])
    return out, joint_from_segment(th), est


def test_estimator_on_a_static_pose_converges_to_the_true_angles():
    est, truth, f = _estimate_run(ImuParams(seed=5), FilterParams(), duration_s=10.0, static=True)
    late = np.abs(est[-200:] - truth[-200:]).max(axis=0) / DEG
    assert late.max() < 0.25, late
    # the bias estimate has taken up most of the drawn gyro bias
    true_bias = ImuModel(ImuParams(seed=5), CHAIN, G).gyro_bias_rad_s[:, 1]
    assert np.abs(f.bias_rad_s - true_bias).max() < 0.3 * np.abs(true_bias).max()


def test_noise_free_static_pose_is_estimated_exactly():
    est, truth, _ = _estimate_run(IDEAL_IMU, FilterParams(), duration_s=0.5, static=True)
    assert np.abs(est - truth).max() < 1e-12


def test_estimator_on_a_standing_up_trajectory_with_noise_and_bias():
    rms = {}
    for comp in (True, False):
        est, truth, _ = _estimate_run(ImuParams(seed=2), FilterParams(compensate_acceleration=comp))
        rms[comp] = np.sqrt(np.mean((est - truth) ** 2, axis=0)) / DEG
    assert rms[True].max() < 0.6, rms           # ankle, knee, hip RMS [deg] (measured 0.09-0.36)
    # without subtracting the chain's acceleration the accelerometer's tilt error shows
    assert rms[False].max() > 3 * rms[True].max(), rms   # measured: hip 2.1 deg


def test_estimator_is_deterministic():
    a = _estimate_run(ImuParams(seed=9), FilterParams(), duration_s=1.0)[0]
    b = _estimate_run(ImuParams(seed=9), FilterParams(), duration_s=1.0)[0]
    assert a.tobytes() == b.tobytes()


def test_estimator_refuses_time_going_backwards_and_wrong_segments():
    est = SegmentAngleEstimator(CHAIN, _mounts(IDEAL_IMU), G)
    s = ImuModel(IDEAL_IMU, CHAIN, G).sample((0, 0, 0), (0, 0, 0), (0, 0, 0), 0)
    est.step(s, 10)
    with pytest.raises(ValueError, match="must be after"):
        est.step(s, 10)
    with pytest.raises(ValueError, match="one per segment"):
        est.step(s[::-1], 20)


def test_core_pairs_by_stamp_answers_a_repeat_from_cache_and_counts_stale_and_incomplete():
    model = ImuModel(ImuParams(seed=4), CHAIN, G)
    core = EstimatorCore(SegmentAngleEstimator(CHAIN, _mounts(IDEAL_IMU), G))
    pose = ((0.26, -1.57, -0.06), (0, 0, 0), (0, 0, 0))

    def feed(stamp, segments=SEGMENTS):
        answers = []
        for seg, smp in zip(SEGMENTS, model.sample(*pose, stamp)):
            if seg in segments:
                answers.append(core.on_imu_input(seg, (smp, stamp), stamp, 0))
        return answers

    first = feed(0)
    assert first[:2] == [None, None] and first[2] is not None and first[2][1] == 0
    again = feed(0)                                     # the lockstep republish of tick 0
    assert again[2][0] is first[2][0] and core.estimated == 1 and core.repeated == 1
    feed(10_000_000, ("shank", "thigh"))                 # trunk lost on the best-effort link
    assert feed(20_000_000)[2][1] == 20_000_000 and core.incomplete_dropped == 1
    assert feed(10_000_000) == [None, None, None] and core.stale == 3
    assert core.on_imu_input("thigh", InputError("bad", "nan_or_inf"), 0, 0) is None
    level, _, values = core.status(0)
    assert values["imu_thigh_rejected_nan_or_inf"] == 1 and values["estimated"] == 2 and level == 1
