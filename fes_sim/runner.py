"""In-process closed loop: plant + arm model + strategy + stimulator safety gate, no ROS.

The tick order is ARCHITECTURE.md's, so a lockstep run of the node graph reproduces it:

1. the plant's output at t_k (joint states, shoulder state);
2. the arm model answers the shoulder load for t_k;
3. the strategy answers a stimulation command stamped t_k (from joint states and load);
4. the stimulator's SafetyGate passes what is valid (`stimulation/applied`);
5. the plant integrates [t_k, t_k+1) holding the applied stimulation and the load.
"""
from __future__ import annotations

from collections.abc import Sequence
import copy
import time
from typing import Callable

import numpy as np

from arm_model_node.arm import ArmModel, ArmParams
from arm_model_node.core import reference_from_seated_pose
from arm_model_node.reference import MinJerkReference, Reference, ReferenceParams
from fes_controller_node.strategy import Measurement, Strategy
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.integrator import Integrator, default_integrator
from fes_plant_node.params import PlantParams
from fes_plant_node.plant import Plant, PlantOutput
from fes_plant_node.seated_pose import seated_pose
from fes_msgs_py.stimulation import StimulationCommand, stimulation_command
from fes_msgs_py.timebase import tick_ns, tick_seconds
from fes_sim import compiled_run
from fes_sim.run_config import RunConfig
from fes_stimulator.safety import SafetyGate


#: The strategies' per-tick debug entries a Trace keeps (each (3,) per joint [N m]; metrics, figures).
TRACE_DEBUG_KEYS = ("moment_deficit_nm", "required_moment_nm")


class _Rows(Sequence):
    """Per-tick records made on demand from a Trace's arrays (nothing per tick is retained)."""

    def __init__(self, trace: "Trace", make: Callable[[int], object]) -> None:
        self._trace, self._make = trace, make

    def __len__(self) -> int:
        return self._trace.n

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self._make(i) for i in range(*k.indices(len(self)))]
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"tick {k} of {n}")
        return self._make(k % n)


