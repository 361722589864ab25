"""Fixed-step RK4 integration of dynamics.rhs with the stimulation delay line (compiled).

The stimulator input reaches the muscles T_del later (Table III, 25 ms): every internal
step writes the held channel input into a ring buffer of n_delay = T_del / dt slots and reads
the slot written n_delay steps earlier, so the delay is exactly n_delay * dt.  After each
step the seat anchor is projected onto the friction limit (seat.py).
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from .dynamics import channel_drive, ground_reaction, rhs
from .layout import N_STATE, OM
from .seat import seat_force
from .segments import chain_lengths, point, point_velocity

#: |theta_dot| beyond this [rad/s] counts as divergence (a body segment never turns this fast).
OMEGA_LIMIT_RAD_S = 200.0


@njit(cache=True, error_model="numpy")
def _rk4_step(x, dt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, aux, k1, k2, k3, k4, xt):
    rhs(x, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k1, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k2, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k3, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + dt * k3[i]
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k4, aux)
    for i in range(N_STATE):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, error_model="numpy")
def _anchor_after_step(x, anchor, pv, lengths) -> float:
    th = x[0:3]
    om = x[OM:OM + 3]
    xh, yh = point(th, lengths, 2)
    vxh, vyh = point_velocity(th, om, lengths, 2)
    return seat_force(xh, yh, vxh, vyh, anchor, pv)[4]


@njit(cache=True, error_model="numpy")
def advance(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt,
            pv, mus, ma, gch, a_co, b_co, aux) -> int:
    """Integrate n_steps of dt holding (pw, fr, load); returns -1, or the failing step index.

    x, anchor (1,), buf_* (n_delay, 5) and buf_pos (1,) are updated in place.
    """
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    xt = np.empty(N_STATE)
    n_delay = buf_pw.shape[0]
    lengths = chain_lengths(pv)
    n_ch = buf_pw.shape[1]
    dpw = np.empty(n_ch)
    dfr = np.empty(n_ch)
    drive = np.empty(n_ch)
    lam = np.empty(n_ch)
    for step in range(n_steps):
        changed = step == 0
        if n_delay > 0:
            p = buf_pos[0]
            for c in range(n_ch):
                changed = changed or dpw[c] != buf_pw[p, c] or dfr[c] != buf_f[p, c]
                dpw[c] = buf_pw[p, c]
                dfr[c] = buf_f[p, c]
                buf_pw[p, c] = pw[c]
                buf_f[p, c] = fr[c]
            buf_pos[0] = (p + 1) % n_delay
        else:
            dpw[:] = pw
            dfr[:] = fr
        if changed:                 # the drive is a function of the delayed input alone
            channel_drive(dpw, dfr, pv, drive, lam)
        _rk4_step(x, dt, drive, lam, load, anchor[0], pv, mus, ma, gch, a_co, b_co, aux,
                  k1, k2, k3, k4, xt)
        for i in range(N_STATE):
            if not math.isfinite(x[i]):
                return step
        for i in range(3):
            if abs(x[OM + i]) > OMEGA_LIMIT_RAD_S:
                return step
        anchor[0] = _anchor_after_step(x, anchor[0], pv, lengths)
    return -1


@njit(cache=True, error_model="numpy")
def evaluate_output(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, pv, mus, ma, gch, a_co, b_co,
                    aux, xdot, dpw, dfr) -> None:
    """Fill aux (and the delayed input dpw, dfr) for the output record at the current state."""
    p_pw, p_f = delayed_input(buf_pw, buf_f, buf_pos, pw, fr)
    dpw[:] = p_pw
    dfr[:] = p_f
    drive = np.empty(dpw.shape[0])
    lam = np.empty(dpw.shape[0])
    channel_drive(dpw, dfr, pv, drive, lam)
    rhs(x, drive, lam, load, anchor[0], pv, mus, ma, gch, a_co, b_co, xdot, aux)
    ground_reaction(x, load, pv, aux)


@njit(cache=True, error_model="numpy")
def tick(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt, pv, mus, ma, gch, a_co, b_co,
         aux, xdot, dpw, dfr) -> int:
    """advance() then evaluate_output() in one compiled call (one dispatch per control tick)."""
    fail = advance(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt, pv, mus, ma, gch,
                   a_co, b_co, aux)
    if fail < 0:
        evaluate_output(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, pv, mus, ma, gch, a_co, b_co,
                        aux, xdot, dpw, dfr)
    return fail


@njit(cache=True, error_model="numpy")
def rhs_repeat(n, x, drive, lam, load, anchor_x, pv, mus, ma, gch, a_co, b_co, xdot, aux) -> None:
    """n evaluations of rhs at x (``Plant.rhs_seconds``: what one right-hand side costs)."""
    for _ in range(n):
        rhs(x, drive, lam, load, anchor_x, pv, mus, ma, gch, a_co, b_co, xdot, aux)


@njit(cache=True, error_model="numpy")
def delayed_input(buf_pw, buf_f, buf_pos, pw, fr):
    """The channel input the muscles see during the next step (for the output record)."""
    if buf_pw.shape[0] == 0:
        return pw.copy(), fr.copy()
    return buf_pw[buf_pos[0]].copy(), buf_f[buf_pos[0]].copy()
