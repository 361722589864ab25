"""Emulated IMUs on shank, thigh and trunk, sampled from the plant's kinematics (no ROS).

Frames, signs and what each IMU measures: ``fes_msgs_py/imu.py``.  Sampling: one sample per
plant output (the plant node samples every control tick, 100 Hz by default), the instantaneous
kinematics at t_k (no anti-aliasing filter modelled).  Errors (``docs/SENSORS.md``):

* gyro: white noise (std per sample, every axis) + a constant bias per axis, drawn once per
  run from the seed (a residual after a static calibration);
* accelerometer: white noise (std per sample, every axis); no bias, no scale error;
* orientation (the IMU's own fusion output): the true pitch + white noise (std per sample).

One ``numpy.random.Generator`` (PCG64) seeded with ``ImuParams.seed`` draws the biases first,
then per sample, per segment in ``SEGMENTS`` order, the orientation, gyro and accelerometer
noise: the same seed and the same kinematics give the same bytes.  A repeated stamp (the
lockstep plant republishing an unanswered tick) gets the samples of its first publication, so
the noise stream does not depend on how often a tick was republished.  With every std 0 the
samples are the exact kinematics.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike

from fes_msgs_py.fieldspec import described, range_problems
from fes_msgs_py.imu import (SEGMENTS, ImuSample, mount_accelerations_m_s2, pitch_quaternion,
                             specific_force_sensor)

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class ImuParams:
    """Mounting and error model of the three IMUs.

    Noise figures [assumed], chosen a few times above a consumer MEMS datasheet floor sampled
    at 100 Hz with a 50 Hz bandwidth (InvenSense MPU-9250: gyro rate noise 0.01 deg/s/sqrt(Hz)
    -> 0.07 deg/s, accelerometer 300 ug/sqrt(Hz) -> 0.02 m/s^2) to cover strap motion; gyro
    bias: a residual after a static calibration (the MPU-9250's uncalibrated zero-rate offset
    is up to +-5 deg/s); orientation noise as a fusion IMU's static pitch accuracy (Xsens MTw:
    0.5 deg).
    """

    shank_mount_fraction: float = described(0.5, "shank IMU: distance from the ankle along the shank, "
                                            "as a fraction of its length [-] [assumed: mid-shank]", lo=0.0, hi=1.0)
    thigh_mount_fraction: float = described(0.5, "thigh IMU: distance from the knee along the thigh, "
                                            "as a fraction of its length [-] [assumed: mid-thigh]", lo=0.0, hi=1.0)
    trunk_mount_fraction: float = described(0.6, "trunk IMU: distance from the hip towards the shoulder, "
                                            "as a fraction of hip -> shoulder [-] [assumed: sternum]", lo=0.0, hi=1.0)
    gyro_noise_std_rad_s: float = described(0.2 * _DEG, "gyro white noise, std per sample and axis [rad/s] "
                                            "[assumed, see ImuParams]", lo=0.0, hi=1.0)
    gyro_bias_std_rad_s: float = described(0.5 * _DEG, "gyro bias, std of the constant per run and axis "
                                           "[rad/s] [assumed, see ImuParams]", lo=0.0, hi=1.0)
    accel_noise_std_m_s2: float = described(0.05, "accelerometer white noise, std per sample and axis "
                                            "[m/s^2] [assumed, see ImuParams]", lo=0.0, hi=10.0)
    orientation_noise_std_rad: float = described(0.5 * _DEG, "orientation (pitch) white noise, std per "
                                                 "sample [rad] [assumed, see ImuParams]", lo=0.0, hi=1.0)
    seed: int = described(0, "seed of the IMU noise and biases (same seed: same samples)", lo=0, hi=2**31 - 1)

    def __post_init__(self) -> None:
        problems = range_problems(self)
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def mount_fractions(self) -> tuple[float, float, float]:
        return (self.shank_mount_fraction, self.thigh_mount_fraction, self.trunk_mount_fraction)


#: Noise-free IMUs (every std 0): the samples are the exact kinematics.
IDEAL_IMU = ImuParams(gyro_noise_std_rad_s=0.0, gyro_bias_std_rad_s=0.0, accel_noise_std_m_s2=0.0,
                      orientation_noise_std_rad=0.0)


class ImuModel:
    """Three IMUs on a chain of segment lengths ``chain_m`` (shank, thigh, hip -> shoulder [m])
    under gravity ``gravity_m_s2``; :meth:`sample` gives one reading of each."""

    def __init__(self, params: ImuParams, chain_m: tuple[float, float, float], gravity_m_s2: float) -> None:
        if len(chain_m) != 3 or not all(math.isfinite(x) and x > 0 for x in chain_m):
            raise ValueError(f"chain_m needs 3 lengths > 0 [m], got {chain_m!r}")
        if not (math.isfinite(gravity_m_s2) and gravity_m_s2 >= 0):
            raise ValueError(f"gravity_m_s2 must be finite and >= 0, got {gravity_m_s2!r}")
        self.params = params
        self.chain_m = tuple(float(x) for x in chain_m)
        self.mount_m = tuple(f * l for f, l in zip(params.mount_fractions, self.chain_m))
        self.gravity_m_s2 = float(gravity_m_s2)
        self._rng = np.random.default_rng(params.seed)
        self.gyro_bias_rad_s = self._rng.normal(0.0, 1.0, (3, 3)) * params.gyro_bias_std_rad_s  # segment x axis
        self._last: tuple[int, tuple[ImuSample, ...]] | None = None

    def sample(self, theta_rad: ArrayLike, theta_dot_rad_s: ArrayLike, theta_ddot_rad_s2: ArrayLike,
               stamp_ns: int) -> tuple[ImuSample, ...]:
        """One reading per segment (SEGMENTS order) of the chain in this state (segment angles
        [rad], rates [rad/s], accelerations [rad/s^2], ``fes_msgs_py/joints.py`` signs) at
        stamp_ns [ns]; the same stamp again gives the same readings."""
        if self._last is not None and self._last[0] == stamp_ns:
            return self._last[1]
        p = self.params
        theta, omega = np.asarray(theta_rad, dtype=np.float64), np.asarray(theta_dot_rad_s, dtype=np.float64)
        acc = mount_accelerations_m_s2(theta, omega, theta_ddot_rad_s2, self.chain_m, self.mount_m)
        out = []
        for i, seg in enumerate(SEGMENTS):
            th, om = float(theta[i]), float(omega[i])
            n_q = float(self._rng.normal()) * p.orientation_noise_std_rad
            n_w = self._rng.normal(0.0, 1.0, 3) * p.gyro_noise_std_rad_s
            n_a = self._rng.normal(0.0, 1.0, 3) * p.accel_noise_std_m_s2
            gyro = np.array([0.0, om, 0.0]) + self.gyro_bias_rad_s[i] + n_w
            accel = np.array(specific_force_sensor(th, acc[i], self.gravity_m_s2)) + n_a
            out.append(ImuSample(seg, pitch_quaternion(th + n_q), tuple(gyro.tolist()), tuple(accel.tolist())))
        self._last = (stamp_ns, tuple(out))
        return self._last[1]
