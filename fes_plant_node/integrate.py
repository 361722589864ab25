"""Fixed-step explicit Runge-Kutta integration of dynamics.rhs with the delay line (compiled).

Schemes (integrator.SCHEMES; which one and its step: docs/INTEGRATOR.md): 0 classic RK4,
1 Kutta's third-order rule, 2 the explicit midpoint rule (second order).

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
from .layout import N_AUX, N_STATE, OM
from .seat import seat_force
from .segments import chain_lengths, point, point_velocity

#: |theta_dot| beyond this [rad/s] counts as divergence (a body segment never turns this fast).
OMEGA_LIMIT_RAD_S = 200.0

#: Channels of the stimulation input (fes_msgs_py.channels.N_CHANNELS; a kernel constant here).
N_CH = 5
#: (A4) holds for f < this [Hz].
F_MAX_HZ = 100.0
# --- the plant's work vector `ws` of plant_tick (Plant._ws): the output record first (what one
# copy per tick hands out: state, aux, delayed pulse widths [µs] and frequencies [Hz]), then the
# held inputs (pulse widths [µs], frequencies [Hz], shoulder load F_x, F_y [N], M [N m]), the seat
# anchor x [m], xdot, the state at the start of the tick (restored when a tick diverges) and the
# next tick's input as the caller wrote it (W_IN: copied to W_PW, W_FR once checked).
W_X = 0
W_AUX = W_X + N_STATE
W_DPW = W_AUX + N_AUX
W_DFR = W_DPW + N_CH
W_RECORD = W_DFR + N_CH           # the record is ws[:W_RECORD]
W_PW = W_RECORD
W_FR = W_PW + N_CH
W_LOAD = W_FR + N_CH
W_ANCHOR = W_LOAD + 3
W_XDOT = W_ANCHOR + 1
W_XBEFORE = W_XDOT + N_STATE
W_IN = W_XBEFORE + N_STATE        # the next tick's input as given (pulse widths, frequencies): checked first
N_WS = W_IN + 2 * N_CH
# --- its integer vector `iv`: delay-line position, internal steps per tick, scheme code, and
# plant_ticks' failing tick
I_POS, I_STEPS, I_SCHEME, I_FAIL_TICK = 0, 1, 2, 3
N_IV = 4
#: plant_tick's answer when a held input is out of range (no step taken).
BAD_INPUT = -2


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
def _rk3_step(x, dt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, aux, k1, k2, k3, xt):
    """Kutta's third-order rule: k2 at dt/2 along k1, k3 at dt along 2 k2 - k1; (k1 + 4 k2 + k3) / 6."""
    rhs(x, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k1, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k2, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + dt * (2.0 * k2[i] - k1[i])
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k3, aux)
    for i in range(N_STATE):
        x[i] += dt / 6.0 * (k1[i] + 4.0 * k2[i] + k3[i])


@njit(cache=True, error_model="numpy")
def _rk2_step(x, dt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, aux, k1, k2, xt):
    """Explicit midpoint rule: x += dt f(x + dt/2 f(x))."""
    rhs(x, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k1, aux)
    for i in range(N_STATE):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    rhs(xt, drive, lam, load, anchor, pv, mus, ma, gch, a_co, b_co, k2, aux)
    for i in range(N_STATE):
        x[i] += dt * k2[i]


@njit(cache=True, error_model="numpy")
def _anchor_after_step(x, anchor, pv, lengths) -> float:
    th = x[0:3]
    om = x[OM:OM + 3]
    xh, yh = point(th, lengths, 2)
    vxh, vyh = point_velocity(th, om, lengths, 2)
    return seat_force(xh, yh, vxh, vyh, anchor, pv)[4]


