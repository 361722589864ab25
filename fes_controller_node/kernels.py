"""Compiled controller tick: the inverse model (Sec. II-D) and the per-tick arithmetic of PDMR
and CHRELMS (Sec. III, Fig. 6) as numba kernels, like the plant.

`inverse.py` and `closed_loop.py` hold the same computation in Python; they are the test
oracle (`tests/test_kernels.py`: the two agree bit for bit).  The kernels reuse the plant's own
kernels (`muscle_state`, `moment_arm`, `muscle_force`, `exp_sin_terms`, `seat_force`,
`bias_and_gravity`, `mass_matrix`, `elastic_moments`, `viscous_moments`, the chain points)
and the LP's compiled core (`lp._solve_core`), and write every result into one preallocated
output vector (layout `O_*` below), so a tick creates no Python objects until the boundary
(`CompiledInverse`), which builds the `Stimulation` and its debug dict once per tick.

Angles and rates in the kernels follow fes_msgs_py/joints.py: joint angles phi [rad]
(ankle, knee, hip), segment angles theta = T^-1 phi [rad]; moments [N m]; forces [N].
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from fes_controller_node.small_linalg import calcium_update, matvec, matvec_t
from fes_controller_node.lp import FEAS_RTOL, _check, _solve_core, distribute_moments
from fes_controller_node.strategy import Stimulation
from fes_plant_node import layout as L
from fes_plant_node.dynamics import exp_sin_terms
from fes_msgs_py.channels import N_CHANNELS
from fes_plant_node.muscle import moment_arm, muscle_force, muscle_state
from fes_plant_node.passive import elastic_moments, viscous_moments
from fes_plant_node.seat import seat_force
from fes_plant_node.segments import bias_and_gravity, mass_matrix, point

# --- output vector of one tick ----------------------------------------------------------------
O_PW = 0          # pulse width per channel [µs]
O_F = 5           # frequency per channel [Hz] (0 = off)
O_ACT = 10        # LP activation per channel [-]
O_RES = 15        # LP residual A a - b per joint [N m]
O_FEAS = 18       # 1 when the LP met the moments
O_REQ = 19        # moments handed to the LP (ankle truncated, (A14)) [N m]
O_DEF = 22        # CHRELMS: moment deficit M_hat per joint [N m]
O_EST = 25        # CHRELMS deficit structure: M_est = A a_est per joint [N m]
N_OUT = 28

# --- constants of the inverse model (vector `ctl`) ---------------------------------------------
C_AF, C_DTHR, C_DSAT, C_PWMAX, C_FHZ, C_TLP, C_TWO = range(7)
N_CTL = 7

_ONES_C = np.ones(N_CHANNELS)
_ONES_J = np.ones(3)


@njit(cache=True, error_model="numpy")
def segment_angles(phi):
    """theta = T^-1 phi (fes_msgs_py/joints.py): th1 = -phi_A, th2 = th1 - phi_K, th3 = th2 - phi_H."""
    th1 = -phi[0]
    th2 = th1 - phi[1]
    return np.array([th1, th2, th2 - phi[2]])


@njit(cache=True, error_model="numpy")
def joint_from_generalised(q0: float, q1: float, q2: float):
    """M with T^T M = Q [N m]: back substitution of the triangular T^T."""
    m2 = -q2
    m1 = -(q1 - m2)
    return -(q0 - m1), m1, m2


@njit(cache=True, error_model="numpy")
def jacobian(th, lengths, n: int, jac) -> None:
    """jac (2 x 3) of the chain point after n segments (2 hip, 3 shoulder): l_k (cos, -sin) th_k."""
    jac[:, :] = 0.0
    for k in range(n):
        jac[0, k] = lengths[k] * math.cos(th[k])
        jac[1, k] = lengths[k] * -math.sin(th[k])


@njit(cache=True, error_model="numpy")
def seat_reaction(th, om, lengths, pv, jac):
    """Seat force on the hip (x, y) [N] at the measured state, anchor under the hip, (A13).
    jac: 2 x 3 workspace, left holding the hip Jacobian."""
    xh, yh = point(th, lengths, 2)
    jacobian(th, lengths, 2, jac)
    v = matvec(jac, om)
    fx, fy = seat_force(xh, yh, v[0], v[1], xh, pv)[:2]
    return fx, fy


@njit(cache=True, error_model="numpy")
def computed_torque(th, om, thdd, a_co, b_co, lengths, pv, mm, jac):
    """(joint moments M = T^-T Q [N m], seat force [N]) giving thdd without arm loads:
    Q = M(theta) thdd - (Q_gravity - h) - J_H^T F_seat (Sec. II-D; mm 3 x 3, jac 2 x 3
    workspaces)."""
    mass_matrix(th, a_co, mm)
    sn = (math.sin(th[0]), math.sin(th[1]), math.sin(th[2]))
    cs = (math.cos(th[0]), math.cos(th[1]), math.cos(th[2]))
    bias = bias_and_gravity(sn, cs, om, a_co, b_co, pv[L.P_G])
    fx, fy = seat_reaction(th, om, lengths, pv, jac)
    q = matvec(mm, thdd) - np.array(bias) - matvec_t(jac, np.array([fx, fy]))
    return joint_from_generalised(q[0], q[1], q[2]), fx, fy


@njit(cache=True, error_model="numpy")
def ground_reaction(th, om, thdd, fx_seat, fy_seat, lengths, pv, two: float):
    """Ground reaction (x, y) [N] when the legs carry the body alone (no arm load): Newton for
    the whole body, F_gr = sum m_i (a_ci + g e_y) - F_seat (as dynamics.ground_reaction).

    two = 2.0 passed at run time: omega^2 is libm's pow(omega, 2), like the oracle's Python
    `**` (which is not always omega * omega, and a literal 2 would compile to the product).
    Not the plant's loop (dynamics.ground_reaction has (sin theta omega) omega): reusing it
    moves PDMR's and CHRELMS' metrics by ~1e-14 relative (measured), so it is kept apart."""
    offs = (pv[L.P_D1], pv[L.P_D2], pv[L.P_D3])
    masses = (pv[L.P_M1], pv[L.P_M2], pv[L.P_M3])
    fgx = 0.0
    fgy = 0.0
    for i in range(3):
        ax = 0.0
        ay = 0.0
        for k in range(i + 1):
            r = offs[i] if k == i else lengths[k]
            s, c = math.sin(th[k]), math.cos(th[k])
            w2 = om[k] ** two
            ax += r * (c * thdd[k] - s * w2)
            ay += r * (-s * thdd[k] - c * w2)
        fgx += masses[i] * ax
        fgy += masses[i] * (ay + pv[L.P_G])
    return fgx - fx_seat, fgy - fy_seat


@njit(cache=True, error_model="numpy")
def truncate_ankle(m_ankle: float, passive_ankle: float, fgx: float, fgy: float, pv) -> float:
    """Active ankle moment [N m] limited so that the total ankle moment keeps the COP under the
    foot, (A14) as resolved in dynamics.py: h F^x - heel F^y <= M_A <= h F^x + toes F^y."""
    fy = max(fgy, 0.0)
    lo = pv[L.P_HANKLE] * fgx - pv[L.P_HEEL] * fy
    hi = pv[L.P_HANKLE] * fgx + pv[L.P_TOES] * fy
    return min(max(m_ankle, lo - passive_ankle), hi - passive_ankle)


@njit(cache=True, error_model="numpy")
def passive_moments(phi, phid, pv):
    """Passive elastic (A12) plus viscous (A11) joint moments [N m]."""
    me = elastic_moments(phi, pv)
    mv = viscous_moments(phid, pv)
    return me[0] + mv[0], me[1] + mv[1], me[2] + mv[2]


@njit(cache=True, error_model="numpy")
def moment_matrix(phi, phid, pv, mus, ma, gch, A):
    """A (3 x 5) [N m]: joint moments of each channel at activation 1, (A6)-(A10), no fatigue."""
    es, es_int = exp_sin_terms(phi, ma)
    A[:, :] = 0.0
    for i in range(gch.shape[0]):
        ch = gch[i]
        if ch < 0:
            continue
        length, vel = muscle_state(i, phi, phid, es, es_int, mus, ma)
        force = muscle_force(i, 1.0, length, vel, mus, pv)
        for j in range(3):
            A[j, ch] += force * moment_arm(ma, i, j, phi[j], es[j])


@njit(cache=True, error_model="numpy")
def calcium_step(a_desired, t_ca, ad, bd, tl: float, state, u) -> None:
    """u = (1 + T_Ca s)^2 / (1 + T_lp s)^2 a_d per channel (exact ZOH, state 2 x 5 in place)."""
    for c in range(a_desired.shape[0]):
        y1, y2, a = state[0, c], state[1, c], a_desired[c]
        y2d = (y1 - y2) / tl
        y1d = (a - y1) / tl
        y2dd = (y1d - y2d) / tl
        tc = t_ca[c]
        u[c] = y2 + 2.0 * tc * y2d + tc * tc * y2dd
    calcium_update(ad, bd, state, a_desired)


@njit(cache=True, error_model="numpy")
def stimulate(phi, phid, active, pv, mus, ma, gch, upper, ctl, t_ca, ad, bd, cal, A, out) -> int:
    """LP distribution (lp.py), calcium inversion and the piecewise-linear inverse recruitment
    at f (Sec. II-D steps 4-6) into out; returns lp._check's code (0: inputs valid)."""
    moment_matrix(phi, phid, pv, mus, ma, gch, A)
    for j in range(3):
        out[O_REQ + j] = active[j]
    code, _ = _check(A, active, upper, _ONES_C, _ONES_J)
    if code != 0:
        return code
    act, resid, feasible, _, _, _, _ = _solve_core(A, active, upper, _ONES_C, _ONES_J, FEAS_RTOL)
    u = np.empty(act.shape[0])
    calcium_step(act, t_ca, ad, bd, ctl[C_TLP], cal, u)
    for c in range(act.shape[0]):
        drive = min(max(u[c], 0.0), upper[c])
        ar = min(max(drive / ctl[C_AF], 0.0), 1.0)
        pw = ctl[C_DTHR] + ar * (ctl[C_DSAT] - ctl[C_DTHR]) if ar > 0 else 0.0
        pw = min(pw, ctl[C_PWMAX])
        out[O_PW + c] = pw
        out[O_F + c] = ctl[C_FHZ] if pw > 0 else 0.0
        out[O_ACT + c] = act[c]
    for j in range(3):
        out[O_RES + j] = resid[j]
    out[O_FEAS] = 1.0 if feasible else 0.0
    return 0


