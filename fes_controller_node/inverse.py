"""Inverse dynamic model (paper Sec. II-D; MODEL.md "Inverse dynamic model").

From a measured state (segment angles theta [rad], rates [rad/s]) and desired accelerations,
or directly from required joint moments, to pulse widths [µs] at f = 30 Hz:

1. computed torque on the segment model: Q = M(theta) thdd_d - (Q_gravity - h) - J_H^T F_seat,
   with the seat reaction the direct model gives at the measured posture (anchor under the
   hip: no horizontal spring tension; MODEL.md [assumed]); joint moments M = T^-T Q;
2. minus the passive elastic (A12) and viscous (A11) moments -> required active moments;
3. the ankle moment truncated so that the total ankle moment keeps the COP under the foot
   (A14), with the ground reaction the model predicts when the legs carry the body alone;
4. distributed over the five channels by the LP of `lp.py` (minimum total activation; the
   least-violation solution when the moments cannot be met), with moment arms (A10), f_fl (A6)
   and f_fv (A7) at the measured state, no fatigue;
5. the second-order calcium dynamics inverted with a second-order low-pass (it is improper):
   u = (1 + T_Ca s)^2 / (1 + T_lp s)^2 a_d, discretised exactly for a held input;
6. f = 30 Hz and the piecewise-linear inverse recruitment: threshold, ramp, saturation.

No time delay and no fatigue inside, as in the paper.  Its parameters (`PlantParams`) may
differ from the plant's (robustness study).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fes_controller_node.lp import distribute_moments
from fes_controller_node.small_linalg import calcium_update, matvec, matvec_t
from fes_plant_node import layout as L, solution_cache
from fes_plant_node.dynamics import exp_sin_terms
from fes_msgs_py.channels import N_CHANNELS
from fes_stimulator.limits import PULSE_WIDTH_CEILING_US
from fes_plant_node.muscle import frequency_activation, moment_arm, muscle_force, muscle_state, recruitment
from fes_plant_node.params import GROUP_CHANNEL, PlantParams
from fes_plant_node.passive import elastic_moments, viscous_moments
from fes_plant_node.seat import seat_force
from fes_plant_node.segments import bias_and_gravity, inertia_coefficients, mass_matrix, point

#: T^T of phi = T theta (fes_msgs_py/joints.py): generalised forces Q = T^T M.
T_MATRIX = np.array([[-1.0, 0.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, -1.0]])


@dataclass(frozen=True)
class InverseParams:
    """Settings of the inverse model that are not plant parameters."""

    frequency_hz: float = 30.0          # Sec. II-D: constant stimulation frequency
    pulse_width_max_us: float = 487.0   # [µs] top of the inverse ramp (d_sat; device max 500)
    lowpass_s: float = 0.02             # [s] T_lp of the calcium inversion [assumed]
    rate_hz: float = 100.0              # [Hz] control rate (discretisation of the inversion)

    def __post_init__(self) -> None:
        for name in ("frequency_hz", "pulse_width_max_us", "lowpass_s", "rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"InverseParams.{name} must be finite and > 0, got {v!r}")
        if self.pulse_width_max_us > PULSE_WIDTH_CEILING_US:
            raise ValueError(f"InverseParams.pulse_width_max_us must be <= {PULSE_WIDTH_CEILING_US:g} us, got {self.pulse_width_max_us}")


def joint_moments_from_generalised(q: np.ndarray) -> np.ndarray:
    """M with T^T M = Q (ankle, knee, hip) [N m]."""
    return np.linalg.solve(T_MATRIX.T, q)


class SegmentModel:
    """The segment and seat part of the direct model, evaluated at a measured state."""

    def __init__(self, params: PlantParams) -> None:
        self.params = params
        self.pv, self.mus, self.ma, self.gch = L.pack(params)
        self.a = np.zeros((3, 3))
        self.b = np.zeros(3)
        inertia_coefficients(self.pv, self.a, self.b)
        s = params.segments
        self.lengths = np.array([s.length_m[0], s.length_m[1], s.shoulder_m])
        self.weight_n = sum(s.mass_kg) * s.gravity_m_s2

    def jacobian(self, th: np.ndarray, n: int) -> np.ndarray:
        """2 x 3 Jacobian of the chain point after n segments (2 hip, 3 shoulder)."""
        jac = np.zeros((2, 3))
        for k in range(n):
            jac[:, k] = self.lengths[k] * np.array([math.cos(th[k]), -math.sin(th[k])])
        return jac

    def seat(self, th: np.ndarray, om: np.ndarray) -> np.ndarray:
        """Seat force on the hip (x, y) [N] at the measured state, anchor under the hip."""
        jac = self.jacobian(th, 2)
        xh, yh = point(th, self.lengths, 2)
        vx, vy = matvec(jac, om)
        fx, fy = seat_force(xh, yh, vx, vy, xh, self.pv)[:2]
        return np.array([fx, fy])

    def computed_torque(self, th: np.ndarray, om: np.ndarray, thdd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(joint moments [N m] that give thdd without arm loads, seat force [N])."""
        mm = np.zeros((3, 3))
        mass_matrix(th, self.a, mm)
        bias = np.array(bias_and_gravity(tuple(math.sin(t) for t in th), tuple(math.cos(t) for t in th), tuple(om), self.a, self.b,
                                         self.pv[L.P_G]))
        f_seat = self.seat(th, om)
        q = matvec(mm, thdd) - bias - matvec_t(self.jacobian(th, 2), f_seat)
        return joint_moments_from_generalised(q), f_seat

    def ground_reaction(self, th: np.ndarray, om: np.ndarray, thdd: np.ndarray, f_seat: np.ndarray) -> np.ndarray:
        """Ground reaction (x, y) [N] when the legs carry the body alone (no arm load)."""
        pv = self.pv
        d = (pv[L.P_D1], pv[L.P_D2], pv[L.P_D3])
        m = (pv[L.P_M1], pv[L.P_M2], pv[L.P_M3])
        f = np.zeros(2)
        for i in range(3):
            acc = np.zeros(2)
            for k in range(i + 1):
                r = d[i] if k == i else self.lengths[k]
                s, c = math.sin(th[k]), math.cos(th[k])
                acc += r * np.array([c * thdd[k] - s * om[k] ** 2, -s * thdd[k] - c * om[k] ** 2])
            f += m[i] * (acc + np.array([0.0, pv[L.P_G]]))
        return f - f_seat

    def cop_interval(self, f_ground: np.ndarray) -> tuple[float, float]:
        """Total ankle moment range [N m] keeping the COP under the foot, (A14) (see dynamics.py)."""
        pv = self.pv
        fx, fy = f_ground
        fy = max(fy, 0.0)
        return pv[L.P_HANKLE] * fx - pv[L.P_HEEL] * fy, pv[L.P_HANKLE] * fx + pv[L.P_TOES] * fy

    def shoulder_equivalent_moments(self, th: np.ndarray, fx: float, fy: float, m_sh: float) -> np.ndarray:
        """Joint moments [N m] equivalent to the shoulder load (balancing-moment calculator)."""
        q = matvec_t(self.jacobian(th, 3), np.array([fx, fy])) + np.array([0.0, 0.0, m_sh])
        return joint_moments_from_generalised(q)