@njit(cache=True, error_model="numpy")
def advance(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt, scheme,
            pv, mus, ma, gch, a_co, b_co, aux) -> int:
    """Integrate n_steps of dt by `scheme` (module docstring) holding (pw, fr, load); returns
    -1, or the failing step index.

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
        if scheme == 0:
            _rk4_step(x, dt, drive, lam, load, anchor[0], pv, mus, ma, gch, a_co, b_co, aux,
                      k1, k2, k3, k4, xt)
        elif scheme == 1:
            _rk3_step(x, dt, drive, lam, load, anchor[0], pv, mus, ma, gch, a_co, b_co, aux, k1, k2, k3, xt)
        else:
            _rk2_step(x, dt, drive, lam, load, anchor[0], pv, mus, ma, gch, a_co, b_co, aux, k1, k2, xt)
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
def tick(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt, scheme, pv, mus, ma, gch, a_co,
         b_co, aux, xdot, dpw, dfr) -> int:
    """advance() then evaluate_output() in one compiled call (one dispatch per control tick)."""
    fail = advance(x, anchor, buf_pw, buf_f, buf_pos, pw, fr, load, n_steps, dt, scheme, pv, mus, ma, gch,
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


@njit(cache=True, error_model="numpy")
def plant_tick(ws, bufs, iv, force_x_n, force_y_n, moment_nm, dt, pv, mus, ma, gch, ab) -> int:
    """One control tick of Plant.step in one compiled call, on the packed layout W_* / I_*.

    Checks the input at W_IN (every pulse width finite and >= 0 [µs], every frequency finite, >= 0
    and < F_MAX_HZ [Hz]: else BAD_INPUT, nothing changed), holds it and the shoulder load, keeps the
    state, runs tick() for iv[I_STEPS] steps of dt and on a failure restores the state (returns
    the failing step index; -1: done).  bufs (2, n_delay, N_CH): delayed pulse widths, frequencies;
    ab (4, 3): the inertia coefficients a (rows 0-2) and b (row 3) of segments.inertia_coefficients.
    """
    for c in range(N_CH):
        d, f = ws[W_IN + c], ws[W_IN + N_CH + c]
        if not (0.0 <= d < math.inf) or not (0.0 <= f < F_MAX_HZ):      # False for NaN too
            return BAD_INPUT
    for c in range(N_CH):
        ws[W_PW + c] = ws[W_IN + c]
        ws[W_FR + c] = ws[W_IN + N_CH + c]
    ws[W_LOAD] = force_x_n
    ws[W_LOAD + 1] = force_y_n
    ws[W_LOAD + 2] = moment_nm
    x = ws[W_X:W_X + N_STATE]
    x_before = ws[W_XBEFORE:W_XBEFORE + N_STATE]
    x_before[:] = x
    fail = tick(x, ws[W_ANCHOR:W_ANCHOR + 1], bufs[0], bufs[1], iv[I_POS:I_POS + 1], ws[W_PW:W_PW + N_CH],
                ws[W_FR:W_FR + N_CH], ws[W_LOAD:W_LOAD + 3], iv[I_STEPS], dt, iv[I_SCHEME], pv, mus, ma, gch,
                ab[:3], ab[3], ws[W_AUX:W_AUX + N_AUX], ws[W_XDOT:W_XDOT + N_STATE], ws[W_DPW:W_DPW + N_CH],
                ws[W_DFR:W_DFR + N_CH])
    if fail >= 0:
        x[:] = x_before
    return fail


@njit(cache=True, error_model="numpy")
def plant_ticks(ws, bufs, iv, force_x_n, force_y_n, moment_nm, dt, pv, mus, ma, gch, ab, records) -> int:
    """records.shape[0] ticks of plant_tick holding the same input (W_IN) and load; row k of
    records (n, W_RECORD) is the output record after tick k.  Returns -1, or plant_tick's answer
    of the tick that failed (its index in iv[I_FAIL_TICK]; the rows before it are filled)."""
    for k in range(records.shape[0]):
        fail = plant_tick(ws, bufs, iv, force_x_n, force_y_n, moment_nm, dt, pv, mus, ma, gch, ab)
        if fail != -1:
            iv[I_FAIL_TICK] = k
            return fail
        records[k, :] = ws[:W_RECORD]
    return -1