class Trace:
    """Per-tick record of a run in arrays preallocated for `capacity` ticks (sized by the run's
    duration: memory does not grow while the run goes on; 142 float64 per tick, 1.1 kB).

    ``outputs`` and ``loads`` are sequences of PlantOutput / ShoulderLoad made on demand from
    the arrays (the same values, bit for bit); ``desired`` (n, 6), ``commanded_pw_us``,
    ``applied_pw_us``, ``applied_f_hz`` (n, channels) are arrays; of the strategy's debug dict
    only TRACE_DEBUG_KEYS are kept (:meth:`debug_series`).
    """

    def __init__(self, rate_hz: float, strategy: str, capacity: int) -> None:
        self.rate_hz = rate_hz
        self.strategy = strategy
        self.capacity = capacity
        self.n = 0
        self.wall_s = 0.0
        #: commands the SafetyGate rejected during the run (GateStatus.rejected)
        self.gate_rejected = 0
        #: which loop made it: "compiled" (fes_sim.loop_kernel) or "python"
        self.loop = "compiled"
        #: why the compiled run stopped and the Python loop made the trace ("" when it did not)
        self.compiled_stop = ""
        self._chain_m: tuple[float, float, float] | None = None
        self._t_s = np.empty(capacity)
        self._load = np.empty((capacity, 3))
        self._desired = np.empty((capacity, 0))
        self._arrays: dict[str, np.ndarray] = {}
        self._debug = {k: np.full((capacity, 3), np.nan) for k in TRACE_DEBUG_KEYS}
        self._debug_present = {k: np.zeros(capacity, dtype=bool) for k in TRACE_DEBUG_KEYS}
        self.outputs: Sequence[PlantOutput] = _Rows(self, self._output)
        self.loads: Sequence[ShoulderLoad] = _Rows(self, self._load_at)

    def _column(self, name: str, value) -> np.ndarray:
        """The array of `name`, made at the first tick (its width from the first value)."""
        arr = self._arrays.get(name)
        if arr is None:
            arr = self._arrays[name] = np.empty((self.capacity, *np.shape(value)))
        return arr

    def add(self, out: PlantOutput, load: ShoulderLoad, desired, commanded, applied: StimulationCommand,
            debug: dict) -> None:
        k = self.n
        if k >= self.capacity:
            raise IndexError(f"Trace holds {self.capacity} ticks")
        if self._chain_m is None:
            self._chain_m = out.chain_m
            self._desired = np.empty((self.capacity, len(desired)))
        self._t_s[k] = out.t_s
        for name, value in (("state", out.state), ("aux", out.aux),
                            ("out_pw_us", out.applied_pulse_width_us), ("out_f_hz", out.applied_frequency_hz),
                            ("commanded_pw_us", np.asarray(commanded, dtype=float)),
                            ("applied_pw_us", applied.pulse_width_us), ("applied_f_hz", applied.frequency_hz)):
            self._column(name, value)[k] = value
        self._load[k] = (load.force_x_n, load.force_y_n, load.moment_nm)
        self._desired[k] = desired
        for key in TRACE_DEBUG_KEYS:
            if key in debug:
                self._debug_present[key][k] = True
                if debug[key] is not None:
                    values = np.asarray(debug[key], dtype=float).ravel()[:3]
                    self._debug[key][k, :values.size] = values
        self.n = k + 1

    def adopt(self, arrays: dict[str, np.ndarray], chain_m: tuple[float, float, float]) -> None:
        """Take a whole run's arrays from the compiled run (compiled_run.run_compiled), one row per
        tick: the same values `add` would have stored."""
        n = arrays["t_s"].shape[0]
        if n != self.capacity:
            raise ValueError(f"the compiled run has {n} ticks, the trace {self.capacity}")
        self._chain_m = chain_m
        self._t_s, self._load, self._desired = arrays["t_s"], arrays["load"], arrays["desired"]
        for name in ("state", "aux", "out_pw_us", "out_f_hz", "commanded_pw_us", "applied_pw_us", "applied_f_hz"):
            self._arrays[name] = arrays[name]
        for key in TRACE_DEBUG_KEYS:
            if key in arrays:
                self._debug[key] = arrays[key]
                self._debug_present[key][:] = True
        self.n = n

    def _array(self, name: str) -> np.ndarray:
        arr = self._arrays.get(name)
        return np.empty((0, 0)) if arr is None else arr[:self.n]

    def _output(self, k: int) -> PlantOutput:
        a = self._arrays
        assert self._chain_m is not None
        rows = [a[name][k] for name in ("state", "aux", "out_pw_us", "out_f_hz")]
        for r in rows:
            r.flags.writeable = False
        return PlantOutput(float(self._t_s[k]), *rows, self._chain_m)

    def _load_at(self, k: int) -> ShoulderLoad:
        return ShoulderLoad(*(float(v) for v in self._load[k]))

    commanded_pw_us = property(lambda self: self._array("commanded_pw_us"), doc="(n, channels) [us]")
    applied_pw_us = property(lambda self: self._array("applied_pw_us"), doc="(n, channels) [us]")
    applied_f_hz = property(lambda self: self._array("applied_f_hz"), doc="(n, channels) [Hz]")
    desired = property(lambda self: self._desired[:self.n], doc="(n, 6) the arm model's desired shoulder")
    load_array = property(lambda self: self._load[:self.n], doc="(n, 3): force x, y [N], moment [N m]")

    @property
    def t_s(self) -> np.ndarray:
        """Tick times [s] as every node stamps them (tick_seconds of tick_ns: the plant log's and a
        bag's times to the bit; the plant's own summed steps can differ by an ulp)."""
        return np.array([tick_seconds(tick_ns(k, self.rate_hz)) for k in range(self.n)])

    def series(self, getter: Callable[[PlantOutput], object]) -> np.ndarray:
        return np.array([getter(o) for o in self.outputs], dtype=float)

    def debug_series(self, key: str) -> np.ndarray | None:
        """The strategy's debug[key] per tick (n, 3), nan where a tick lacks it; None when no
        tick has it (key: one of TRACE_DEBUG_KEYS)."""
        present = self._debug_present[key][:self.n]
        return self._debug[key][:self.n].copy() if present.any() else None

    def deficit_nm(self) -> np.ndarray:
        """(n, 3) per tick: moment_deficit_nm, else required_moment_nm, else nan [N m]."""
        d, r = (self._debug[k][:self.n] for k in TRACE_DEBUG_KEYS)
        return np.where(self._debug_present["moment_deficit_nm"][:self.n, None], d,
                        np.where(self._debug_present["required_moment_nm"][:self.n, None], r, np.nan))


def default_reference(plant: Plant, params: ReferenceParams | None = None) -> MinJerkReference:
    """The default reference for this patient: from the plant's actual seated pose to upright
    standing of its own segment lengths (shoulder above the ankle at shank + thigh + l_sh).
    `params` gives the timing and the lean (its pose and geometry fields are replaced)."""
    return reference_from_seated_pose(seated_pose(plant), params)