@njit(cache=True, error_model="numpy")
def pdmr_tick(phi, phid_meas, standing: bool, hold: bool, standing_hip_y_m: float, pv, mus, ma,
              gch, a_co, b_co, lengths, upper, ctl, t_ca, ad, bd, cal, A, mm, jac, out):
    """PDMR (Fig. 6b): computed torque with thdd_d = 0 at the measured state (rates zero once
    standing is latched), minus passive (A11, A12), ankle truncated (A14), then `stimulate`
    (whose muscle model sees the measured rates).
    Returns (lp._check code, standing)."""
    th = segment_angles(phi)
    hip_y = point(th, lengths, 2)[1]
    standing = standing or (hold and hip_y >= standing_hip_y_m)
    zero = np.zeros(3)
    if standing:
        om = zero
        phid = zero
    else:
        om = segment_angles(phid_meas)
        phid = phid_meas
    moments, fx, fy = computed_torque(th, om, zero, a_co, b_co, lengths, pv, mm, jac)
    fgx, fgy = ground_reaction(th, om, zero, fx, fy, lengths, pv, ctl[C_TWO])
    passive = passive_moments(phi, phid, pv)
    active = np.empty(3)
    for j in range(3):
        active[j] = moments[j] - passive[j]
    active[0] = truncate_ankle(active[0], passive[0], fgx, fgy, pv)
    return stimulate(phi, phid_meas, active, pv, mus, ma, gch, upper, ctl, t_ca, ad, bd, cal, A, out), standing


