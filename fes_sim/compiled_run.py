"""The boundary of the compiled run (`loop_kernel.run_ticks`): which runs it covers, packing
their parts once, running the kernel and handing its arrays to the Trace.

Covered: the built-in strategies ``none``, ``open_loop`` and PDMR / CHRELMS with their compiled
tick, the default arm model (ArmModel with a ControlPlane, any reference), the runner's gate
(no update period, no extra check), and no sensor model or the study's (NoisySensor).  Anything
else (a plug-in strategy, ``compiled=False``, another sensor model) runs in `runner.run`'s Python
loop.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from arm_model_node import kernels as arm_kernels
from arm_model_node.arm import ArmModel
from arm_model_node.fuzzy import ControlPlane
from fes_controller_node.closed_loop import Chrelms, Pdmr
from fes_controller_node.strategy import H_CHOICES, NoStimulation, OpenLoop, Strategy
from fes_msgs_py.channels import N_CHANNELS
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.timebase import tick_ns, tick_seconds
from fes_plant_node import integrate as I, layout as L
from fes_plant_node.plant import Plant
from fes_sim import gate_kernel
from fes_stimulator.safety import SafetyGate
from fes_sim import loop_kernel as K
from fes_sim.sensor_noise import NoisySensor

_OFF = np.zeros(N_CHANNELS)
#: The Trace's debug entry (runner.TRACE_DEBUG_KEYS) each compiled strategy writes per tick.
_DEBUG_KEY = {K.K_PDMR: "required_moment_nm", K.K_CHRELMS: "moment_deficit_nm"}


def _unused_inverse() -> tuple:
    """Arrays typed like a CompiledInverse's, for a strategy without one (never read)."""
    f1, f2, f3 = np.zeros(1), np.zeros((1, 1)), np.zeros((1, 1, 1))
    return (f1, f2, f3, np.zeros(1, dtype=np.int64), f2, f1, f1, f1, f1, f1, f2, f1, f2, f2, f2, f2, f1)


def strategy_parts(strategy: Strategy) -> tuple | None:
    """(kind, sf, si, pattern, h_state, a_est, inverse arrays) for `run_ticks`, or None when the
    kernel does not cover this strategy.  h_state and a_est are CHRELMS' own arrays (updated in
    place, as its compiled tick does)."""
    sf, si = np.zeros(K.N_SF), np.zeros(K.N_SI, dtype=np.int64)
    pattern, h_state, a_est, inv = np.zeros(N_CHANNELS), np.zeros(3), np.zeros(N_CHANNELS), _unused_inverse()
    kind = type(strategy)
    if kind is NoStimulation:
        return K.K_NONE, sf, si, pattern, h_state, a_est, inv
    if kind is OpenLoop:
        p = strategy.params
        sf[[K.SF_OL_START, K.SF_OL_RAMP, K.SF_OL_FREQ]] = p.start_s, p.ramp_s, p.frequency_hz
        return K.K_OPEN_LOOP, sf, si, np.array(p.pulse_width_us, dtype=np.float64), h_state, a_est, inv
    if kind not in (Pdmr, Chrelms) or strategy.compiled is None:
        return None
    c = strategy.compiled
    inv = (c.pv, c.mus, c.ma, c.gch, c.a_co, c.b_co, c.lengths, c.upper, c.ctl, c.cal.t_ca, c.ad,
           np.ascontiguousarray(c.cal.bd),
           c.cal.state, c.A, c.mm, c.jac, c.out)
    if kind is Pdmr:
        sf[K.SF_HIP_Y] = strategy.standing_hip_y_m
        si[[K.SI_STANDING, K.SI_HOLD]] = strategy.standing, strategy.hold_when_standing
        return K.K_PDMR, sf, si, pattern, h_state, a_est, inv
    sf[[K.SF_H_COEF, K.SF_LOOP_GAIN, K.SF_EST_COEF]] = (strategy.h_coefficient, strategy.loop_gain,
                                                         strategy.estimate_coefficient)
    si[[K.SI_H_MODE, K.SI_DEFICIT]] = H_CHOICES.index(strategy.h), strategy.structure == "deficit"
    return K.K_CHRELMS, sf, si, pattern, strategy.integral_nm, strategy.activation_estimate, inv


