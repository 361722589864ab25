"""The plant's input/output vocabulary, shared by every core package (no ROS here).

Sign conventions (drawn once; see ../shared/spec/MODEL.md "Frames, angles, signs"):

    y (up)
    ^            S  shoulder
    |           /   HAT: theta3 from vertical, + when the shoulder tilts forward (+x)
    |          H    hip (seat contact point)
    |   thigh /     theta2 from vertical (knee -> hip), seated = -90 deg
    |        K      knee
    |  shank |      theta1 from vertical (ankle -> knee), + when the knee is forward
    +--------A------> x (anterior)     A = ankle = origin, foot flat and fixed

* Absolute segment angles theta [rad]; joint angles phi = T theta [rad]:
  ankle phi_A = -theta1 (+ plantarflexion), knee phi_K = theta1 - theta2 (+ flexion),
  hip phi_H = theta2 - theta3 (+ extension).  Upright standing is phi = 0; seated
  upright is (0, +90 deg, -90 deg).
* Joint moments [N m] are positive in the same directions as the joint angles.
* Shoulder load: F_x [N] > 0 pushes the shoulder forward, F_y [N] > 0 lifts it,
  M [N m] > 0 turns the HAT towards +theta3 (leaning forward).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

#: The five electrode channels of one leg, in the order every array uses (MODEL.md, "Electrodes").
CHANNELS: tuple[str, ...] = ("gluteal", "quadriceps", "hamstrings", "triceps_surae", "tibialis")
N_CHANNELS = len(CHANNELS)

#: Joint names in the order of every joint array (ankle, knee, hip).
JOINTS: tuple[str, ...] = ("ankle", "knee", "hip")


def _require_finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


@dataclass(frozen=True)
class ShoulderLoad:
    """Forces and moment the arms apply at the shoulder (half body, paper Fig. 1)."""

    force_x_n: float = 0.0
    force_y_n: float = 0.0
    moment_nm: float = 0.0

    def __post_init__(self) -> None:
        _require_finite("ShoulderLoad", force_x_n=self.force_x_n, force_y_n=self.force_y_n,
                        moment_nm=self.moment_nm)


@dataclass(frozen=True)
class ShoulderState:
    """What the patient's upper body senses: shoulder position and trunk inclination.

    x_m, y_m: shoulder joint position [m] in the ankle frame; trunk_rad: theta3 [rad]
    (+ leaning forward); *_dot: their time derivatives [m/s], [rad/s].
    """

    x_m: float
    y_m: float
    trunk_rad: float
    x_dot_m_s: float = 0.0
    y_dot_m_s: float = 0.0
    trunk_dot_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _require_finite("ShoulderState", x_m=self.x_m, y_m=self.y_m, trunk_rad=self.trunk_rad,
                        x_dot_m_s=self.x_dot_m_s, y_dot_m_s=self.y_dot_m_s,
                        trunk_dot_rad_s=self.trunk_dot_rad_s)