H_ONE, H_INTEGRATOR, H_LOWPASS = 0, 1, 2      # strategy.H_CHOICES' order


@njit(cache=True, error_model="numpy")
def chrelms_tick(phi, phid, load, h_mode: int, h_coef: float, loop_gain: float, h_state, deficit_structure: bool,
                 est_coef: float, a_est, pv, mus, ma, gch, lengths, upper, ctl, t_ca, ad, bd, cal, A, jac, out) -> int:
    """CHRELMS (Fig. 6a): moment deficit M_hat = T^-T (J_S^T F_sh + [0, 0, M_sh]), K H(z) (h_mode:
    H_ONE; H_INTEGRATOR h[k] = h[k-1] + h_coef M_hat[k]; H_LOWPASS h[k] = h[k-1] + h_coef (M_hat[k]
    - h[k-1]); state in `h_state`; K = loop_gain), in the deficit structure plus M_est = A a_est
    (the low-passed last commanded activations `a_est`, updated in place with est_coef after the
    LP), ankle truncated (A14) with the legs-alone ground reaction, then `stimulate`.
    load: (F_x, F_y, M) [N, N, N m]."""
    th = segment_angles(phi)
    om = segment_angles(phid)
    jacobian(th, lengths, 3, jac)
    q = matvec_t(jac, load[:2])
    deficit = joint_from_generalised(q[0], q[1], q[2] + load[2])
    wanted = np.empty(3)
    for j in range(3):
        out[O_DEF + j] = deficit[j]
        if h_mode == H_INTEGRATOR:
            h_state[j] = h_state[j] + h_coef * deficit[j]
            wanted[j] = loop_gain * h_state[j]
        elif h_mode == H_LOWPASS:
            h_state[j] = h_state[j] + h_coef * (deficit[j] - h_state[j])
            wanted[j] = loop_gain * h_state[j]
        else:
            wanted[j] = loop_gain * deficit[j]
    if deficit_structure:
        moment_matrix(phi, phid, pv, mus, ma, gch, A)
        for j in range(3):
            acc = 0.0
            for c in range(A.shape[1]):
                acc += A[j, c] * a_est[c]
            out[O_EST + j] = acc
            wanted[j] = acc + wanted[j]
    fx, fy = seat_reaction(th, om, lengths, pv, jac)
    zero = np.zeros(3)
    fgx, fgy = ground_reaction(th, om, zero, fx, fy, lengths, pv, ctl[C_TWO])
    passive = passive_moments(phi, phid, pv)
    wanted[0] = truncate_ankle(wanted[0], passive[0], fgx, fgy, pv)
    code = stimulate(phi, phid, wanted, pv, mus, ma, gch, upper, ctl, t_ca, ad, bd, cal, A, out)
    if code == 0 and deficit_structure:
        for c in range(a_est.shape[0]):
            a = out[O_ACT + c]
            a_est[c] = a if est_coef == 1.0 else a_est[c] + est_coef * (a - a_est[c])
    return code