def make_arm(plant: Plant, arm_params: ArmParams | None = None,
             reference: Reference | None = None) -> ArmModel:
    """Arm model whose default reference starts at the plant's actual seated pose."""
    return ArmModel(arm_params, reference if reference is not None else default_reference(plant))


def run(strategy: Strategy, config: RunConfig = RunConfig(), plant_params: PlantParams | None = None,
        arm_params: ArmParams | None = None, reference: Reference | None = None,
        sensor: Callable[[Measurement], Measurement] | None = None,
        progress: Callable[[int, int], None] | None = None,
        reference_params: ReferenceParams | None = None, integrator: Integrator | None = None,
        compiled: bool = True) -> Trace:
    """Run the closed loop; `sensor` may corrupt the measurement (noise studies).  Without a
    `reference`, the default one from the seated pose with `reference_params`' timing and lean.
    The plant integrates by `integrator` (default: the convergence study's scheme and step for
    this tick, fes_plant_node.integrator.default_integrator).

    With `compiled` (default) a run the compiled kernel covers (`compiled_run`: the built-in
    strategies, no sensor model or the study's NoisySensor) runs in it, the same bits as the Python loop; a run it does not
    cover, or one it stops (a refused LP, a command the gate rejects, a diverged plant), runs in
    the Python loop from the start (`Trace.loop` says which; `Trace.compiled_stop` why).
    `progress(k, ticks)` is called every tick in the Python loop, every simulated second in the
    kernel."""
    pp = plant_params or PlantParams()
    integ = integrator or default_integrator(1.0 / config.rate_hz, pp.activation.t_delay_s)
    plant = Plant(pp, dt_s=integ.step_s, scheme=integ.scheme)
    if reference is None:
        reference = default_reference(plant, reference_params)
    arm = make_arm(plant, arm_params, reference)
    gate = SafetyGate(watchdog_s=max(0.1, 3.0 / config.rate_hz))
    parts = compiled_run.covered(strategy, arm, gate, sensor) if compiled else None
    stop = ""
    if parts is not None:
        # the states to start again from if the kernel stops (the sensor's generator included)
        stateful = [x for x in (strategy, sensor) if x is not None]
        before = [copy.deepcopy(x.__dict__) for x in stateful]
        start = time.perf_counter()
        arrays, stopped, stop = compiled_run.run_compiled(strategy, parts, plant, arm, gate, config.rate_hz,
                                                          config.ticks, progress, sensor)  # type: ignore[arg-type]
        if stopped < 0:
            trace = Trace(config.rate_hz, strategy.name, config.ticks)
            trace.adopt(arrays, plant.chain_m)
            trace.wall_s = time.perf_counter() - start
            return trace
        stop = f"tick {stopped}: {stop}"
        for x, state in zip(stateful, before):
            x.__dict__.update(state)
        plant = Plant(pp, dt_s=integ.step_s, scheme=integ.scheme)
    trace = _python_loop(strategy, config, plant, arm, gate, sensor, progress)
    trace.compiled_stop = stop
    return trace


def _python_loop(strategy: Strategy, config: RunConfig, plant: Plant, arm: ArmModel, gate: SafetyGate,
                 sensor: Callable[[Measurement], Measurement] | None,
                 progress: Callable[[int, int], None] | None) -> Trace:
    """The closed loop tick by tick in Python (the compiled run's oracle)."""
    trace = Trace(config.rate_hz, strategy.name, config.ticks)
    trace.loop = "python"
    dt = 1.0 / config.rate_hz
    out = plant.output()
    start = time.perf_counter()
    for k in range(config.ticks):
        t_ns = tick_ns(k, config.rate_hz)
        t_s = t_ns * 1e-9
        load, desired = arm.load_and_desired(t_s, out.shoulder_state)
        m = Measurement(t_s, out.joint_angle_tuple_rad, out.joint_rate_tuple_rad_s, load)
        stim = strategy.command(sensor(m) if sensor else m)
        applied = gate.submit(stimulation_command(stim.pulse_width_us, stim.frequency_hz, t_ns), t_ns).output
        trace.add(out, load, desired, stim.pulse_width_us, applied, stim.debug)
        out = plant.step(applied.pulse_width_us, applied.frequency_hz, load, dt)
        if progress:
            progress(k + 1, config.ticks)
    trace.wall_s = time.perf_counter() - start
    trace.gate_rejected = gate.status().rejected
    return trace
