"""How stimulation may change over time: ramps down on command loss, ramps up on resume, and a
rate-of-rise limit per channel (no ROS).

Pulse width carries the charge (current and frequency are held while a channel ramps), so the
ramps act on pulse width [us]:

* **ramp down** (watchdog: no valid command for ``watchdog_s``): every channel goes linearly
  from the output at the trip to 0 over ``ramp_down_s`` of the driver's clock, so a standing
  patient is lowered, not dropped.  The emergency stop is *not* ramped: it is an immediate zero.
* **ramp up** (the first valid command after activation, an emergency-stop reset or a watchdog
  recovery): for ``ramp_up_s`` after that command the output may rise at most at
  ``pulse_width_max_us / ramp_up_s`` [us/s] per channel, from what it was.
* **rate-of-rise limit** (always): at most ``rise_rate_max_us_per_s`` per channel.

Rise limits are timed by the stamps of the (authenticated) commands, i.e. the ticks they answer,
so a lockstep run is deterministic and equal to the in-process run; the ramp down is timed by
the driver's clock (no command arrives to time it).  A pulse width between 0 and the device's
non-zero floor is never output (it becomes 0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from fes_msgs_py.fieldspec import described, range_problems


@dataclass(frozen=True)
class RampParams:
    """Ramp and rate limits of the safety gate (node parameters of the stimulator driver)."""

    ramp_down_s: float = described(0.5, "watchdog: time for every channel to ramp from its output to 0 [s]",
                                   lo=0.0, hi=5.0, lo_open=True)
    ramp_up_s: float = described(0.1, "after start, e-stop reset or watchdog recovery: shortest time for a "
                                 "channel to rise from 0 to pulse_width_max_us [s]", lo=0.0, hi=5.0, lo_open=True)
    rise_rate_max_us_per_s: float = described(50000.0, "largest rise of pulse width per channel at any time "
                                              "[us/s] (default: 0 -> 500 us in 10 ms)", lo=0.0, hi=1e7,
                                              lo_open=True)

    def __post_init__(self) -> None:
        problems = range_problems(self)
        if problems:
            raise ValueError(problems[0])


def floored(pw_us: float, floor_us: float) -> float:
    """pw, or 0 when it lies strictly between 0 and the device's non-zero floor."""
    return 0.0 if pw_us < floor_us else pw_us


def rise_limited(command_us: Sequence[float], last_us: Sequence[float], dt_s: float, rate_us_per_s: float,
                 floor_us: float) -> tuple[float, ...]:
    """Per channel min(command, last + rate * dt), floored; falls are never limited."""
    step = rate_us_per_s * max(0.0, dt_s)
    return tuple(c if c <= last + step else floored(last + step, floor_us)
                 for c, last in zip(command_us, last_us))


def ramped_down(start_us: Sequence[float], elapsed_s: float, ramp_down_s: float, floor_us: float
                ) -> tuple[float, ...]:
    """Pulse widths elapsed_s into a linear ramp from start_us to 0 over ramp_down_s."""
    scale = max(0.0, 1.0 - max(0.0, elapsed_s) / ramp_down_s)
    return tuple(floored(p * scale, floor_us) for p in start_us)


def with_pulse_widths(pw_us: Sequence[float], frequency_hz: Sequence[float], current_ma: Sequence[float]
                      ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(pw, f, i) with every channel a ramp brought to 0 us switched off entirely (0 Hz, 0 mA)."""
    f = tuple(fk if p > 0 else 0.0 for p, fk in zip(pw_us, frequency_hz))
    i = tuple(ik if p > 0 else 0.0 for p, ik in zip(pw_us, current_ma))
    return tuple(pw_us), f, i