class CompiledInverse:
    """The boundary of the compiled tick for one `InverseModel` (shares its calcium state):
    packs the model's arrays once, holds the workspaces, and turns each tick's output vector
    into a `Stimulation` (pulse widths, frequencies and debug arrays are views of one copy)."""

    def __init__(self, model) -> None:
        seg, mus, cal = model.segments, model.muscles, model.calcium
        self.model = model
        self.pv, self.mus, self.ma, self.gch = seg.pv, mus.mus, mus.ma, seg.gch
        self.a_co, self.b_co, self.lengths = seg.a, seg.b, seg.lengths
        self.upper = mus.upper
        self.ctl = np.zeros(N_CTL)
        self.ctl[[C_AF, C_DTHR, C_DSAT, C_PWMAX, C_FHZ, C_TLP, C_TWO]] = (
            mus.af, mus.d_thr, mus.d_sat, model.inverse.pulse_width_max_us, model.inverse.frequency_hz, cal.tl, 2.0)
        self.cal = cal
        self.ad = np.ascontiguousarray(cal.ad)
        self.A = np.zeros((3, N_CHANNELS))
        self.mm = np.zeros((3, 3))
        self.jac = np.zeros((2, 3))
        self.out = np.zeros(N_OUT)
        self.phi = np.zeros(3)
        self.phid = np.zeros(3)
        self.load = np.zeros(3)

    def _measure(self, m) -> None:
        self.phi[:] = m.joint_angle_rad
        self.phid[:] = m.joint_rate_rad_s

    def _raise_invalid(self) -> None:
        """Inputs the LP rejects: the Python LP raises its ValueError naming the field."""
        distribute_moments(self.A, self.out[O_REQ:O_REQ + 3], upper_bound=self.upper)
        raise RuntimeError("lp._check rejected the LP inputs but distribute_moments accepted them")

    def _answer(self, code: int) -> tuple[np.ndarray, dict]:
        """(a copy of this tick's output vector, the LP's debug entries as views of it)."""
        if code != 0:
            self._raise_invalid()
        o = self.out.copy()
        return o, {"activation": o[O_ACT:O_ACT + N_CHANNELS], "residual_nm": o[O_RES:O_RES + 3],
                   "feasible": bool(o[O_FEAS])}

    def pdmr(self, m, standing: bool, hold: bool, standing_hip_y_m: float) -> tuple[Stimulation, bool]:
        """PDMR's answer to Measurement m and the (latched) standing flag."""
        self._measure(m)
        c = self.cal
        code, standing = pdmr_tick(self.phi, self.phid, standing, hold, standing_hip_y_m, self.pv, self.mus,
                                   self.ma, self.gch, self.a_co, self.b_co, self.lengths, self.upper, self.ctl,
                                   c.t_ca, self.ad, c.bd, c.state, self.A, self.mm, self.jac, self.out)
        o, lp = self._answer(code)
        debug = {"required_moment_nm": o[O_REQ:O_REQ + 3], "standing": standing, **lp}
        return Stimulation(o[O_PW:O_PW + N_CHANNELS], o[O_F:O_F + N_CHANNELS], debug), standing

    def chrelms(self, m, h_mode: int, h_coef: float, loop_gain: float, h_state: np.ndarray,
                deficit_structure: bool, est_coef: float, a_est: np.ndarray) -> Stimulation:
        """CHRELMS' answer to Measurement m (chrelms_tick); h_state [N m] (H(z)'s state) and
        a_est [-] (the activation estimate of the deficit structure) are updated in place."""
        self._measure(m)
        h = m.handle
        self.load[:] = (h.force_x_n, h.force_y_n, h.moment_nm)
        c = self.cal
        code = chrelms_tick(self.phi, self.phid, self.load, h_mode, h_coef, loop_gain, h_state, deficit_structure,
                            est_coef, a_est, self.pv, self.mus, self.ma, self.gch, self.lengths, self.upper, self.ctl,
                            c.t_ca, self.ad, c.bd, c.state, self.A, self.jac, self.out)
        o, lp = self._answer(code)
        debug = {"moment_deficit_nm": o[O_DEF:O_DEF + 3]}
        if deficit_structure:
            debug["estimated_moment_nm"] = o[O_EST:O_EST + 3]
        debug.update(requested_moment_nm=o[O_REQ:O_REQ + 3], **lp)
        return Stimulation(o[O_PW:O_PW + N_CHANNELS], o[O_F:O_F + N_CHANNELS], debug)
