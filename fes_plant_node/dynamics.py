"""Right-hand side of the direct dynamic model: xdot = f(t, x, u, params) (Appendix I).

u = per-channel drive a_r(d) a_f(f) [-] and fatigue factor lambda(f) [-] of the delayed
channel pulse widths [µs] and frequencies [Hz] (`channel_drive`; the 25 ms delay lives in the
integrator's input buffer, see integrate.py), shoulder load (F_x [N], F_y [N], M [N m]), and
the seat anchor (a discrete state of the sliding contact).  The kernel also fills `aux`
(layout.AUX_*) with every intermediate quantity the output record reports.
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from .layout import (AUX_A, AUX_AFAT, AUX_ANCHOR, AUX_CONTACT, AUX_COP, AUX_F, AUX_GRF,
                     AUX_LEN, AUX_MACT, AUX_MELA, AUX_MVIS, AUX_PEN, AUX_ROLL_OK, AUX_SEAT,
                     AUX_SLIDE, AUX_SLIP_OK, AUX_THDD, AUX_VEL, CA1, CA2, FIT, M_TCA, MA_SPANS, OM, P_D1,
                     P_BETA, P_D2, P_D3, P_G, P_HANKLE, P_HEEL, P_L1, P_L2, P_LSH, P_M1, P_M2, P_M3, P_MUGR,
                     P_TOES, TH)
from .muscle import (exp_sin, exp_sin_integral, fatigue_lambda, fitness_rate,
                     frequency_activation, moment_arm, muscle_force, muscle_state, recruitment)
from .passive import elastic_moments, viscous_moments
from .seat import seat_force
from .segments import bias_and_gravity, solve_mass


@njit(cache=True, error_model="numpy")
def joint_kinematics(th, om):
    """phi = T theta and phid = T omega (fes_msgs_py/joints.py): ankle -th1, knee th1-th2, hip th2-th3."""
    return ((-th[0], th[0] - th[1], th[1] - th[2]),
            (-om[0], om[0] - om[1], om[1] - om[2]))


@njit(cache=True, error_model="numpy")
def _uses_exp_sin(ma: np.ndarray, j: int) -> bool:
    for i in range(ma.shape[0]):
        if ma[i, j, 3] != 0.0:
            return True
    return False


@njit(cache=True, error_model="numpy")
def exp_sin_terms(phi, ma: np.ndarray):
    """Per joint: exp_sin(phi_j) and its integral, computed only where a moment arm uses them."""
    u0, u1, u2 = _uses_exp_sin(ma, 0), _uses_exp_sin(ma, 1), _uses_exp_sin(ma, 2)
    es = (exp_sin(phi[0]) if u0 else 0.0, exp_sin(phi[1]) if u1 else 0.0,
          exp_sin(phi[2]) if u2 else 0.0)
    es_int = (exp_sin_integral(phi[0]) if u0 else 0.0, exp_sin_integral(phi[1]) if u1 else 0.0,
              exp_sin_integral(phi[2]) if u2 else 0.0)
    return es, es_int


@njit(cache=True, error_model="numpy")
def channel_drive(pw_us: np.ndarray, f_hz: np.ndarray, pv: np.ndarray, drive: np.ndarray,
                  lam: np.ndarray) -> None:
    """Per channel: drive = a_r(d) a_f(f), (A1)-(A2), and lambda(f), (A4), for the rhs."""
    for c in range(pw_us.shape[0]):
        drive[c] = recruitment(pw_us[c], pv) * frequency_activation(f_hz[c], pv)
        lam[c] = fatigue_lambda(f_hz[c], pv)


@njit(cache=True, error_model="numpy")
def rhs(x, drive, lam, load, anchor_x, pv, mus, ma, gch, a_co, b_co, xdot, aux):
    """Fill xdot (layout of layout.py) and aux at state x.  Allocation-free (hot path)."""
    th = (x[TH], x[TH + 1], x[TH + 2])
    om = (x[OM], x[OM + 1], x[OM + 2])
    phi, phid = joint_kinematics(th, om)
    es, es_int = exp_sin_terms(phi, ma)
    ma0 = ma1 = ma2 = 0.0
    for i in range(9):
        c = gch[i]
        u = drive[c] if c >= 0 else 0.0
        lam_i = lam[c] if c >= 0 else 1.0 - pv[P_BETA]  # lambda(0) for the unstimulated group
        t_ca = mus[i, M_TCA]
        ca1, a, fit = x[CA1 + i], x[CA2 + i], x[FIT + i]
        xdot[CA1 + i] = (u - ca1) / t_ca                # calcium dynamics, first lag
        xdot[CA2 + i] = (ca1 - a) / t_ca                # second lag -> activation a
        xdot[FIT + i] = fitness_rate(fit, a, lam_i, i, mus, pv)  # (A3)
        length, vel = muscle_state(i, phi, phid, es, es_int, mus, ma)
        # (A5)-(A7); a_fat = 0 gives exactly +0 N (every factor finite and >= 0): skipped
        force = muscle_force(i, a * fit, length, vel, mus, pv) if a * fit != 0.0 else 0.0
        if force != 0.0:                                # M_act,j = sum_i F_i ma_ij
            if ma[i, 0, MA_SPANS] != 0.0:               # a joint not spanned adds exactly 0
                ma0 += force * moment_arm(ma, i, 0, phi[0], es[0])
            if ma[i, 1, MA_SPANS] != 0.0:
                ma1 += force * moment_arm(ma, i, 1, phi[1], es[1])
            if ma[i, 2, MA_SPANS] != 0.0:
                ma2 += force * moment_arm(ma, i, 2, phi[2], es[2])
        aux[AUX_A + i], aux[AUX_AFAT + i] = a, a * fit
        aux[AUX_LEN + i], aux[AUX_VEL + i], aux[AUX_F + i] = length, vel, force
    me = elastic_moments(phi, pv)
    mv = viscous_moments(phid, pv)
    mj0 = ma0 + me[0] + mv[0]
    mj1 = ma1 + me[1] + mv[1]
    mj2 = ma2 + me[2] + mv[2]
    sn = (math.sin(th[0]), math.sin(th[1]), math.sin(th[2]))
    cs = (math.cos(th[0]), math.cos(th[1]), math.cos(th[2]))
    q0, q1, q2 = bias_and_gravity(sn, cs, om, a_co, b_co, pv[P_G])
    q0 += -mj0 + mj1                                    # Q = T^T M
    q1 += -mj1 + mj2
    q2 += -mj2 + load[2]                                # shoulder moment on the HAT
    # hip and shoulder Jacobian columns: l_k (cos th_k, -sin th_k)
    c0, s0 = pv[P_L1] * cs[0], pv[P_L1] * sn[0]
    c1, s1 = pv[P_L2] * cs[1], pv[P_L2] * sn[1]
    c2, s2 = pv[P_LSH] * cs[2], pv[P_LSH] * sn[2]
    xh, yh = s0 + s1, c0 + c1
    vxh, vyh = c0 * om[0] + c1 * om[1], -(s0 * om[0] + s1 * om[1])
    fx, fy, pen, sliding, anchor_target = seat_force(xh, yh, vxh, vyh, anchor_x, pv)  # (A13)
    gx, gy = fx + load[0], fy + load[1]                 # seat acts at H, shoulder load at S
    q0 += c0 * gx - s0 * gy
    q1 += c1 * gx - s1 * gy
    q2 += c2 * load[0] - s2 * load[1]
    t0, t1, t2 = solve_mass(sn, cs, a_co, q0, q1, q2)
    xdot[TH], xdot[TH + 1], xdot[TH + 2] = om[0], om[1], om[2]
    xdot[OM], xdot[OM + 1], xdot[OM + 2] = t0, t1, t2
    aux[AUX_THDD], aux[AUX_THDD + 1], aux[AUX_THDD + 2] = t0, t1, t2
    aux[AUX_MACT], aux[AUX_MACT + 1], aux[AUX_MACT + 2] = ma0, ma1, ma2
    aux[AUX_MELA], aux[AUX_MELA + 1], aux[AUX_MELA + 2] = me
    aux[AUX_MVIS], aux[AUX_MVIS + 1], aux[AUX_MVIS + 2] = mv
    aux[AUX_SEAT], aux[AUX_SEAT + 1], aux[AUX_PEN] = fx, fy, pen
    aux[AUX_CONTACT] = 1.0 if pen > 0.0 and fy > 0.0 else 0.0
    aux[AUX_SLIDE] = 1.0 if sliding else 0.0
    aux[AUX_ANCHOR] = anchor_target


@njit(cache=True, error_model="numpy")
def ground_reaction(x, load, pv, aux) -> None:
    """Ground reaction on the massless foot, COP and the checks (A14), (A15), into aux.

    Newton for the whole body: F_gr = sum m_i (a_ci + g e_y) - F_seat - F_sh.  Moment balance
    of the massless foot about the ankle: x_cop = (M_A - h F_gr^x) / F_gr^y, M_A the total
    ankle moment (+ plantarflexion), h the ankle height.  (A14) as printed has -F^x dy in its
    lower bound; the balance gives +h F^x in both bounds (MODEL.md [resolved] reading).
    """
    th = x[TH:TH + 3]
    om = x[OM:OM + 3]
    thdd = aux[AUX_THDD:AUX_THDD + 3]
    offs = (pv[P_D1], pv[P_D2], pv[P_D3])
    masses = (pv[P_M1], pv[P_M2], pv[P_M3])
    lengths = (pv[P_L1], pv[P_L2])
    fgx = 0.0
    fgy = 0.0
    for i in range(3):
        ax = 0.0
        ay = 0.0
        for k in range(i + 1):
            r = offs[i] if k == i else lengths[k]
            s, c = math.sin(th[k]), math.cos(th[k])
            ax += r * (c * thdd[k] - s * om[k] * om[k])
            ay += r * (-s * thdd[k] - c * om[k] * om[k])
        fgx += masses[i] * ax
        fgy += masses[i] * (ay + pv[P_G])
    fgx -= aux[AUX_SEAT] + load[0]
    fgy -= aux[AUX_SEAT + 1] + load[1]
    aux[AUX_GRF], aux[AUX_GRF + 1] = fgx, fgy
    m_ankle = aux[AUX_MACT] + aux[AUX_MELA] + aux[AUX_MVIS]
    h = pv[P_HANKLE]
    if fgy > 0.0:
        cop = (m_ankle - h * fgx) / fgy
        aux[AUX_COP] = cop
        aux[AUX_ROLL_OK] = 1.0 if -pv[P_HEEL] <= cop <= pv[P_TOES] else 0.0
    else:
        aux[AUX_COP] = math.nan
        aux[AUX_ROLL_OK] = 0.0
    aux[AUX_SLIP_OK] = 1.0 if abs(fgx) <= pv[P_MUGR] * max(fgy, 0.0) else 0.0
