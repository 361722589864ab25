"""The patient-driven strategies CHRELMS and PDMR (paper Sec. III, Fig. 6).

Both map what the sensors give to joint moments the legs should produce, then use the inverse
muscle model of `inverse.py` (LP, calcium inversion, inverse recruitment at 30 Hz).

* `Chrelms` (Donaldson & Yu [5], Fig. 6a): balancing-moment calculator M_hat = T^-T (J_S^T F_sh
  + [0, 0, M_sh]), the joint moments equivalent to the measured shoulder loads ("moment
  deficits", Fig. 9), then H(z), then the inverse *muscle* model.  No reference, no passive
  terms.  H(z) is a small family, each times the loop gain K (default 1, the paper's):
  "one" (H = 1, the default), "integrator" (h[k] = h[k-1] + K_I T M_hat[k], the paper's
  wind-up finding), "lowpass" (h[k] = h[k-1] + (1 - exp(-T/tau_H)) (M_hat[k] - h[k-1])).
  Two readings of Fig. 6(a) (`structure`, MODEL.md "Strategies"):

  - "deficit" (default): M_d = M_est + K H M_hat, M_hat what the legs still lack on top of what
    the muscles already give; M_est = A(phi, phi_dot) a_est, the moments of the controller's
    own last commanded LP activations a_est through the inverse muscle model (A6-A10) at the
    measured state (never plant internals).  a_est is those activations through a first-order
    low-pass, a_est[k] = a_est[k-1] + (1 - exp(-T/tau_est)) (a[k] - a_est[k-1]),
    tau_est = `estimate_lowpass_s` (0: the last activations as commanded): without it the LP
    jumps between vertices in standing (docs/STRATEGIES.md, measured effect).
  - "proportional": M_d = K H M_hat: a unity-gain load-sharing loop (the muscles produce the
    moments the arms supply now, so arms and legs share the load at the fixed point; MODEL.md
    "Findings"), kept as a documented variation.
* `Pdmr` (Fig. 6b): measured theta, theta_dot into the inverse *dynamic* model with desired
  accelerations zero (maintain the movement the patient started); option `hold_when_standing`
  (the standing switch) sets the desired rates to zero once the hip is above
  `standing_hip_fraction` (default 93 %) of its upright height (latched), as the paper
  recommends; both are options `fes-tune` searches (docs/TUNE.md).

Both run their per-tick arithmetic compiled by default (`kernels.py`, numba, bit-identical to
the Python below); `compiled=False` picks the Python implementation, the test oracle.
"""
from __future__ import annotations

import math

import numpy as np

from fes_controller_node.inverse import InverseModel, InverseParams
from fes_controller_node.kernels import CompiledInverse
from fes_controller_node.strategy import H_CHOICES, STRUCTURES, Measurement, Stimulation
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


def _lowpass_coefficient(tau_s: float, dt_s: float) -> float:
    """1 - exp(-T / tau) of a first-order low-pass at tick T [s]; 1 (no filter) for tau = 0."""
    return 1.0 if tau_s == 0 else 1.0 - math.exp(-dt_s / tau_s)


