"""Joint angles from three segment IMUs, as an IMU-based FES system estimates them (no ROS).

Per segment (shank, thigh, trunk; frames and signs ``fes_msgs_py/imu.py``) a complementary
filter with gyro-bias estimation (the PI form of Mahony et al. 2008, "Nonlinear complementary
filters on the special orthogonal group", IEEE TAC 53(5), reduced to one axis), run at every
sample k with dt = t_k - t_k-1:

    omega   = gyro_y - b                                  bias-corrected rate [rad/s]
    theta^- = theta + omega dt                            gyro integration
    g_s     = f_s - R(theta^-)^T a_P(theta^-, omega, alpha) gravity reaction: the specific force
                                                          minus the mounting point's estimated
                                                          acceleration (chain from the fixed ankle)
    e       = wrap(atan2(-g_s,x, g_s,z) - theta^-)        accelerometer's inclination - prediction
    theta   = theta^- + k_p dt e
    b       = b - k_i dt e

alpha (segment angular acceleration) is the backward difference of omega.  The first sample
initialises theta from the accelerometer alone (the patient sits still) and b = 0.  Joint
angles are differences of segment inclinations and joint rates differences of the bias-corrected
gyro rates (``fes_msgs_py.joints.joint_from_segment``: the paper's signs); the shoulder state is
the chain's forward kinematics with the estimated angles.

Gains: k_p = 2 /s puts the crossover (gyro above, accelerometer below) at 0.32 Hz, under the
rise (1.7 s) so the accelerometer's noise and the unmodelled part of the segment acceleration
are averaged over about 0.5 s; k_i = 1 /s^2 gives the error dynamics s^2 + k_p s + k_i a damping
ratio of 1 (no overshoot) and removes a constant gyro bias (left alone it would cost b / k_p:
0.25 deg for a 0.5 deg/s bias).  Known errors: ``docs/SENSORS.md``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fes_msgs_py.fieldspec import described, range_problems
from fes_msgs_py.imu import SEGMENTS, ImuSample, inclination_from_gravity, mount_accelerations_m_s2
from fes_msgs_py.joints import joint_from_segment
from fes_msgs_py.shoulder import ShoulderState


@dataclass(frozen=True)
class FilterParams:
    """Gains of the per-segment complementary filter (module docstring)."""

    k_p_per_s: float = described(2.0, "complementary filter: accelerometer correction gain k_p [1/s] "
                                 "(crossover k_p / 2 pi)", lo=0.0, hi=100.0)
    k_i_per_s2: float = described(1.0, "complementary filter: gyro-bias gain k_i [1/s^2]", lo=0.0, hi=100.0)
    compensate_acceleration: bool = described(True, "subtract the mounting point's estimated acceleration "
                                              "(chain from the fixed ankle) from the accelerometer")

    def __post_init__(self) -> None:
        problems = range_problems(self)
        if problems:
            raise ValueError("; ".join(problems))


@dataclass(frozen=True)
class Estimate:
    """One estimate: segment angles theta [rad] and rates [rad/s], joint angles phi [rad] and
    rates [rad/s] (``fes_msgs_py/joints.py`` signs), the shoulder state, the gyro biases [rad/s]."""

    theta_rad: np.ndarray
    theta_dot_rad_s: np.ndarray
    joint_angle_rad: np.ndarray
    joint_rate_rad_s: np.ndarray
    shoulder: ShoulderState
    gyro_bias_rad_s: np.ndarray


def _wrap(a: float) -> float:
    return math.remainder(a, 2.0 * math.pi)


class SegmentAngleEstimator:
    """The complementary filters of the three segments, on a chain of lengths ``chain_m``
    (shank, thigh, hip -> shoulder [m]) with the IMUs at ``mount_m`` [m] along their segments."""

    def __init__(self, chain_m: tuple[float, float, float], mount_m: tuple[float, float, float],
                 gravity_m_s2: float, params: FilterParams | None = None) -> None:
        for name, values in (("chain_m", chain_m), ("mount_m", mount_m)):
            if len(values) != 3 or not all(math.isfinite(x) and x >= 0 for x in values):
                raise ValueError(f"{name} needs 3 finite lengths >= 0 [m], got {values!r}")
        if not (math.isfinite(gravity_m_s2) and gravity_m_s2 > 0):
            raise ValueError(f"gravity_m_s2 must be finite and > 0, got {gravity_m_s2!r}")
        self.chain_m = tuple(float(x) for x in chain_m)
        self.mount_m = tuple(float(x) for x in mount_m)
        self.gravity_m_s2 = float(gravity_m_s2)
        self.params = params or FilterParams()
        self.theta_rad = np.zeros(3)
        self.bias_rad_s = np.zeros(3)
        self._omega = np.zeros(3)
        self._last_ns: int | None = None

    def step(self, samples: tuple[ImuSample, ...], stamp_ns: int) -> Estimate:
        """Update with one sample of each IMU (SEGMENTS order) taken at stamp_ns [ns], which must
        be later than the previous one."""
        if tuple(s.segment for s in samples) != SEGMENTS:
            raise ValueError(f"samples must be one per segment in order {SEGMENTS}, "
                             f"got {tuple(s.segment for s in samples)}")
        gyro = np.array([s.angular_velocity_rad_s[1] for s in samples])
        f_s = np.array([(s.linear_acceleration_m_s2[0], s.linear_acceleration_m_s2[2]) for s in samples])
        if self._last_ns is None:
            self.theta_rad = np.array([inclination_from_gravity(fx, fz) for fx, fz in f_s])
            self._omega = gyro - self.bias_rad_s
        else:
            if stamp_ns <= self._last_ns:
                raise ValueError(f"stamp_ns {stamp_ns} must be after the previous sample's {self._last_ns}")
            self._update(gyro, f_s, (stamp_ns - self._last_ns) * 1e-9)
        self._last_ns = stamp_ns
        return self.estimate()

    def _update(self, gyro: np.ndarray, f_s: np.ndarray, dt_s: float) -> None:
        p = self.params
        omega = gyro - self.bias_rad_s
        alpha = (omega - self._omega) / dt_s
        theta = self.theta_rad + omega * dt_s
        acc = (mount_accelerations_m_s2(theta, omega, alpha, self.chain_m, self.mount_m)
               if p.compensate_acceleration else np.zeros((3, 2)))
        for i in range(3):
            s, c = math.sin(theta[i]), math.cos(theta[i])
            ax, az = acc[i]        # world X, Z = model x, y
            g_x = f_s[i, 0] - (c * ax - s * az)
            g_z = f_s[i, 1] - (s * ax + c * az)
            e = _wrap(inclination_from_gravity(g_x, g_z) - theta[i])
            theta[i] += p.k_p_per_s * dt_s * e
            self.bias_rad_s[i] -= p.k_i_per_s2 * dt_s * e
        self.theta_rad = theta
        self._omega = omega

    def estimate(self) -> Estimate:
        th, om = self.theta_rad.copy(), self._omega.copy()
        l1, l2, l3 = self.chain_m
        s, c = np.sin(th), np.cos(th)
        x = float(l1 * s[0] + l2 * s[1] + l3 * s[2])
        y = float(l1 * c[0] + l2 * c[1] + l3 * c[2])
        vx = float(l1 * c[0] * om[0] + l2 * c[1] * om[1] + l3 * c[2] * om[2])
        vy = float(-(l1 * s[0] * om[0] + l2 * s[1] * om[1] + l3 * s[2] * om[2]))
        shoulder = ShoulderState(x, y, float(_wrap(th[2])), vx, vy, float(om[2]))
        return Estimate(th, om, joint_from_segment(th), joint_from_segment(om), shoulder, self.bias_rad_s.copy())
