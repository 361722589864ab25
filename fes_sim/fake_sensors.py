"""What ``fes-fake-sensors`` sends (no ROS): a seated-then-rising patient, sample by sample.

The trajectory is an in-process run of the emulated patient (``fes_sim.runner.run``) with a
strategy: per tick the joint angles [rad] and rates [rad/s] (``joint_states``), the shoulder
state (``shoulder_state``) and the load the arms put on the handles (``handle_wrench``, what
load cells give).  :class:`SampleSchedule` says which sample goes out at the n-th sensor tick:
the first one (seated) until the rise begins, then the run tick by tick, then its last one
(standing) for as long as the driver runs.
"""
from __future__ import annotations

from dataclasses import dataclass

from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState


@dataclass(frozen=True)
class SensorSample:
    """One sensor tick: joint angles [rad], joint rates [rad/s] (ankle, knee, hip;
    fes_msgs_py/joints.py signs), the shoulder state and the handle load."""

    joint_angle_rad: tuple[float, float, float]
    joint_rate_rad_s: tuple[float, float, float]
    shoulder: ShoulderState
    load: ShoulderLoad


def rising_trajectory(strategy: str, duration_s: float, rate_hz: float) -> list[SensorSample]:
    """The samples at rate_hz [Hz] of an in-process run of duration_s [s] of the paper's patient
    with the strategy (a name of the registry); ValueError for a bad name, duration or rate."""
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run

    trace = run(make_strategy(strategy, rate_hz=rate_hz), RunConfig(duration_s, rate_hz))
    return [SensorSample(tuple(o.joint_angle_rad), tuple(o.joint_rate_rad_s), o.shoulder_state, load)
            for o, load in zip(trace.outputs, trace.loads)]


class SampleSchedule:
    """The sample of each sensor tick: seated until :meth:`rise` is called, then seated for
    seated_s [s] more, the trajectory at its rate, and its last sample from then on."""

    def __init__(self, samples: list[SensorSample], rate_hz: float, seated_s: float) -> None:
        if not samples:
            raise ValueError("SampleSchedule needs at least one sample")
        if not seated_s >= 0.0:
            raise ValueError(f"seated_s must be >= 0 s, got {seated_s!r}")
        self.samples = samples
        self.rate_hz = float(rate_hz)
        self.seated_ticks = round(seated_s * rate_hz)
        self.rise_tick: int | None = None        # the sensor tick of rise() [-]

    def rise(self, n: int) -> None:
        """The rise begins seated_s after sensor tick n (the first call counts)."""
        if self.rise_tick is None:
            self.rise_tick = n

    def sample(self, n: int) -> SensorSample:
        """The sample of sensor tick n (0 = the driver's first)."""
        if self.rise_tick is None:
            return self.samples[0]
        k = n - self.rise_tick - self.seated_ticks
        return self.samples[min(max(k, 0), len(self.samples) - 1)]