def covered(strategy: Strategy, arm: ArmModel, gate: SafetyGate, sensor: object = None) -> tuple | None:
    """strategy_parts, or None when the strategy, the arm model, the gate or the sensor model (None
    or a NoisySensor) is not covered."""
    if type(arm) is not ArmModel or type(arm.plane) is not ControlPlane:
        return None
    if sensor is not None and type(sensor) is not NoisySensor:
        return None
    if not gate_kernel.covers(gate):
        return None
    return strategy_parts(strategy)


def _sensor_arrays(sensor: NoisySensor | None, ticks: int) -> tuple:
    """loop_kernel.run_ticks' sensor tuple: the NoisySensor's draws and state (off: placeholders)."""
    if sensor is None:
        return (np.zeros(2, dtype=np.int64), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(2), np.zeros((2, 3)))
    angle, factor = sensor.draws(ticks)
    state = np.zeros((2, 3))
    if sensor.previous is not None:
        state[0] = sensor.previous
    state[1] = sensor.rate
    flags = np.array([1, sensor.previous is not None], dtype=np.int64)
    return flags, angle, factor, np.array([sensor.alpha, sensor.dt]), state


def run_compiled(strategy: Strategy, parts: tuple, plant: Plant, arm: ArmModel, gate: SafetyGate, rate_hz: float,
                 ticks: int, progress: Callable[[int, int], None] | None,
                 sensor: NoisySensor | None = None) -> tuple[dict[str, np.ndarray], int, str]:
    """Run `ticks` ticks at rate_hz in the kernel (in chunks of 1 s of ticks when `progress` is
    given, else in one call); returns (the trace arrays, the tick it stopped at or -1, the reason).
    The strategy's state ends as its own ticks would leave it (PDMR's standing latch is set here)."""
    kind, sf, si, pattern, h_state, a_est, inv = parts
    t_ns = np.array([tick_ns(k, rate_hz) for k in range(ticks)], dtype=np.int64)
    plant._prepare(_OFF, _OFF, ShoulderLoad(), 1.0 / rate_hz)              # the steps per tick
    arrays = {"t_s": np.empty(ticks), "state": np.empty((ticks, L.N_STATE)), "aux": np.empty((ticks, L.N_AUX)),
              "out_pw_us": np.empty((ticks, N_CHANNELS)), "out_f_hz": np.empty((ticks, N_CHANNELS)),
              "load": np.empty((ticks, 3)),
              "commanded_pw_us": np.empty((ticks, N_CHANNELS)), "applied_pw_us": np.empty((ticks, N_CHANNELS)),
              "applied_f_hz": np.empty((ticks, N_CHANNELS)), "debug": np.full((ticks, 3), np.nan),
              "desired": np.array([tuple(arm.reference.desired(tick_seconds(t))) for t in t_ns.tolist()],
                                  dtype=np.float64).reshape(ticks, 6)}
    trace = tuple(arrays[k] for k in ("t_s", "state", "aux", "out_pw_us", "out_f_hz", "load", "commanded_pw_us",
                                      "applied_pw_us", "applied_f_hz", "debug"))
    plant_arrays = (plant._ws, plant._bufs, plant._iv, plant.dt_s, plant._pv, plant._mus, plant._ma, plant._gch,
                    plant._ab, np.array(plant.chain_m, dtype=np.float64))
    arm_arrays = arm_kernels.packed(arm)
    sensed = _sensor_arrays(sensor, ticks)
    lim, gate_st, status = gate_kernel.packed(gate), np.zeros(gate_kernel.N_ST, dtype=np.int64), np.zeros(1, np.int64)
    chunk = max(1, round(rate_hz)) if progress else max(1, ticks)
    for k0 in range(0, ticks, chunk):
        k1 = min(ticks, k0 + chunk)
        stopped = K.run_ticks(k0, k1, t_ns, arrays["desired"], plant_arrays, arm_arrays, sensed, kind, sf, si,
                              pattern, h_state, a_est, inv, lim, gate_st, trace, status)
        if stopped >= 0:
            return arrays, stopped, K.STOP_REASONS[int(status[0])]
        if progress:
            progress(k1, ticks)
    if kind == K.K_PDMR:
        strategy.standing = bool(si[K.SI_STANDING])
    if sensor is not None:
        flags, state = sensed[0], sensed[4]
        sensor.adopt(state[0] if flags[1] else None, state[1])
    if kind in _DEBUG_KEY:
        arrays[_DEBUG_KEY[kind]] = arrays.pop("debug")
    plant._step_count += ticks * int(plant._iv[I.I_STEPS])
    return arrays, -1, ""