class MuscleModel:
    """Activation -> moment map of the five channels at a state (no fatigue), and its inverse."""

    def __init__(self, params: PlantParams, inverse: InverseParams) -> None:
        self.pv, self.mus, self.ma, _ = L.pack(params)
        self.inverse = inverse
        self.groups = [[i for i, c in enumerate(GROUP_CHANNEL) if c == ch] for ch in range(N_CHANNELS)]
        self.af = frequency_activation(inverse.frequency_hz, self.pv)
        self.upper = np.array([recruitment(inverse.pulse_width_max_us, self.pv) * self.af] * N_CHANNELS)
        self.d_thr = params.activation.d_thr_us
        self.d_sat = params.activation.d_sat_us

    def moment_matrix(self, phi, phid) -> np.ndarray:
        """A (3 x 5) [N m]: joint moments of each channel at activation 1, (A6)-(A10)."""
        es, es_int = exp_sin_terms(phi, self.ma)
        A = np.zeros((3, N_CHANNELS))
        for ch, groups in enumerate(self.groups):
            for i in groups:
                length, vel = muscle_state(i, phi, phid, es, es_int, self.mus, self.ma)
                force = muscle_force(i, 1.0, length, vel, self.mus, self.pv)
                for j in range(3):
                    A[j, ch] += force * moment_arm(self.ma, i, j, phi[j], es[j])
        return A

    def pulse_width(self, drive: np.ndarray) -> np.ndarray:
        """Piecewise-linear inverse recruitment at f: drive a_r a_f -> pulse width [µs]."""
        ar = np.clip(drive / self.af, 0.0, 1.0)
        pw = np.where(ar > 0, self.d_thr + ar * (self.d_sat - self.d_thr), 0.0)
        return np.minimum(pw, self.inverse.pulse_width_max_us)


