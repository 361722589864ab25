"""In-process closed loop: plant + arm model + strategy + stimulator safety gate, no ROS.

The tick order is ARCHITECTURE.md's, so a lockstep run of the node graph reproduces it:

1. the plant's output at t_k (joint states, shoulder state);
2. the arm model answers the shoulder load for t_k;
3. the strategy answers a stimulation command stamped t_k (from joint states and load);
4. the stimulator's SafetyGate passes what is valid (`stimulation/applied`);
5. the plant integrates [t_k, t_k+1) holding the applied stimulation and the load.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable

import numpy as np

from arm_model_node.arm import ArmModel, ArmParams
from arm_model_node.core import reference_from_seated_pose
from arm_model_node.reference import MinJerkReference, Reference, ReferenceParams
from fes_controller_node.strategy import Measurement, Strategy
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.params import PlantParams
from fes_plant_node.plant import Plant, PlantOutput
from fes_plant_node.seated_pose import seated_pose
from fes_msgs_py.stimulation import StimulationCommand, stimulation_command
from fes_msgs_py.timebase import tick_ns, tick_seconds
from fes_sim.run_config import RunConfig
from fes_stimulator.safety import SafetyGate


@dataclass
class Trace:
    """Per-tick record of a run (arrays over ticks; see `as_arrays`)."""

    rate_hz: float
    strategy: str
    outputs: list[PlantOutput] = field(default_factory=list)
    loads: list[ShoulderLoad] = field(default_factory=list)
    desired: list[tuple[float, ...]] = field(default_factory=list)
    commanded_pw_us: list[np.ndarray] = field(default_factory=list)
    applied_pw_us: list[tuple[float, ...]] = field(default_factory=list)
    applied_f_hz: list[tuple[float, ...]] = field(default_factory=list)
    debug: list[dict] = field(default_factory=list)
    wall_s: float = 0.0

    def add(self, out: PlantOutput, load: ShoulderLoad, desired, commanded, applied: StimulationCommand,
            debug: dict) -> None:
        self.outputs.append(out)
        self.loads.append(load)
        self.desired.append(tuple(desired))
        self.commanded_pw_us.append(np.asarray(commanded, dtype=float))
        self.applied_pw_us.append(applied.pulse_width_us)
        self.applied_f_hz.append(applied.frequency_hz)
        self.debug.append(debug)

    @property
    def t_s(self) -> np.ndarray:
        """Tick times [s] as every node stamps them (tick_seconds of tick_ns: the plant log's and a
        bag's times to the bit; the plant's own summed steps can differ by an ulp)."""
        return np.array([tick_seconds(tick_ns(k, self.rate_hz)) for k in range(len(self.outputs))])

    def series(self, getter: Callable[[PlantOutput], object]) -> np.ndarray:
        return np.array([getter(o) for o in self.outputs], dtype=float)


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
        reference_params: ReferenceParams | None = None) -> Trace:
    """Run the closed loop; `sensor` may corrupt the measurement (noise studies).  Without a
    `reference`, the default one from the seated pose with `reference_params`' timing and lean."""
    plant = Plant(plant_params)
    if reference is None:
        reference = default_reference(plant, reference_params)
    arm = make_arm(plant, arm_params, reference)
    gate = SafetyGate(watchdog_s=max(0.1, 3.0 / config.rate_hz))
    trace = Trace(config.rate_hz, strategy.name)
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
    return trace
