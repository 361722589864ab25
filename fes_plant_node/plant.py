"""In-process API of the plant: initialise seated, step a tick, read the output record.

    plant = Plant()                       # seated static equilibrium, t = 0
    out = plant.step(pulse_width_us, frequency_hz, ShoulderLoad(...), duration_s=0.01)

Inputs are held over the tick; the plant integrates inside by a fixed-step scheme at dt_s
(integrator.py: by default the convergence study's, docs/INTEGRATOR.md).  Same inputs give the
same output bytes (fixed step, no randomness, no threads).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np

from . import layout as L, solution_cache
from .dynamics import channel_drive, rhs
from . import integrate as I
from .integrate import evaluate_output, plant_tick, plant_ticks, rhs_repeat
from .integrator import DEFAULT_SCHEME, DEFAULT_STEP_S, Integrator
from fes_msgs_py.channels import N_CHANNELS
from fes_msgs_py.joints import joint_from_segment, joint_row_from_segment
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from .params import N_MUSCLES, PlantParams
from .segments import inertia_coefficients


class SimulationDiverged(RuntimeError):
    """The integration produced a non-finite or runaway state."""


# slices of an output record (the first integrate.W_RECORD values of Plant._ws): state, aux,
# delayed pulse widths, delayed frequencies
_IO_X = slice(I.W_X, I.W_X + L.N_STATE)
_IO_AUX = slice(I.W_AUX, I.W_AUX + L.N_AUX)
_IO_DPW = slice(I.W_DPW, I.W_DPW + N_CHANNELS)
_IO_DFR = slice(I.W_DFR, I.W_DFR + N_CHANNELS)


def _point(theta, lengths: tuple[float, ...], n: int) -> tuple[float, float]:
    """The chain point after n segments (x, y) [m]: sum_k l_k (sin, cos) theta_k."""
    th = theta.tolist() if isinstance(theta, np.ndarray) else theta
    x = y = 0.0
    for k in range(n):
        x += lengths[k] * math.sin(th[k])
        y += lengths[k] * math.cos(th[k])
    return x, y


def _velocity(theta: list[float], omega: list[float], lengths: tuple[float, ...]) -> tuple[float, float]:
    """The shoulder's velocity (x, y) [m/s]: sum_k l_k omega_k (cos, -sin) theta_k."""
    vx = vy = 0.0
    for k in range(3):
        vx += lengths[k] * math.cos(theta[k]) * omega[k]
        vy += lengths[k] * math.sin(theta[k]) * omega[k]
    return vx, -vy