class Chrelms(_InverseStrategy):
    name = "chrelms"
    uses_handle_load = True

    def __init__(self, plant_params: PlantParams | None = None, rate_hz: float = 100.0,
                 h: str = "one", integrator_gain_per_s: float = 2.0, loop_gain: float = 1.0,
                 structure: str = "deficit", estimate_lowpass_s: float = 0.1, h_lowpass_s: float = 0.1,
                 compiled: bool = True) -> None:
        if not (math.isfinite(loop_gain) and loop_gain > 0):
            raise ValueError(f"CHRELMS loop_gain must be finite and > 0, got {loop_gain!r}")
        if h not in H_CHOICES:
            raise ValueError(f"CHRELMS h must be one of {H_CHOICES}, got {h!r}")
        if structure not in STRUCTURES:
            raise ValueError(f"CHRELMS structure must be one of {STRUCTURES}, got {structure!r}")
        if not (math.isfinite(integrator_gain_per_s) and integrator_gain_per_s > 0):
            raise ValueError(f"integrator_gain_per_s must be > 0 [1/s], got {integrator_gain_per_s!r}")
        if not (math.isfinite(estimate_lowpass_s) and estimate_lowpass_s >= 0):
            raise ValueError(f"estimate_lowpass_s must be finite and >= 0 [s], got {estimate_lowpass_s!r}")
        if not (math.isfinite(h_lowpass_s) and h_lowpass_s > 0):
            raise ValueError(f"h_lowpass_s must be finite and > 0 [s], got {h_lowpass_s!r}")
        super().__init__(plant_params, rate_hz, compiled)
        self.h = h
        self.structure = structure
        self.gain = integrator_gain_per_s
        self.loop_gain = float(loop_gain)
        #: H(z)'s per-tick coefficient: K_I T (integrator) or the low-pass's 1 - exp(-T/tau_H)
        self.h_coefficient = (self.gain * self.dt_s if h == "integrator"
                              else _lowpass_coefficient(h_lowpass_s, self.dt_s))
        #: H(z)'s state [N m] (integral or low-passed M_hat; unused for h = one)
        self.integral_nm = np.zeros(3)
        #: 1 - exp(-T / tau_est) of the activation estimate's low-pass (deficit structure)
        self.estimate_coefficient = _lowpass_coefficient(estimate_lowpass_s, self.dt_s)
        #: a_est: the low-passed last commanded LP activations [-] per channel
        self.activation_estimate = np.zeros(len(self.model.muscles.groups))

    def command(self, m: Measurement) -> Stimulation:
        deficit_structure = self.structure == "deficit"
        if self.compiled is not None:
            return self.compiled.chrelms(m, H_CHOICES.index(self.h), self.h_coefficient, self.loop_gain,
                                         self.integral_nm, deficit_structure, self.estimate_coefficient,
                                         self.activation_estimate)
        seg = self.model.segments
        th, om = m.theta_rad, m.theta_dot_rad_s
        deficit = seg.shoulder_equivalent_moments(th, m.handle.force_x_n, m.handle.force_y_n, m.handle.moment_nm)
        if self.h == "integrator":
            self.integral_nm = self.integral_nm + self.h_coefficient * deficit
            wanted = self.loop_gain * self.integral_nm
        elif self.h == "lowpass":
            self.integral_nm = self.integral_nm + self.h_coefficient * (deficit - self.integral_nm)
            wanted = self.loop_gain * self.integral_nm
        else:
            wanted = self.loop_gain * deficit
        debug = {"moment_deficit_nm": deficit}
        if deficit_structure:                           # M_d = M_est + K H M_hat
            A = self.model.muscles.moment_matrix(m.joint_angle_rad, m.joint_rate_rad_s)
            estimate = np.zeros(3)
            for j in range(3):                          # the kernel's summation order
                acc = 0.0
                for c in range(A.shape[1]):
                    acc += A[j, c] * self.activation_estimate[c]
                estimate[j] = acc
            wanted = estimate + wanted
            debug["estimated_moment_nm"] = estimate
        f_gr = seg.ground_reaction(th, om, np.zeros(3), seg.seat(th, om))
        passive_ankle = self.model.passive_moments(m.joint_angle_rad, m.joint_rate_rad_s)[0]
        wanted = self.model.truncate_ankle(wanted, passive_ankle, f_gr)          # (A14)
        debug["requested_moment_nm"] = wanted
        stim = self._stimulation(m, wanted, debug)
        if deficit_structure:
            a = stim.debug["activation"]
            k = self.estimate_coefficient
            self.activation_estimate = (a.copy() if k == 1.0
                                        else self.activation_estimate + k * (a - self.activation_estimate))
        return stim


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