def _expm(m: np.ndarray) -> np.ndarray:
    """scipy.linalg.expm(m), from the solution cache when computed before (no scipy import)."""
    def compute() -> np.ndarray:
        from scipy.linalg import expm     # here: a cached matrix needs no scipy (0.3-1 s of imports)
        return expm(m)

    return solution_cache.cached(solution_cache.problem_key("expm", m), compute)


class CalciumInverse:
    """u = (1 + T s)^2 / (1 + T_lp s)^2 a_d per channel, exact ZOH discretisation."""

    def __init__(self, t_ca_s: np.ndarray, lowpass_s: float, dt_s: float) -> None:
        self.t_ca = np.asarray(t_ca_s, dtype=float)
        tl = lowpass_s
        a_c = np.array([[-1 / tl, 0.0], [1 / tl, -1 / tl]])
        b_c = np.array([1 / tl, 0.0])
        big = np.zeros((3, 3))
        big[:2, :2], big[:2, 2] = a_c * dt_s, b_c * dt_s
        e = _expm(big)
        self.ad, self.bd = e[:2, :2], e[:2, 2]
        self.tl = tl
        self.state = np.zeros((2, len(self.t_ca)))

    def step(self, a_desired: np.ndarray) -> np.ndarray:
        """Advance one tick with a_desired held; return the calcium input u for this tick."""
        y1, y2 = self.state
        y2d = (y1 - y2) / self.tl
        y1d = (a_desired - y1) / self.tl
        y2dd = (y1d - y2d) / self.tl
        u = y2 + 2 * self.t_ca * y2d + self.t_ca ** 2 * y2dd
        calcium_update(self.ad, self.bd, self.state, np.asarray(a_desired, dtype=float))
        return u


class InverseModel:
    """Required moments -> pulse widths [µs]; one instance per run (the inversion has state)."""

    def __init__(self, params: PlantParams | None = None, inverse: InverseParams | None = None) -> None:
        self.params = params or PlantParams()
        self.inverse = inverse or InverseParams()
        self.segments = SegmentModel(self.params)
        self.muscles = MuscleModel(self.params, self.inverse)
        self.calcium = CalciumInverse(self._channel_t_ca(), self.inverse.lowpass_s, 1.0 / self.inverse.rate_hz)

    def _channel_t_ca(self) -> np.ndarray:
        """T_Ca of each channel's strongest group (Table II): one PT2 per channel."""
        mus = self.muscles.mus
        return np.array([mus[max(g, key=lambda i: mus[i, L.M_FMAX]), L.M_TCA] for g in self.muscles.groups])

    def passive_moments(self, phi, phid) -> np.ndarray:
        """Passive elastic (A12) plus viscous (A11) joint moments [N m] at the measured state."""
        pv = self.segments.pv
        return np.array(elastic_moments(phi, pv)) + np.array(viscous_moments(phid, pv))

    def truncate_ankle(self, active: np.ndarray, passive_ankle_nm: float, f_ground: np.ndarray) -> np.ndarray:
        """active with its ankle moment limited so that the total ankle moment (active +
        passive) keeps the COP under the foot, (A14)."""
        lo, hi = self.segments.cop_interval(f_ground)
        active = active.copy()
        active[0] = min(max(active[0], lo - passive_ankle_nm), hi - passive_ankle_nm)
        return active

    def active_moments(self, phi, phid, joint_moments: np.ndarray, f_ground: np.ndarray) -> np.ndarray:
        """Required active moments: minus passive (A11, A12), ankle truncated to (A14)."""
        passive = self.passive_moments(phi, phid)
        return self.truncate_ankle(joint_moments - passive, passive[0], f_ground)

    def activations(self, phi, phid, active: np.ndarray):
        """LP distribution over the channels (lp.py) at the measured state."""
        A = self.muscles.moment_matrix(phi, phid)
        return distribute_moments(A, active, upper_bound=self.muscles.upper)

    def stimulate(self, activation: np.ndarray) -> np.ndarray:
        """Calcium inversion and inverse recruitment of one tick -> pulse widths [µs]."""
        drive = np.clip(self.calcium.step(activation), 0.0, self.muscles.upper)
        return self.muscles.pulse_width(drive)
