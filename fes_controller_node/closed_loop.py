"""The patient-driven strategies CHRELMS and PDMR (paper Sec. III, Fig. 6).

Both map what the sensors give to joint moments the legs should produce, then use the inverse
muscle model of `inverse.py` (LP, calcium inversion, inverse recruitment at 30 Hz).

* `Chrelms` (Donaldson & Yu [5], Fig. 6a): balancing-moment calculator M_hat = T^-T (J_S^T F_sh
  + [0, 0, M_sh]), the joint moments equivalent to the measured shoulder loads ("moment
  deficits", Fig. 9), then H(z) (1 by default; "integrator": M_d[k] = M_d[k-1] + K_I dt M_hat[k],
  the paper's wind-up finding), then the inverse *muscle* model.  No reference, no passive terms.
  With H(z) = 1 this is a unity-gain load-sharing loop (the muscles produce the moments the
  arms supply now, so arms and legs share the load at the fixed point; MODEL.md "Findings").
  `loop_gain` K (H(z) = K, default 1: the paper's structure) is offered as a documented
  variation, never as the default.
* `Pdmr` (Fig. 6b): measured theta, theta_dot into the inverse *dynamic* model with desired
  accelerations zero (maintain the movement the patient started); option `hold_when_standing`
  sets the desired rates to zero once the hip is above 93 % of its upright height (latched),
  as the paper recommends.

Both run their per-tick arithmetic compiled by default (`kernels.py`, numba, bit-identical to
the Python below); `compiled=False` picks the Python implementation, the test oracle.
"""
from __future__ import annotations

import math

import numpy as np

from fes_controller_node.inverse import InverseModel, InverseParams
from fes_controller_node.kernels import CompiledInverse
from fes_controller_node.strategy import H_CHOICES, Measurement, Stimulation
from fes_plant_node.params import PlantParams
from fes_plant_node.segments import point


class _InverseStrategy:
    def __init__(self, plant_params: PlantParams | None, rate_hz: float, compiled: bool) -> None:
        self.model = InverseModel(plant_params, InverseParams(rate_hz=rate_hz))
        self.dt_s = 1.0 / rate_hz
        #: the compiled tick (kernels.py), or None for the Python oracle
        self.compiled = CompiledInverse(self.model) if compiled else None

    def _stimulation(self, m: Measurement, active: np.ndarray, debug: dict) -> Stimulation:
        lp = self.model.activations(m.joint_angle_rad, m.joint_rate_rad_s, active)
        pw = self.model.stimulate(lp.activation)
        f = np.where(pw > 0, self.model.inverse.frequency_hz, 0.0)
        debug.update(activation=lp.activation, residual_nm=lp.residual_nm, feasible=lp.feasible)
        return Stimulation(pw, f, debug)


class Chrelms(_InverseStrategy):
    name = "chrelms"
    uses_handle_load = True

    def __init__(self, plant_params: PlantParams | None = None, rate_hz: float = 100.0,
                 h: str = "one", integrator_gain_per_s: float = 2.0, loop_gain: float = 1.0,
                 compiled: bool = True) -> None:
        if not (math.isfinite(loop_gain) and loop_gain > 0):
            raise ValueError(f"CHRELMS loop_gain must be finite and > 0, got {loop_gain!r}")
        if h not in H_CHOICES:
            raise ValueError(f"CHRELMS h must be one of {H_CHOICES}, got {h!r}")
        if not (math.isfinite(integrator_gain_per_s) and integrator_gain_per_s > 0):
            raise ValueError(f"integrator_gain_per_s must be > 0 [1/s], got {integrator_gain_per_s!r}")
        super().__init__(plant_params, rate_hz, compiled)
        self.h = h
        self.gain = integrator_gain_per_s
        self.loop_gain = float(loop_gain)
        self.integral_nm = np.zeros(3)

    def command(self, m: Measurement) -> Stimulation:
        if self.compiled is not None:
            return self.compiled.chrelms(m, self.h == "integrator", self.gain * self.dt_s, self.loop_gain,
                                         self.integral_nm)
        seg = self.model.segments
        th, om = m.theta_rad, m.theta_dot_rad_s
        deficit = seg.shoulder_equivalent_moments(th, m.handle.force_x_n, m.handle.force_y_n, m.handle.moment_nm)
        if self.h == "integrator":
            self.integral_nm = self.integral_nm + self.gain * self.dt_s * deficit
            wanted = self.loop_gain * self.integral_nm
        else:
            wanted = self.loop_gain * deficit
        f_gr = seg.ground_reaction(th, om, np.zeros(3), seg.seat(th, om))
        passive_ankle = self.model.passive_moments(m.joint_angle_rad, m.joint_rate_rad_s)[0]
        wanted = self.model.truncate_ankle(wanted, passive_ankle, f_gr)          # (A14)
        return self._stimulation(m, wanted, {"moment_deficit_nm": deficit, "requested_moment_nm": wanted})


class Pdmr(_InverseStrategy):
    name = "pdmr"
    uses_handle_load = False                 # PDMR does not know the arm loads (Fig. 6b)

    def __init__(self, plant_params: PlantParams | None = None, rate_hz: float = 100.0,
                 hold_when_standing: bool = False, standing_hip_fraction: float = 0.93,
                 compiled: bool = True) -> None:
        if not 0 < standing_hip_fraction <= 1:
            raise ValueError(f"standing_hip_fraction must be in (0, 1], got {standing_hip_fraction!r}")
        super().__init__(plant_params, rate_hz, compiled)
        self.hold_when_standing = bool(hold_when_standing)
        seg = self.model.params.segments
        self.standing_hip_y_m = standing_hip_fraction * (seg.length_m[0] + seg.length_m[1])
        self.standing = False

    def command(self, m: Measurement) -> Stimulation:
        if self.compiled is not None:
            stim, self.standing = self.compiled.pdmr(m, self.standing, self.hold_when_standing,
                                                     self.standing_hip_y_m)
            return stim
        seg = self.model.segments
        th = m.theta_rad
        hip_y = point(th, seg.lengths, 2)[1]
        self.standing = self.standing or (self.hold_when_standing and hip_y >= self.standing_hip_y_m)
        om = np.zeros(3) if self.standing else m.theta_dot_rad_s
        phid = (0.0, 0.0, 0.0) if self.standing else m.joint_rate_rad_s
        moments, f_seat = seg.computed_torque(th, om, np.zeros(3))        # thdd_d = 0
        f_gr = seg.ground_reaction(th, om, np.zeros(3), f_seat)
        active = self.model.active_moments(m.joint_angle_rad, phid, moments, f_gr)
        return self._stimulation(m, active, {"required_moment_nm": active, "standing": self.standing})
