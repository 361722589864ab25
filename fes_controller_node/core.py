"""The controller node's logic without ROS: rejects bad ``joint_states`` and ``handle_wrench``
(``fes_msgs_py.inputs``), pairs the valid ones of one stamp, asks the strategy once per stamp
and caches the answer."""
from __future__ import annotations

from typing import Any

from fes_controller_node.strategy import Measurement, Strategy
from fes_msgs_py.inputs import InputGuard, InputPolicy, StampCheck, combined_status
from fes_msgs_py.plausible import HandleLoadPlausible, JointStatesPlausible, Plausibility
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import StimulationCommand, stimulation_command
from fes_msgs_py.timebase import RunStart, tick_seconds


class ControllerCore:
    """joint_states (+ handle_wrench when the strategy uses it) of one stamp -> one stimulation
    command stamped alike.  A strategy that does not read the handle load (`uses_handle_load`
    False: none, open_loop, pdmr) answers from joint_states alone, a hop earlier.

    The strategy is asked once per stamp, in stamp order; a stamp seen again (the plant
    republishes a tick nobody answered) gets the cached command again, and so does a newer stamp
    of the same run time (a realtime plant restamps a republished tick 0 with the wall clock and
    announces the new start in its tag: the cached command, stamped anew); stamps older than the
    last answered one are ignored (counted).  Partial pairs older than the newest answered
    stamp are dropped.  The strategy's time ``Measurement.t_s`` is the run time of the stamp
    (``fes_msgs_py.timebase.RunStart``: from the first stamp answered), so a time-triggered
    pattern starts at its beginning also with wall-clock stamps (realtime, sensor drivers).

    Inputs from messages come through :meth:`on_joints_input` / :meth:`on_load_input`: a
    decoded value or the ``InputError`` of its decoder.  A malformed or implausible one (also a
    stamp more than ``policy.max_stamp_skew_s`` behind the node clock: ``StampCheck``) is counted
    per reason and dropped before it reaches the pairing, the cache or the strategy; a stamp ahead
    of the newest the plant can have sent is refused (``stamp_ahead``), or in lockstep held until
    the sim clock reaches it (:meth:`on_clock`), so a stamp from the future never becomes the last
    answered one and the plant's next tick is always answered.  Only a valid input is answered (a
    repeated stamp's cached answer too), so no command follows stale or invalid data;
    :meth:`status` is ERROR after ``policy.sensor_timeout_s`` without valid joint_states (or,
    for a strategy reading the handle load, without a valid handle_wrench).  With
    ``plausibility`` (the node always gives it) physically impossible inputs are refused too
    (reason ``implausible``: rates that do not fit the angles, loads beyond the arms').
    """

    def __init__(self, strategy: Strategy, policy: InputPolicy | None = None, start_steady_ns: int = 0,
                 plausibility: Plausibility | None = None) -> None:
        self.strategy = strategy
        self.needs_load = bool(strategy.uses_handle_load)
        self._joints: dict[int, tuple[tuple[float, float, float], tuple[float, float, float], int | None]] = {}
        self._loads: dict[int, ShoulderLoad] = {}
        self._cache: tuple[int, StimulationCommand] | None = None
        self._cache_run_ns = 0           # the run time [ns] of the cached answer's stamp
        self.answered = 0
        self.repeated = 0
        self.ignored = 0
        self.run = RunStart()           # the strategy's t_s counts from the first stamp it answers
        policy = policy or InputPolicy()
        stamps = StampCheck.of(policy)   # one plant time base
        joints_ok = None if plausibility is None else JointStatesPlausible(plausibility)
        load_ok = None if plausibility is None else HandleLoadPlausible(plausibility)
        self.joints_in = InputGuard("joint_states", _joint_stamp, stamps, policy, start_steady_ns, joints_ok,
                                    sent_of=_joint_sent)
        self.load_in = InputGuard("handle_wrench", _load_stamp, stamps, policy, start_steady_ns, load_ok)

    def on_joints_input(self, item: Any, clock_ns: int, steady_ns: int) -> StimulationCommand | None:
        """item: a decoded joint_states (JointSample) or its InputError; clock_ns: the node
        clock [ns], steady_ns: the steady clock [ns].  The command to publish, or None."""
        return self.on_joints(item) if self.joints_in.admit(item, clock_ns, steady_ns) else None

    def on_load_input(self, item: Any, clock_ns: int, steady_ns: int) -> StimulationCommand | None:
        """item: a decoded handle_wrench ((ShoulderLoad, stamp_ns)) or its InputError."""
        return self.on_load(*item) if self.load_in.admit(item, clock_ns, steady_ns) else None

    def on_clock(self, clock_ns: int, steady_ns: int) -> list[StimulationCommand]:
        """The sim clock reached clock_ns [ns] (lockstep ``/clock``): the inputs held ahead of it
        (``InputGuard.release``) go through as if they came now; the commands to publish."""
        out = [self.on_joints(sample) for sample in self.joints_in.release(clock_ns, steady_ns)]
        out += [self.on_load(*item) for item in self.load_in.release(clock_ns, steady_ns)]
        return [cmd for cmd in out if cmd is not None]

    def status(self, steady_ns: int) -> tuple[int, str, dict[str, object]]:
        """/diagnostics (level, message, values): the input guards' and the answer counts, and the
        last answered stamp [ns] (``last_answered_stamp_ns``, ``-`` before the first)."""
        level, message, values = combined_status([self.joints_in.status(steady_ns),
                                                  self.load_in.status(steady_ns, required=self.needs_load)],
                                                 f"strategy {self.strategy.name}, {self.answered} ticks answered")
        values["last_answered_stamp_ns"] = "-" if self._cache is None else self._cache[0]
        return level, message, values

    def on_joints(self, sample: Any) -> StimulationCommand | None:
        """sample: fes_msgs_py.convert.JointSample."""
        self._joints[sample.stamp_ns] = (tuple(sample.angles_rad), tuple(sample.rates_rad_s), sample.run_start_ns)
        return self._try(sample.stamp_ns)

    def on_load(self, load: ShoulderLoad, stamp_ns: int) -> StimulationCommand | None:
        self._loads[stamp_ns] = load
        return self._try(stamp_ns)

    def _try(self, stamp: int) -> StimulationCommand | None:
        both = stamp in self._joints and (stamp in self._loads or not self.needs_load)
        if self._cache is not None and stamp <= self._cache[0]:
            if stamp < self._cache[0]:            # older than the last answer: never answered
                self._joints.pop(stamp, None)
                self._loads.pop(stamp, None)
                self.ignored += 1
                return None
            if both:                              # the same tick again: the same answer
                self._joints.pop(stamp)
                self._loads.pop(stamp, None)
                self.repeated += 1
                return self._cache[1]
            return None
        if not both:
            return None
        angles, rates, start = self._joints.pop(stamp)
        load = self._loads.pop(stamp, ShoulderLoad())
        run_ns = self.run.run_ns(stamp, start)
        if self._cache is not None and run_ns <= self._cache_run_ns:     # tick 0 restamped: answered
            self.repeated += 1
            cmd = self._cache[1].with_stamp(stamp)
        else:
            m = Measurement(tick_seconds(run_ns), angles, rates, load)
            stim = self.strategy.command(m)
            cmd = stimulation_command(stim.pulse_width_us, stim.frequency_hz, stamp)
            self._cache_run_ns = run_ns
            self.answered += 1
        self._cache = (stamp, cmd)
        self._joints = {s: v for s, v in self._joints.items() if s > stamp}
        self._loads = {s: v for s, v in self._loads.items() if s > stamp}
        return cmd


def _joint_stamp(sample: Any) -> int:
    return int(sample.stamp_ns)


def _joint_sent(sample: Any) -> int | None:
    return None if sample.sent_ns is None else int(sample.sent_ns)


def _load_stamp(item: tuple[ShoulderLoad, int]) -> int:
    return item[1]