@dataclass(frozen=True)
class PlantOutput:
    """Everything the plant reports at time t_s, computed lazily from one state/aux snapshot.

    Angles follow fes_msgs_py/joints.py; joint arrays are (ankle, knee, hip), muscle arrays follow
    params.MUSCLE_GROUPS, channel arrays fes_msgs_py.channels.CHANNELS.  Points are (x, y) [m] from the
    ankle.  Forces act on the body: seat force on the hip, ground reaction on the foot.
    """

    t_s: float
    state: np.ndarray                 # layout.py state vector (read-only copy)
    aux: np.ndarray                   # layout.AUX_* vector (read-only copy)
    applied_pulse_width_us: np.ndarray  # what the muscles see now (after the 25 ms delay)
    applied_frequency_hz: np.ndarray
    chain_m: tuple[float, float, float]  # l_shank, l_thigh, l_hip->shoulder [m]

    def _aux(self, base: int, n: int = N_MUSCLES) -> np.ndarray:
        return self.aux[base:base + n]

    theta_rad = property(lambda self: self.state[L.TH:L.TH + 3], doc="segment angles [rad]")
    theta_dot_rad_s = property(lambda self: self.state[L.OM:L.OM + 3], doc="segment rates [rad/s]")
    theta_ddot_rad_s2 = property(lambda self: self._aux(L.AUX_THDD, 3), doc="[rad/s^2]")
    activation = property(lambda self: self._aux(L.AUX_A), doc="non-fatigued activation a [-]")
    activation_fatigued = property(lambda self: self._aux(L.AUX_AFAT), doc="a * fit [-] (A5)")
    fitness = property(lambda self: self.state[L.FIT:L.FIT + N_MUSCLES], doc="fit [-] (A3)")
    muscle_length_m = property(lambda self: self._aux(L.AUX_LEN), doc="(A8) [m]")
    muscle_velocity_m_s = property(lambda self: self._aux(L.AUX_VEL), doc="(A9) [m/s], < 0 shortening")
    muscle_force_n = property(lambda self: self._aux(L.AUX_F), doc="[N]")
    moment_active_nm = property(lambda self: self._aux(L.AUX_MACT, 3), doc="[N m]")
    moment_elastic_nm = property(lambda self: self._aux(L.AUX_MELA, 3), doc="(A12) [N m]")
    moment_viscous_nm = property(lambda self: self._aux(L.AUX_MVIS, 3), doc="(A11) [N m]")
    seat_force_n = property(lambda self: (float(self.aux[L.AUX_SEAT]), float(self.aux[L.AUX_SEAT + 1])))
    seat_penetration_m = property(lambda self: float(self.aux[L.AUX_PEN]))
    seat_contact = property(lambda self: bool(self.aux[L.AUX_CONTACT]))
    hip_sliding = property(lambda self: bool(self.aux[L.AUX_SLIDE]))
    ground_reaction_n = property(lambda self: (float(self.aux[L.AUX_GRF]), float(self.aux[L.AUX_GRF + 1])))
    cop_m = property(lambda self: float(self.aux[L.AUX_COP]), doc="COP x from the ankle [m]")
    cop_ok = property(lambda self: bool(self.aux[L.AUX_ROLL_OK]), doc="(A14) holds")
    foot_slip_ok = property(lambda self: bool(self.aux[L.AUX_SLIP_OK]), doc="(A15) holds")

    @property
    def joint_angle_rad(self) -> np.ndarray:
        """(ankle, knee, hip) [rad]: + plantarflexion, + flexion, + extension."""
        return joint_from_segment(self.theta_rad)

    @property
    def joint_rate_rad_s(self) -> np.ndarray:
        """(ankle, knee, hip) rates [rad/s], signs as joint_angle_rad."""
        return joint_from_segment(self.theta_dot_rad_s)

    @property
    def joint_angle_tuple_rad(self) -> tuple[float, float, float]:
        """joint_angle_rad as floats (what a Measurement holds; no array built)."""
        return joint_row_from_segment(*self.state[L.TH:L.TH + 3].tolist())

    @property
    def joint_rate_tuple_rad_s(self) -> tuple[float, float, float]:
        """joint_rate_rad_s as floats (what a Measurement holds; no array built)."""
        return joint_row_from_segment(*self.state[L.OM:L.OM + 3].tolist())

    knee_m = property(lambda self: _point(self.theta_rad, self.chain_m, 1))
    hip_m = property(lambda self: _point(self.theta_rad, self.chain_m, 2))
    shoulder_m = property(lambda self: _point(self.theta_rad, self.chain_m, 3))

    @property
    def shoulder_velocity_m_s(self) -> tuple[float, float]:
        return _velocity(self.theta_rad.tolist(), self.theta_dot_rad_s.tolist(), self.chain_m)

    @property
    def shoulder_state(self) -> ShoulderState:
        """What the arm model senses (shoulder position, trunk inclination, their rates)."""
        th_om = self.state[L.TH:L.OM + 3].tolist()       # theta then omega (layout.py)
        th, om = th_om[:3], th_om[3:]
        (x, y), (vx, vy) = _point(th, self.chain_m, 3), _velocity(th, om, self.chain_m)
        return ShoulderState(x, y, th[2], vx, vy, om[2])

    @property
    def moment_total_nm(self) -> np.ndarray:
        return self.moment_active_nm + self.moment_elastic_nm + self.moment_viscous_nm


