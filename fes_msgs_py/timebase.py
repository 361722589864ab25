"""The graph's time base: integer nanosecond ticks, the one ns -> s conversion and the run time
of a stamp (no ROS).

Tick k at rate f is at plant time ``tick_ns(k, f)`` since the start of the run (exact
integers, no drift).  Its header stamp is that plant time in lockstep (sim time: the plant's
``/clock`` starts at 0) and ROS time in realtime (the wall clock: the plant stamps
``wall clock at tick 0 + tick_ns(k, f)``, a sensor driver its sampling time).  A core times
its pattern from the run's start, :class:`RunStart`: ``tick_seconds(stamp - first stamp)``
with ``tick_seconds(t_ns) = t_ns * 1e-9``; in lockstep the first stamp is 0, so the cores get
the same floats as the in-process runner.
"""
from __future__ import annotations

import math

#: The plant's integration step [ms]: a control tick must be a whole number of them.
PLANT_STEP_MS = 1.0


def tick_ns(k: int, rate_hz: float) -> int:
    """Exact integer time of tick k [ns] (no float drift over long runs)."""
    return round(k * 1e9 / rate_hz)


def tick_seconds(t_ns: int) -> float:
    """Tick time [s] of a stamp [ns] (``t_ns * 1e-9``, the runner's and every node's)."""
    return t_ns * 1e-9


def starts_period(k: int, rate_hz: float, period_ns: int) -> bool:
    """Is tick k the first tick at or after a multiple of period_ns [ns] of plant time?  Tick 0
    always is, every tick is when period_ns <= 0; a topic published at a viewer rate
    (``plant/stick_figure``) is decided on plant time alone, so a run publishes it on the same
    ticks in both modes, every time."""
    if k == 0 or period_ns <= 0:
        return True
    return tick_ns(k, rate_hz) // period_ns > tick_ns(k - 1, rate_hz) // period_ns


def check_rate_hz(rate_hz: float) -> None:
    """ValueError unless rate_hz [Hz] is finite, > 0 and its tick a whole number of 1 ms steps."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be > 0 Hz, got {rate_hz!r}")
    tick_ms = 1000.0 / rate_hz
    if abs(tick_ms / PLANT_STEP_MS - round(tick_ms / PLANT_STEP_MS)) > 1e-9:
        raise ValueError(f"rate_hz = {rate_hz} gives a tick of {tick_ms} ms; it must be a "
                         f"whole number of the plant's 1 ms steps")


class RunStart:
    """The run's start as a node sees it: the stamp [ns] that run time 0 has.

    :meth:`seconds` gives the run time [s] of a stamp: ``tick_seconds(stamp_ns - start_ns)``.
    The start is the one the message announces (``start_ns``: the plant's signed tag carries its
    tick-0 stamp, ``fes_msgs_py.signed.run_start``) - the newest announced is kept, so a
    realtime plant that restamps a republished tick 0 moves it - else the first stamp ever
    given.  Lockstep stamps start at 0 (plant time), so the run time is ``tick_seconds(stamp_ns)``,
    bit for bit; realtime stamps are wall clock (ROS time), and a pattern (open_loop's, the
    arm's reference) still starts at its beginning with the first measurement.  A node
    restarted mid-run without an announced start starts its run again.
    """

    def __init__(self) -> None:
        self.start_ns: int | None = None

    def run_ns(self, stamp_ns: int, start_ns: int | None = None) -> int:
        """Run time [ns] of stamp_ns [ns] (start_ns: the start it announces; see the class doc)."""
        if start_ns is not None:
            self.start_ns = int(start_ns)
        elif self.start_ns is None:
            self.start_ns = int(stamp_ns)
        return int(stamp_ns) - self.start_ns

    def seconds(self, stamp_ns: int, start_ns: int | None = None) -> float:
        """Run time [s] of stamp_ns [ns] (the first call without a start sets it: 0.0)."""
        return tick_seconds(self.run_ns(stamp_ns, start_ns))
