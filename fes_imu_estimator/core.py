"""The estimator node's logic without ROS: three IMU inputs paired by stamp, one estimate per
stamp (``estimator.SegmentAngleEstimator``), a repeated stamp answered with the same estimate.

Every IMU input passes an ``InputGuard`` (``fes_msgs_py.inputs``: malformed or implausible
messages, stamps too far from the node clock, rejected and counted per reason).  A stamp is
estimated once all three IMUs of it have arrived; a stamp older than the newest estimated one is
stale (counted); when a stamp completes, older incomplete ones (a sample lost on a best-effort
link) are dropped and counted.  The lockstep plant republishes an unanswered tick: its stamp
completes again and gets the cached estimate, so the filter sees every sample once; a realtime
plant restamps a republished tick 0 and announces the new start in its tag
(``fes_msgs_py.timebase.RunStart``): a newer stamp of the same run time gets the cached estimate
too, stamped anew.  An estimate carries the start its samples announced, for the node to sign.
"""
from __future__ import annotations

from typing import Any

from fes_imu_estimator.estimator import Estimate, SegmentAngleEstimator
from fes_msgs_py.imu import SEGMENTS, ImuSample
from fes_msgs_py.inputs import InputGuard, InputPolicy, StampCheck, combined_status, tagged_sent
from fes_msgs_py.timebase import RunStart

#: an estimate, its stamp [ns] and the run's start [ns] its samples announced (None: none)
Answer = tuple[Estimate, int, int | None]


class EstimatorCore:
    """IMU samples (per segment, stamped) -> (Estimate, stamp_ns, start_ns) once a stamp is complete."""

    def __init__(self, estimator: SegmentAngleEstimator, policy: InputPolicy | None = None,
                 start_steady_ns: int = 0) -> None:
        self.estimator = estimator
        policy = policy or InputPolicy()
        stamps = StampCheck.of(policy)     # one sender, one time base
        self.inputs = {seg: InputGuard(f"imu_{seg}", _stamp, stamps, policy, start_steady_ns, sent_of=tagged_sent)
                       for seg in SEGMENTS}
        self._pending: dict[int, dict[str, ImuSample]] = {}
        self._last: tuple[int, Estimate] | None = None
        self._last_run_ns = 0            # the run time [ns] of the last estimated stamp
        self.run = RunStart()
        self.estimated = 0
        self.repeated = 0
        self.stale = 0
        self.incomplete_dropped = 0

    def on_imu_input(self, segment: str, item: Any, clock_ns: int, steady_ns: int) -> Answer | None:
        """item: a decoded imu/<segment> ((ImuSample, stamp_ns, announced run start [ns] or None,
        the tag's sent time [ns] or None): ``convert.with_tag_times``) or its InputError; clock_ns: node
        clock [ns], steady_ns: steady clock [ns].  The estimate to publish (with its stamp), or None."""
        if not self.inputs[segment].admit(item, clock_ns, steady_ns):
            return None
        return self._on_sample(segment, *item[:3])

    def on_clock(self, clock_ns: int, steady_ns: int) -> list[Answer]:
        """The sim clock reached clock_ns [ns] (lockstep ``/clock``): the samples held ahead of it
        (``InputGuard.release``) go through; the estimates to publish."""
        out = [self._on_sample(seg, *item[:3]) for seg, guard in self.inputs.items()
               for item in guard.release(clock_ns, steady_ns)]
        return [answer for answer in out if answer is not None]

    def _on_sample(self, segment: str, sample: ImuSample, stamp: int, start: int | None = None) -> Answer | None:
        if self._last is not None and stamp < self._last[0]:
            self.stale += 1
            return None
        got = self._pending.setdefault(stamp, {})
        got[segment] = sample
        if len(got) < len(SEGMENTS):
            return None
        del self._pending[stamp]
        older = [s for s in self._pending if s < stamp]
        self.incomplete_dropped += len(older)
        for s in older:
            del self._pending[s]
        run_ns = self.run.run_ns(stamp, start)
        if self._last is not None and run_ns <= self._last_run_ns:
            self.repeated += 1              # the same tick again (its stamp, or tick 0 restamped)
            self._last = (stamp, self._last[1])
            return self._last[1], stamp, start
        est = self.estimator.step(tuple(got[s] for s in SEGMENTS), stamp)
        self.estimated += 1
        self._last = (stamp, est)
        self._last_run_ns = run_ns
        return est, stamp, start

    def status(self, steady_ns: int) -> tuple[int, str, dict[str, object]]:
        """/diagnostics (level, message, values): the input guards' and the estimate counts."""
        level, message, values = combined_status([g.status(steady_ns) for g in self.inputs.values()],
                                                 f"{self.estimated} stamps estimated")
        bias = self.estimator.bias_rad_s
        return level, message, {"estimated": self.estimated, "repeated": self.repeated, "stale": self.stale,
                                "incomplete_dropped": self.incomplete_dropped,
                                "last_stamp_ns": "-" if self._last is None else self._last[0],
                                **{f"gyro_bias_{s}_rad_s": f"{b:.6g}" for s, b in zip(SEGMENTS, bias)},
                                **values}


def _stamp(item: tuple[Any, ...]) -> int:
    return int(item[1])