def _channel_array(name: str, values, *, upper: float = math.inf) -> np.ndarray:
    """Channel values as an array; every one finite, >= 0 and < upper, else ValueError."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (N_CHANNELS,):
        raise ValueError(f"{name} needs {N_CHANNELS} channel values, got shape {arr.shape}")
    for k, v in enumerate(arr.tolist()):
        if not (0.0 <= v < upper):                     # also False for NaN and inf
            bound = f" and < {upper}" if math.isfinite(upper) else ""
            raise ValueError(f"{name}[{k}] must be finite, >= 0{bound}; got {v!r}")
    return arr


def _steps(duration_s: float, dt_s: float, what: str) -> int:
    n = round(duration_s / dt_s)
    if not math.isfinite(duration_s) or duration_s < 0 or abs(n * dt_s - duration_s) > 1e-9:
        raise ValueError(f"{what} = {duration_s!r} s must be a non-negative multiple of dt_s = {dt_s} s")
    return n


class Plant:
    """The direct dynamic model of one half body (Appendix I) with its integrator."""

    def __init__(self, params: PlantParams | None = None, dt_s: float = DEFAULT_STEP_S,
                 shoulder_load: ShoulderLoad | None = None,
                 initial_theta_rad: tuple[float, float, float] | None = None,
                 scheme: str = DEFAULT_SCHEME) -> None:
        """Start at rest in the seated static equilibrium under `shoulder_load`, or at rest in
        the pose `initial_theta_rad` (segment angles, seat anchor under the hip).  `scheme` at
        `dt_s` integrates (integrator.SCHEMES; dt_s must divide T_del and every tick stepped)."""
        try:
            self.integrator = Integrator(scheme, dt_s)
        except ValueError as exc:
            raise ValueError(str(exc).replace("step_s", "dt_s")) from None
        self.params = params or PlantParams()
        self.dt_s = dt_s
        self._pv, self._mus, self._ma, self._gch = L.pack(self.params)
        self._ab = np.zeros((4, 3))           # inertia coefficients a (rows 0-2) and b (row 3)
        self._a, self._b = self._ab[:3], self._ab[3]
        inertia_coefficients(self._pv, self._a, self._b)
        n_delay = _steps(self.params.activation.t_delay_s, dt_s, "activation.t_delay_s")
        self._bufs = np.zeros((2, n_delay, N_CHANNELS))   # the delay line: pulse widths, frequencies
        self._buf_pw, self._buf_f = self._bufs[0], self._bufs[1]
        # integrate.plant_tick's packed layout: one work vector (the output record first, one
        # copy per record) and one integer vector
        self._ws = np.zeros(I.N_WS)
        self._iv = np.zeros(I.N_IV, dtype=np.int64)
        self._iv[I.I_SCHEME] = self.integrator.code
        self._buf_pos = self._iv[I.I_POS:I.I_POS + 1]
        ws = self._ws
        self._x = ws[I.W_X:I.W_X + L.N_STATE]
        self._aux = ws[I.W_AUX:I.W_AUX + L.N_AUX]
        self._dpw = ws[I.W_DPW:I.W_DPW + N_CHANNELS]
        self._dfr = ws[I.W_DFR:I.W_DFR + N_CHANNELS]
        self._pw = ws[I.W_PW:I.W_PW + N_CHANNELS]
        self._fr = ws[I.W_FR:I.W_FR + N_CHANNELS]
        self._pw_in = ws[I.W_IN:I.W_IN + N_CHANNELS]
        self._fr_in = ws[I.W_IN + N_CHANNELS:I.W_IN + 2 * N_CHANNELS]
        self._load = ws[I.W_LOAD:I.W_LOAD + 3]
        self._anchor = ws[I.W_ANCHOR:I.W_ANCHOR + 1]
        self._xdot = ws[I.W_XDOT:I.W_XDOT + L.N_STATE]
        self._x_before = ws[I.W_XBEFORE:I.W_XBEFORE + L.N_STATE]
        self._tick_duration_s = math.nan          # the duration iv[I_STEPS] was computed for
        self._chain = (self.params.segments.length_m[0], self.params.segments.length_m[1],
                       self.params.segments.shoulder_m)
        if initial_theta_rad is None:
            self._x[:], anchor = seated_equilibrium(self.params, shoulder_load or ShoulderLoad())
        else:
            theta = np.asarray(initial_theta_rad, dtype=np.float64)
            if theta.shape != (3,) or not np.all(np.isfinite(theta)):
                raise ValueError(f"initial_theta_rad needs 3 finite angles, got {initial_theta_rad!r}")
            self._x[:] = seated_state(theta)
            anchor = _point(theta, self._chain, 2)[0]
        self._anchor[0] = anchor
        self._step_count = 0
        self._set_load(shoulder_load or ShoulderLoad())

    @property
    def t_s(self) -> float:
        return self._step_count * self.dt_s

    @property
    def chain_m(self) -> tuple[float, float, float]:
        """l_shank, l_thigh, l_hip->shoulder [m] (every PlantOutput's chain_m)."""
        return self._chain

    @property
    def state(self) -> np.ndarray:
        """A copy of the continuous state (layout.py) for tests and diagnostics."""
        return self._x.copy()

    def _set_load(self, load: ShoulderLoad) -> None:
        self._load[:] = (load.force_x_n, load.force_y_n, load.moment_nm)

    def step(self, pulse_width_us, frequency_hz, shoulder: ShoulderLoad, duration_s: float) -> PlantOutput:
        """Hold the channel input and shoulder load for duration_s, integrate, return the output.

        One compiled call per tick (integrate.plant_tick: input check, the steps, the output)."""
        n = self._prepare(pulse_width_us, frequency_hz, shoulder, duration_s)
        fail = plant_tick(self._ws, self._bufs, self._iv, shoulder.force_x_n, shoulder.force_y_n,
                          shoulder.moment_nm, self.dt_s, self._pv, self._mus, self._ma, self._gch, self._ab)
        self._check(fail)
        self._step_count += n
        return self._record()

    def hold(self, pulse_width_us, frequency_hz, shoulder: ShoulderLoad, duration_s: float,
             n_ticks: int) -> np.ndarray:
        """n_ticks of step() with the same input, in one compiled call (integrate.plant_ticks);
        returns the output records as rows (n_ticks, state + aux + delayed pulse widths and
        frequencies: PlantOutput's arrays side by side, read-only).  The same bits as n_ticks
        calls of step() (tests/test_plant_tick.py)."""
        if not (isinstance(n_ticks, int) and n_ticks >= 0):
            raise ValueError(f"n_ticks must be an int >= 0, got {n_ticks!r}")
        n = self._prepare(pulse_width_us, frequency_hz, shoulder, duration_s)
        records = np.empty((n_ticks, I.W_RECORD))
        fail = plant_ticks(self._ws, self._bufs, self._iv, shoulder.force_x_n, shoulder.force_y_n,
                           shoulder.moment_nm, self.dt_s, self._pv, self._mus, self._ma, self._gch, self._ab,
                           records)
        done = n_ticks if fail == -1 else int(self._iv[I.I_FAIL_TICK])
        self._step_count += n * done
        self._check(fail)
        records.flags.writeable = False
        return records

    def _prepare(self, pulse_width_us, frequency_hz, shoulder: ShoulderLoad, duration_s: float) -> int:
        """Write the input where plant_tick checks it; the internal steps of duration_s."""
        if not isinstance(shoulder, ShoulderLoad):
            raise TypeError(f"shoulder must be a ShoulderLoad, got {type(shoulder).__name__}")
        for dest, values, name in ((self._pw_in, pulse_width_us, "pulse_width_us"),
                                   (self._fr_in, frequency_hz, "frequency_hz")):
            try:                                          # the values are checked in plant_tick
                if type(values) is np.ndarray and values.shape == (N_CHANNELS,):
                    dest[:] = values
                elif type(values) in (tuple, list) and len(values) == N_CHANNELS:
                    dest[:] = values                      # e.g. a StimulationCommand's tuples
                else:
                    raise ValueError
            except (ValueError, TypeError):
                dest[:] = _channel_array(name, values)    # converts, or raises naming the problem
        if duration_s != self._tick_duration_s:
            self._iv[I.I_STEPS] = _steps(duration_s, self.dt_s, "duration_s")
            self._tick_duration_s = duration_s
        return int(self._iv[I.I_STEPS])

    def _check(self, fail: int) -> None:
        """Raise for plant_tick's answer: a refused input (naming it) or a diverged step."""
        if fail == I.BAD_INPUT:                           # raises, naming the channel and the value
            _channel_array("pulse_width_us", self._pw_in)
            _channel_array("frequency_hz", self._fr_in, upper=I.F_MAX_HZ)   # (A4): f < 100 Hz
            raise RuntimeError("plant_tick refused an input _channel_array accepts")
        if fail >= 0:
            x_before = self._x_before
            t_fail = self.t_s + (fail + 1) * self.dt_s
            raise SimulationDiverged(
                f"plant diverged at t = {t_fail:.4f} s (step {fail + 1} of this tick); state at the "
                f"start of the tick: theta = {np.round(x_before[0:3], 4).tolist()} rad, "
                f"omega = {np.round(x_before[3:6], 4).tolist()} rad/s, shoulder load = "
                f"{self._load.tolist()}, pulse widths = {self._pw.tolist()} us")

    def output(self) -> PlantOutput:
        """The output record at the current time (no state change)."""
        evaluate_output(self._x, self._anchor, self._buf_pw, self._buf_f, self._buf_pos, self._pw,
                        self._fr, self._load, self._pv, self._mus, self._ma, self._gch, self._a,
                        self._b, self._aux, self._xdot, self._dpw, self._dfr)
        return self._record()

    def rhs_seconds(self, n: int = 20_000, repeat: int = 1, clock=time.perf_counter) -> float:
        """Seconds of `clock` (default wall; time.thread_time: this thread's CPU) per evaluation of
        the right-hand side at the current state and delayed input: the mean of n in one compiled
        loop, the lowest of `repeat` such loops (benchmarks on a shared machine; the state is not
        changed)."""
        if n < 1 or repeat < 1:
            raise ValueError(f"n and repeat must be >= 1, got {n!r}, {repeat!r}")
        drive, lam = np.empty(N_CHANNELS), np.empty(N_CHANNELS)
        channel_drive(self._dpw, self._dfr, self._pv, drive, lam)
        args = (self._x.copy(), drive, lam, self._load, self._anchor[0], self._pv, self._mus, self._ma,
                self._gch, self._a, self._b, np.empty(L.N_STATE), np.empty(L.N_AUX))
        rhs_repeat(1, *args)                    # loaded or compiled outside the timing
        best = math.inf
        for _ in range(repeat):
            start = clock()
            rhs_repeat(n, *args)
            best = min(best, (clock() - start) / n)
        return best

    def _record(self) -> PlantOutput:
        io = self._ws[:I.W_RECORD].copy()
        io.flags.writeable = False
        return PlantOutput(self.t_s, io[_IO_X], io[_IO_AUX], io[_IO_DPW], io[_IO_DFR], self._chain)


def seated_state(theta_rad) -> np.ndarray:
    """State vector at rest in pose theta: no calcium, full fitness."""
    x = np.zeros(L.N_STATE)
    x[L.TH:L.TH + 3] = theta_rad
    x[L.FIT:L.FIT + N_MUSCLES] = 1.0
    return x


def seated_equilibrium(params: PlantParams, load: ShoulderLoad = ShoulderLoad()) -> tuple[np.ndarray, float]:
    """The static seated pose the body sinks into (MODEL.md "Seat"): theta_ddot = 0 at rest.

    Muscles inactive, shank inclined forward by SeatParams.seated_shank_deg (theta1, feet
    placed back: MODEL.md's revised seated pose); the thigh angle, the HAT angle and the seat
    anchor (static friction) are solved for.  Returns (state, anchor_x_m).  Raises if no
    equilibrium exists or it needs more than static friction.
    """
    th1 = params.seated_theta1_rad
    pv, mus, ma, gch = L.pack(params)
    a, b = np.zeros((3, 3)), np.zeros(3)
    inertia_coefficients(pv, a, b)
    load_v = np.array([load.force_x_n, load.force_y_n, load.moment_nm])
    zeros = np.zeros(N_CHANNELS)
    aux = np.empty(L.N_AUX)

    def residual(z):
        x = seated_state((th1, z[0], z[1]))
        xdot = np.empty(L.N_STATE)
        rhs(x, zeros, zeros, load_v, z[2], pv, mus, ma, gch, a, b, xdot, aux)
        return xdot[L.OM:L.OM + 3].copy()

    # start 1.4 cm into the seat (hip lower than the knee) so that the contact acts
    l1, l2 = params.segments.length_m[:2]
    z0 = np.array([-math.pi / 2 - 0.028, 0.0, l1 * math.sin(th1) - l2])
    key = solution_cache.problem_key("seated_equilibrium", pv, mus, ma, gch, np.array([th1]), z0, load_v)
    cached = solution_cache.load_solution(key)
    if cached is None:
        from scipy.optimize import fsolve    # here: a cached pose needs no scipy (0.5-1 s of imports)
        z, _, _, msg = fsolve(residual, z0, full_output=True, xtol=1e-14)
    else:
        z, msg = cached, "cached"
    worst = float(np.max(np.abs(residual(z))))
    if worst > 1e-8:
        raise RuntimeError(f"no seated static equilibrium found for these parameters "
                           f"(residual {worst:.3g} rad/s^2): {msg}")
    if aux[L.AUX_SLIDE] or not aux[L.AUX_CONTACT]:
        raise RuntimeError("the seated equilibrium would need the hip to slide or leave the seat")
    if cached is None:
        solution_cache.store_solution(key, z)
    return seated_state((th1, z[0], z[1])), float(z[2])
