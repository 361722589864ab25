"""What an IMU on a body segment measures, and the frames it is expressed in (no ROS).

The model is planar (``fes_msgs_py/joints.py``: x anterior, y up, segment angles theta from the
vertical, + when the segment's upper end tilts forward).  IMU quantities use a REP 103 world
frame (X forward, Y left, Z up; the axes of ``fes_msgs_py.figure``'s ``ground`` frame, whose origin
on the floor does not matter for orientations) whose sagittal plane is X-Z:

    world X = model x (anterior),  world Z = model y (up),  world Y = left (out of the plane;
    the model's z = x cross y points to the right, so model z = -Y).

Segments (shank, thigh, trunk = HAT) run along the kinematic chain ankle -> knee -> hip ->
shoulder.  Each IMU's **sensor frame** is fixed to its segment: z along the segment from its
lower chain point (ankle, knee, hip) to the next (knee, hip, shoulder), y = world Y (left, the
axis the segment turns about), x = y cross z.  At theta = 0 (segment vertical) the sensor frame
is the world frame; at theta it is the world frame turned about +Y by theta (REP 103
right-handed: turning Z towards +X is positive about Y), so

* orientation (sensor -> world) = rotation about +Y by **+theta**: quaternion
  (x, y, z, w) = (0, sin(theta/2), 0, cos(theta/2));
* angular rate in the sensor frame = (0, +theta_dot, 0) [rad/s];
* specific force (what an accelerometer reads) f = a_P - g_vec with g_vec = (0, 0, -g) in the
  world frame, so f = +g Z at rest (the reaction to gravity), in the sensor frame
  f_s = R(theta)^T f_world = (cos th f_X - sin th f_Z, 0, sin th f_X + cos th f_Z) [m/s^2];
  at rest f_s = (-g sin th, 0, g cos th), hence theta = atan2(-f_s,x, f_s,z).

The mounting point P of a segment's IMU lies on the segment axis at ``mount_m`` from its lower
chain point; its acceleration includes the tangential (theta_ddot) and centripetal
(theta_dot^2) terms of every segment below it (the ankle is fixed: foot flat on the floor).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The three instrumented segments, in chain order (their absolute angles theta1..3).
SEGMENTS: tuple[str, ...] = ("shank", "thigh", "trunk")
def sensor_frame_id(segment: str) -> str:
    """The frame_id an IMU's readings are expressed in: ``imu_<segment>``."""
    if segment not in SEGMENTS:
        raise ValueError(f"segment must be one of {', '.join(SEGMENTS)}, got {segment!r}")
    return f"imu_{segment}"


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading at one instant (sensor_msgs/Imu's content, REP 103 frames above).

    orientation_xyzw: sensor -> world quaternion (x, y, z, w) [-]; angular_velocity_rad_s:
    (x, y, z) [rad/s] in the sensor frame; linear_acceleration_m_s2: specific force (x, y, z)
    [m/s^2] in the sensor frame (gravity reaction included, as an accelerometer reads it).
    """

    segment: str
    orientation_xyzw: tuple[float, float, float, float]
    angular_velocity_rad_s: tuple[float, float, float]
    linear_acceleration_m_s2: tuple[float, float, float]

    def __post_init__(self) -> None:
        sensor_frame_id(self.segment)
        for name in ("orientation_xyzw", "angular_velocity_rad_s", "linear_acceleration_m_s2"):
            values = getattr(self, name)
            n = 4 if name == "orientation_xyzw" else 3
            if len(values) != n or not all(math.isfinite(x) for x in values):
                raise ValueError(f"ImuSample.{name} needs {n} finite values, got {values!r}")


def pitch_quaternion(theta_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation about world +Y by theta [rad] (segment -> world)."""
    return (0.0, math.sin(theta_rad / 2.0), 0.0, math.cos(theta_rad / 2.0))


def pitch_from_quaternion(q_xyzw: Sequence[float]) -> float:
    """The pitch about +Y [rad] of a quaternion (x, y, z, w), in [-pi, pi] (out-of-plane parts
    ignored: the sagittal model has none)."""
    x, y, z, w = q_xyzw
    return math.atan2(2.0 * (w * y - z * x), 1.0 - 2.0 * (x * x + y * y))


def mount_accelerations_m_s2(theta_rad: ArrayLike, theta_dot_rad_s: ArrayLike, theta_ddot_rad_s2: ArrayLike,
                             lengths_m: ArrayLike, mount_m: ArrayLike) -> NDArray[np.float64]:
    """Acceleration (x anterior, y up) [m/s^2] of each segment's mounting point, shape (3, 2).

    The point of segment i lies at mount_m[i] along it from its lower chain point; the chain
    point after segment k is sum of lengths_m[k] u(theta_k), u = (sin, cos), so every length l
    on a segment turning at theta contributes l (theta_ddot (cos, -sin) - theta_dot^2 (sin, cos)).
    """
    th = np.asarray(theta_rad, dtype=np.float64)
    om = np.asarray(theta_dot_rad_s, dtype=np.float64)
    al = np.asarray(theta_ddot_rad_s2, dtype=np.float64)
    s, c = np.sin(th), np.cos(th)
    unit = np.stack([al * c - om * om * s, -al * s - om * om * c], axis=1)   # per metre of segment
    below = np.cumsum(np.asarray(lengths_m, dtype=np.float64)[:, None] * unit, axis=0)
    base = np.vstack([np.zeros((1, 2)), below[:-1]])                  # lower chain point of each
    return base + np.asarray(mount_m, dtype=np.float64)[:, None] * unit


def specific_force_sensor(theta_rad: float, accel_xy_m_s2: Sequence[float], gravity_m_s2: float
                          ) -> tuple[float, float, float]:
    """What the accelerometer of a segment at theta reads [m/s^2], sensor frame (x, y, z):
    f = a - g_vec in the world frame (X = model x, Z = model y), rotated by R(theta)^T."""
    f_x, f_z = float(accel_xy_m_s2[0]), float(accel_xy_m_s2[1]) + gravity_m_s2
    s, c = math.sin(theta_rad), math.cos(theta_rad)
    return (c * f_x - s * f_z, 0.0, s * f_x + c * f_z)


def inclination_from_gravity(f_x_m_s2: float, f_z_m_s2: float) -> float:
    """theta [rad] of a segment whose accelerometer's gravity reaction is (f_x, ., f_z) in the
    sensor frame: atan2(-f_x, f_z) (exact at rest; segment acceleration disturbs it)."""
    return math.atan2(-f_x_m_s2, f_z_m_s2)
