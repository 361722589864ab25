"""A whole closed-loop run compiled (numba): plant, arm model, strategy and safety gate in one
kernel, tick after tick, in `runner.run`'s order (ARCHITECTURE.md's tick):

1. the plant's output record at t_k (written to the trace);
2. the arm model's load at t_k from the shoulder state and the desired one (precomputed per
   tick from the reference: a reference is any Python object);
3. the strategy's command stamped t_k: ``none``, ``open_loop`` or the compiled PDMR / CHRELMS
   tick of ``fes_controller_node.kernels``;
4. the safety gate's valid-command path (``fes_sim.gate_kernel``);
5. the plant integrates [t_k, t_k+1) (``fes_plant_node.integrate.plant_tick``).

With a sensor model (fes_sim.sensor_noise.NoisySensor, the study's) the strategy measures the
noisy angles, rates and handle loads (its random numbers drawn before, in the per-tick order).
Every piece is the same floating-point arithmetic as its Python counterpart, so the compiled run
gives the same bits as the Python loop (``runner.run(..., compiled=False)``, its oracle;
``tests/test_loop_kernel.py``).  Whatever the kernel does not cover stops it and is answered by
the Python loop from the start (``runner.run``): an arm input that is not finite, an LP the
strategy refuses, a command the gate would reject, a plant tick that fails.  `run_ticks`
returns the tick where that happened and the reason (STOP_*).
"""
from __future__ import annotations

import numpy as np

from arm_model_node.kernels import arm_load, shoulder_state
from fes_controller_node.kernels import O_DEF, O_F, O_PW, O_REQ, chrelms_tick, pdmr_tick
from fes_plant_node import integrate as I
from fes_plant_node.jit import njit
from fes_sim.gate_kernel import gate_pass

#: The strategies the kernel runs (`run_ticks`' `kind`).
K_NONE, K_OPEN_LOOP, K_PDMR, K_CHRELMS = range(4)
#: Why `run_ticks` stopped before the end (its status[0]).
STOP_NONE, STOP_ARM, STOP_STRATEGY, STOP_GATE, STOP_PLANT = range(5)
STOP_REASONS = ("", "the arm model's input is not finite", "the strategy's LP refused its inputs",
                "the safety gate would reject the command", "the plant refused its input or diverged")
# --- the strategy's scalars: floats `sf`, ints `si`
SF_HIP_Y, SF_H_COEF, SF_LOOP_GAIN, SF_EST_COEF, SF_OL_START, SF_OL_RAMP, SF_OL_FREQ = range(7)
N_SF = 7
SI_STANDING, SI_HOLD, SI_H_MODE, SI_DEFICIT = range(4)
N_SI = 4


@njit(cache=True, error_model="numpy")
def _open_loop(t_s: float, sf, pattern, pw, f) -> None:
    """strategy.OpenLoop.command into pw, f."""
    ramp_s, start_s = sf[SF_OL_RAMP], sf[SF_OL_START]
    ramp = 1.0 if ramp_s == 0 else min(max((t_s - start_s) / ramp_s, 0.0), 1.0)
    if t_s < start_s:
        ramp = 0.0
    for c in range(pw.shape[0]):
        pw[c] = ramp * pattern[c]
        f[c] = sf[SF_OL_FREQ] if pw[c] > 0 else 0.0


@njit(cache=True, error_model="numpy")
def _strategy(kind: int, t_s: float, phi, phid, load, sf, si, pattern, h_state, a_est, inv, pw, f, debug) -> bool:
    """The strategy's answer into pw, f (and its trace debug entry into debug (3,)); False when its
    LP refused the inputs."""
    if kind == K_NONE:
        pw[:] = 0.0
        f[:] = 0.0
        return True
    if kind == K_OPEN_LOOP:
        _open_loop(t_s, sf, pattern, pw, f)
        return True
    pv, mus, ma, gch, a_co, b_co, lengths, upper, ctl, t_ca, ad, bd, cal, A, mm, jac, out = inv
    if kind == K_PDMR:
        code, standing = pdmr_tick(phi, phid, si[SI_STANDING] != 0, si[SI_HOLD] != 0, sf[SF_HIP_Y], pv, mus, ma,
                                   gch, a_co, b_co, lengths, upper, ctl, t_ca, ad, bd, cal, A, mm, jac, out)
        si[SI_STANDING] = 1 if standing else 0
        first = O_REQ
    else:
        code = chrelms_tick(phi, phid, load, si[SI_H_MODE], sf[SF_H_COEF], sf[SF_LOOP_GAIN], h_state,
                            si[SI_DEFICIT] != 0, sf[SF_EST_COEF], a_est, pv, mus, ma, gch, lengths, upper, ctl,
                            t_ca, ad, bd, cal, A, jac, out)
        first = O_DEF
    if code != 0:
        return False
    for c in range(pw.shape[0]):
        pw[c] = out[O_PW + c]
        f[c] = out[O_F + c]
    for j in range(3):
        debug[j] = out[first + j]
    return True


