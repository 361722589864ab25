"""The SafetyGate's path for a valid command, compiled (numba), for the in-process run kernel
(``fes_sim.loop_kernel``).

What it covers is what a closed-loop run with one command per tick takes: the checks of
``stimulation_command`` + ``SafetyGate.check`` (finite values; 0 <= pulse width <= max and 0
or >= the device floor; 0 <= current <= max; frequency 0 or in [min, max]), and for a command
that passes them ``SafetyGate.submit``'s answer: the ramp up after the start and the rate of
rise (``ramps.rise_limited``, ``ramps.with_pulse_widths``), with no update period (the
simulation's, DeviceLimits default 0).  A command with any problem is *not* handled here:
`gate_pass` answers False and the caller runs the whole run through the Python gate instead
(rejection, hold, watchdog, ramp down), so nothing here can pass what the gate would not.
``SafetyGate`` is the oracle (``tests/test_loop_kernel.py``: the same bits).

Units: pulse widths [us], frequencies [Hz], currents [mA], stamps [ns].
"""
from __future__ import annotations

import numpy as np

from fes_msgs_py.stimulation import DEFAULT_CURRENT_MA
from fes_plant_node.jit import njit
from fes_stimulator.safety import SafetyGate

# --- limits vector `lim` of gate_pass
G_PW_MAX, G_PW_FLOOR, G_I_MAX, G_F_MIN, G_F_MAX, G_CURRENT, G_RISE, G_RAMP_UP_RATE, G_RAMP_UP_NS = range(9)
N_LIM = 9
# --- state vector `st` (int64): started (0/1), resume stamp [ns], last shaped stamp [ns]
S_STARTED, S_RESUME_NS, S_SHAPED_NS = range(3)
N_ST = 3


def covers(gate: SafetyGate) -> bool:
    """Whether `gate_pass` is this gate's valid path: no update period, no extra check."""
    return gate.limits.min_update_period_ns == 0 and gate.extra_check is None


def packed(gate: SafetyGate) -> np.ndarray:
    """The limits vector of `gate_pass` for a fresh gate it `covers`; ValueError for another."""
    lim, ramps = gate.limits, gate.ramps
    if not covers(gate):
        raise ValueError("gate_kernel covers a gate without update period and extra check only")
    out = np.zeros(N_LIM)
    out[[G_PW_MAX, G_PW_FLOOR, G_I_MAX, G_F_MIN, G_F_MAX, G_CURRENT, G_RISE, G_RAMP_UP_RATE, G_RAMP_UP_NS]] = (
        lim.pulse_width_max_us, lim.pulse_width_min_nonzero_us, lim.current_max_ma, lim.frequency_min_hz,
        lim.frequency_max_hz, DEFAULT_CURRENT_MA, ramps.rise_rate_max_us_per_s,
        lim.pulse_width_max_us / ramps.ramp_up_s, round(ramps.ramp_up_s * 1e9))
    return out


@njit(cache=True, error_model="numpy")
def _floored(pw: float, floor: float) -> float:
    return 0.0 if pw < floor else pw


@njit(cache=True, error_model="numpy")
def gate_pass(pw: np.ndarray, f: np.ndarray, stamp_ns: int, lim: np.ndarray, st: np.ndarray, out_pw: np.ndarray,
              out_f: np.ndarray) -> bool:
    """The gate's output for the command (pw, f) stamped stamp_ns into out_pw, out_f (which hold
    the last output, zeros before the first); st is updated.  False, nothing changed, when
    the command has a problem the gate would reject it for."""
    n = pw.shape[0]
    for c in range(n):
        p, fc = pw[c], f[c]
        if not (abs(p) < np.inf and abs(fc) < np.inf):
            return False
        if not 0.0 <= p <= lim[G_PW_MAX] or 0.0 < p < lim[G_PW_FLOOR]:
            return False
        cur = lim[G_CURRENT] if p > 0 and fc > 0 else 0.0
        if not 0.0 <= cur <= lim[G_I_MAX]:
            return False
        if fc != 0.0 and not lim[G_F_MIN] <= fc <= lim[G_F_MAX]:
            return False
    if st[S_STARTED] == 0:
        st[S_STARTED] = 1
        st[S_RESUME_NS] = stamp_ns
        st[S_SHAPED_NS] = stamp_ns
    rate = lim[G_RISE]
    if stamp_ns - st[S_RESUME_NS] < lim[G_RAMP_UP_NS]:
        rate = min(rate, lim[G_RAMP_UP_RATE])
    step = rate * max(0.0, (stamp_ns - st[S_SHAPED_NS]) / 1e9)
    st[S_SHAPED_NS] = max(st[S_SHAPED_NS], stamp_ns)
    limited = False
    for c in range(n):
        top = out_pw[c] + step
        if pw[c] <= top:
            out_pw[c] = pw[c]
        else:
            out_pw[c] = _floored(top, lim[G_PW_FLOOR])
            limited = limited or out_pw[c] != pw[c]
    for c in range(n):
        out_f[c] = f[c] if not limited or out_pw[c] > 0 else 0.0
    return True
