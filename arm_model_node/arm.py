"""Voluntary arm support: three fuzzy tracking controllers at the shoulder (paper Sec. II-B).

The patient tries to follow a learned shoulder trajectory. Three independent controllers, one
each for the horizontal shoulder position x, the vertical position y and the trunk inclination
theta3, share one normalised control plane (Table I, Fig. 3); normalisers adapt it to each
(MODEL.md "Voluntary arm support"). The arm sees no leg state, only the shoulder state.

Per controller: deviation = actual - desired; e = deviation / deviation normaliser;
v = velocity input / velocity normaliser; output = limit * plane(e, v). Positive deviation
(shoulder too far forward, too high, trunk leaning too far forward) gives a negative force or
moment; the plane's range [-1, 1] keeps every output within its limit for any finite input.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math

from arm_model_node.fuzzy import ControlPlane, default_plane
from arm_model_node.reference import DesiredShoulder, MinJerkReference, Reference
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState

#: Velocity inputs of the plane: "deviation_rate" = actual - desired velocity (MODEL.md
#: [assumed]); "plain" = the actual velocity, the paper's literal reading (Sec. II-B).
VELOCITY_INPUTS: tuple[str, ...] = ("deviation_rate", "plain")


@dataclass(frozen=True)
class ArmParams:
    """Limits (output normalisers) and input normalisers of the three arm controllers."""

    #: |F_sh^x| limit [N] (Sec. II-C, from [10], [13]).
    force_x_limit_n: float = 82.0
    #: |F_sh^y| limit [N] (Sec. II-C).
    force_y_limit_n: float = 330.0
    #: |M_sh| limit [N m] (Sec. II-C).
    moment_limit_nm: float = 78.0
    #: Shoulder x deviation that saturates the plane [m] (MODEL.md [assumed], to be tuned).
    x_deviation_norm_m: float = 0.15
    #: Shoulder y deviation that saturates the plane [m] (MODEL.md [assumed], to be tuned).
    y_deviation_norm_m: float = 0.05
    #: Trunk inclination deviation that saturates the plane [rad] (MODEL.md [assumed]).
    trunk_deviation_norm_rad: float = 0.5
    #: Shoulder x velocity normaliser [m/s] (MODEL.md [assumed]; range 0.10-0.30, 0.15 chosen by
    #: `fes-study pose`, docs/POSE.md: PDMR's COM stays within 10 cm of the heel).
    x_velocity_norm_m_s: float = 0.15
    #: Shoulder y velocity normaliser [m/s] (MODEL.md [assumed], to be tuned).
    y_velocity_norm_m_s: float = 0.5
    #: Trunk inclination rate normaliser [rad/s] (MODEL.md [assumed], to be tuned).
    trunk_velocity_norm_rad_s: float = 1.0
    #: Velocity input, one of VELOCITY_INPUTS (MODEL.md [assumed]: "deviation_rate").
    velocity_input: str = "deviation_rate"

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if field.name == "velocity_input":
                if value not in VELOCITY_INPUTS:
                    raise ValueError(f"ArmParams.velocity_input must be one of {VELOCITY_INPUTS}, "
                                     f"got {value!r}")
            elif (isinstance(value, bool) or not isinstance(value, (int, float))
                  or not math.isfinite(value) or value <= 0 or not math.isfinite(1.0 / value)):
                raise ValueError(f"ArmParams.{field.name} must be positive and finite (with a "
                                 f"finite reciprocal), got {value!r}")


class ArmModel:
    """The patient's voluntary arm support: ShoulderState at time t -> ShoulderLoad.

    params: limits and normalisers; reference: the learned trajectory (default: the synthetic
    minimum-jerk one of MODEL.md); plane: the normalised control plane (default: Table I's).
    Stateless: load() depends only on its arguments.
    """

    def __init__(self, params: ArmParams | None = None, reference: Reference | None = None,
                 plane: ControlPlane | None = None) -> None:
        self.params = params if params is not None else ArmParams()
        self.reference = reference if reference is not None else MinJerkReference()
        self.plane = plane if plane is not None else default_plane()
        p = self.params
        self._plain = p.velocity_input == "plain"
        # (1 / deviation normaliser, 1 / velocity normaliser, limit) per controller.
        self._x = (1.0 / p.x_deviation_norm_m, 1.0 / p.x_velocity_norm_m_s, p.force_x_limit_n)
        self._y = (1.0 / p.y_deviation_norm_m, 1.0 / p.y_velocity_norm_m_s, p.force_y_limit_n)
        self._trunk = (1.0 / p.trunk_deviation_norm_rad, 1.0 / p.trunk_velocity_norm_rad_s,
                       p.moment_limit_nm)

    def load(self, t_s: float, state: ShoulderState) -> ShoulderLoad:
        """Shoulder forces [N] and moment [N m] the arms apply at time t_s [s] (Sec. II-B).

        Raises ValueError for a non-finite t_s (ShoulderState rejects non-finite values).
        """
        return self.load_and_desired(t_s, state)[0]

    def load_and_desired(self, t_s: float, state: ShoulderState) -> tuple[ShoulderLoad, DesiredShoulder]:
        """load() and the desired shoulder state it tracked at t_s (one reference evaluation)."""
        if not math.isfinite(t_s):
            raise ValueError(f"ArmModel.load t_s must be finite, got {t_s!r}")
        d = self.reference.desired(t_s)
        plane = self.plane
        if self._plain:
            x_vel, y_vel, trunk_vel = state.x_dot_m_s, state.y_dot_m_s, state.trunk_dot_rad_s
        else:
            x_vel = state.x_dot_m_s - d.x_dot_m_s
            y_vel = state.y_dot_m_s - d.y_dot_m_s
            trunk_vel = state.trunk_dot_rad_s - d.trunk_dot_rad_s
        # Deviation = actual - desired; a difference of huge finite values may overflow to
        # +-inf, which the plane clips like any input beyond its normaliser.
        x_dev, x_vel_scale, x_limit = self._x
        y_dev, y_vel_scale, y_limit = self._y
        t_dev, t_vel_scale, t_limit = self._trunk
        return ShoulderLoad(
            force_x_n=x_limit * plane((state.x_m - d.x_m) * x_dev, x_vel * x_vel_scale),
            force_y_n=y_limit * plane((state.y_m - d.y_m) * y_dev, y_vel * y_vel_scale),
            moment_nm=t_limit * plane((state.trunk_rad - d.trunk_rad) * t_dev,
                                      trunk_vel * t_vel_scale)), d