@njit(cache=True, error_model="numpy")
def _sensed(k: int, phi, load, sensor, m_phi, m_phid, m_load) -> None:
    """fes_sim.sensor_noise.NoisySensor.__call__ at tick k into m_phi, m_phid, m_load (the rates are
    differentiated from the noisy angles, not the plant's)."""
    flags, angle, factor, coef, state = sensor
    alpha, dt = coef[0], coef[1]
    for c in range(3):
        a = phi[c] + angle[k, c]
        raw = 0.0 if flags[1] == 0 else (a - state[0, c]) / dt
        state[0, c] = a
        state[1, c] = alpha * state[1, c] + (1.0 - alpha) * raw
        m_phi[c] = a
        m_phid[c] = state[1, c]
        m_load[c] = load[c] * factor[k, c]
    flags[1] = 1


@njit(cache=True, error_model="numpy")
def run_ticks(k0: int, k1: int, t_ns, desired, plant, arm, sensor, kind: int, sf, si, pattern, h_state, a_est,
              inv, lim, gate_st, trace, status) -> int:
    """Ticks k0 .. k1 - 1 of a run; -1 when all are done, else the tick it stopped at (status[0]:
    STOP_*).  t_ns (n,) int64 tick stamps [ns]; desired (n, 6) the reference at each tick;
    plant = (ws, bufs, iv, dt_s, pv, mus, ma, gch, ab, chain) as Plant holds them (ws holds tick
    k0's output record); arm = (controllers, plain, table, half, intervals) of arm_model_node.kernels.packed;
    sensor = (flags [on, has a previous sample], angle noise (n, 3), load factors (n, 3), (alpha, dt),
    state (previous angles, rates)) of `_sensed` (flags[0] = 0: the strategy measures the plant's values);
    inv: the CompiledInverse arrays; lim, gate_st: gate_kernel's; trace = (t_s, state, aux, delayed pulse
    widths, delayed frequencies (the output record's parts), load, commanded_pw, applied_pw, applied_f,
    debug): rows per tick."""
    ws, bufs, iv, dt, pv_p, mus_p, ma_p, gch_p, ab, chain = plant
    ctl_arm, plain, table, half, intervals = arm
    t_out, state, aux, dpw, dfr, load_out, commanded, applied_pw, applied_f, debug = trace
    n_ch = I.N_CH
    shoulder = np.empty(6)
    load = np.empty(3)
    phi = np.empty(3)
    phid = np.empty(3)
    m_phi = np.empty(3)
    m_phid = np.empty(3)
    m_load = np.empty(3)
    pw = np.empty(n_ch)
    f = np.empty(n_ch)
    out_pw = np.zeros(n_ch)
    out_f = np.zeros(n_ch)
    if k0 > 0:
        out_pw[:] = applied_pw[k0 - 1]
        out_f[:] = applied_f[k0 - 1]
    n_steps = iv[I.I_STEPS]
    for k in range(k0, k1):
        t_s = t_ns[k] * 1e-9
        t_out[k] = (k * n_steps) * dt
        state[k, :] = ws[I.W_X:I.W_X + state.shape[1]]
        aux[k, :] = ws[I.W_AUX:I.W_AUX + aux.shape[1]]
        dpw[k, :] = ws[I.W_DPW:I.W_DPW + n_ch]
        dfr[k, :] = ws[I.W_DFR:I.W_DFR + n_ch]
        x = ws[I.W_X:I.W_X + 6]
        if not shoulder_state(x, chain, shoulder) or not arm_load(shoulder, desired[k], ctl_arm, plain, table,
                                                                  half, intervals, load):
            status[0] = STOP_ARM
            return k
        load_out[k] = load
        phi[0] = -x[0]
        phi[1] = x[0] - x[1]
        phi[2] = x[1] - x[2]
        phid[0] = -x[3]
        phid[1] = x[3] - x[4]
        phid[2] = x[4] - x[5]
        if sensor[0][0] != 0:
            _sensed(k, phi, load, sensor, m_phi, m_phid, m_load)
        else:
            m_phi[:] = phi
            m_phid[:] = phid
            m_load[:] = load
        if not _strategy(kind, t_s, m_phi, m_phid, m_load, sf, si, pattern, h_state, a_est, inv, pw, f, debug[k]):
            status[0] = STOP_STRATEGY
            return k
        commanded[k] = pw
        if not gate_pass(pw, f, t_ns[k], lim, gate_st, out_pw, out_f):
            status[0] = STOP_GATE
            return k
        applied_pw[k] = out_pw
        applied_f[k] = out_f
        for c in range(n_ch):
            ws[I.W_IN + c] = out_pw[c]
            ws[I.W_IN + n_ch + c] = out_f[c]
        if I.plant_tick(ws, bufs, iv, load[0], load[1], load[2], dt, pv_p, mus_p, ma_p, gch_p, ab) != -1:
            status[0] = STOP_PLANT
            return k
    status[0] = STOP_NONE
    return -1
