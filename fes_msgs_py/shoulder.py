"""What passes between the patient's trunk and arms: shoulder load and shoulder state (no ROS).

Signs: ``fes_msgs_py.joints`` (load F_x > 0 pushes the shoulder forward, F_y > 0 lifts it,
M > 0 turns the HAT towards +theta3).
"""
from __future__ import annotations

from dataclasses import dataclass
import math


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
        if not (math.isfinite(self.force_x_n) and math.isfinite(self.force_y_n) and math.isfinite(self.moment_nm)):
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
        if not all(map(math.isfinite, (self.x_m, self.y_m, self.trunk_rad, self.x_dot_m_s, self.y_dot_m_s,
                                       self.trunk_dot_rad_s))):
            _require_finite("ShoulderState", x_m=self.x_m, y_m=self.y_m, trunk_rad=self.trunk_rad,
                            x_dot_m_s=self.x_dot_m_s, y_dot_m_s=self.y_dot_m_s,
                            trunk_dot_rad_s=self.trunk_dot_rad_s)
