"""The stimulation command: per-channel pulse width, frequency and current (no ROS).

A :class:`StimulationCommand` is a *carrier*: it holds what a message said, in ``CHANNELS``
order, and does not judge it (a malformed command must reach the SafetyGate so it can be
rejected with reasons and counted).  :func:`structural_problems` lists what is wrong with its
shape (channel names, lengths, finiteness, stamp); ``fes_stimulator.safety`` adds the device
limits.  Channel ``i`` is *off* when its pulse width, current or frequency is 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from collections import Counter
import math
from typing import Any, Iterable, Sequence

from fes_msgs_py.channels import CHANNELS, N_CHANNELS


def _as_float_tuple(values: Iterable[Any]) -> tuple[float, ...]:
    """values as floats; an entry float() refuses becomes NaN (the gate then rejects it)."""
    try:
        return tuple(map(float, values))    # the common case, in one pass
    except (TypeError, ValueError):
        pass
    out = []
    for v in values:
        try:
            out.append(float(v))
        except (TypeError, ValueError):
            out.append(math.nan)
    return tuple(out)


@dataclass(frozen=True)
class StimulationCommand:
    """Requested (or applied) stimulation of the five channels of one leg.

    pulse_width_us: pulse width per channel [us]; frequency_hz: pulse frequency [Hz];
    current_ma: pulse amplitude [mA]; all ordered as ``channels`` (normally ``CHANNELS``).
    stamp_ns: the tick t_k [ns of sim or wall time] the command answers.
    Values are not checked here (see :func:`structural_problems` and SafetyGate).
    """

    pulse_width_us: tuple[float, ...]
    frequency_hz: tuple[float, ...]
    current_ma: tuple[float, ...]
    stamp_ns: int = 0
    channels: tuple[str, ...] = field(default=CHANNELS)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pulse_width_us", _as_float_tuple(self.pulse_width_us))
        object.__setattr__(self, "frequency_hz", _as_float_tuple(self.frequency_hz))
        object.__setattr__(self, "current_ma", _as_float_tuple(self.current_ma))
        if self.channels is not CHANNELS:
            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))

    @classmethod
    def from_arrays(cls, pulse_width_us: Sequence[float], frequency_hz: Sequence[float],
                    current_ma: Sequence[float], stamp_ns: int = 0) -> "StimulationCommand":
        """Command in CHANNELS order from three arrays of length 5."""
        return cls(tuple(pulse_width_us), tuple(frequency_hz), tuple(current_ma), stamp_ns)

    def with_stamp(self, stamp_ns: int) -> "StimulationCommand":
        return StimulationCommand(self.pulse_width_us, self.frequency_hz, self.current_ma,
                                  stamp_ns, self.channels)

    def is_zero(self) -> bool:
        """True when no channel delivers charge (every channel off)."""
        return all(pw == 0.0 or f == 0.0 or i == 0.0 for pw, f, i in
                   zip(self.pulse_width_us, self.frequency_hz, self.current_ma))

    def channel(self, name: str) -> tuple[float, float, float]:
        """(pulse_width_us, frequency_hz, current_ma) of one channel by name."""
        k = self.channels.index(name)
        return self.pulse_width_us[k], self.frequency_hz[k], self.current_ma[k]


#: Pulse amplitude the controller requests on active channels [mA] (the plant's recruitment
#: depends on pulse width only; the current is carried for a real stimulator).
DEFAULT_CURRENT_MA = 100.0


def _as_list(values: Iterable[Any]) -> Iterable[Any]:
    """An array's values as Python numbers (tolist(): no numpy scalar per element), else values."""
    tolist = getattr(values, "tolist", None)
    return tolist() if callable(tolist) else values


def stimulation_command(pulse_width_us: Iterable[float], frequency_hz: Iterable[float], t_ns: int,
                        current_ma: float = DEFAULT_CURRENT_MA) -> StimulationCommand:
    """The command for a strategy's answer: ``current_ma`` on active channels, 0 mA elsewhere."""
    pw = tuple(map(float, _as_list(pulse_width_us)))
    fr = tuple(map(float, _as_list(frequency_hz)))
    cur = [current_ma if p > 0 and f > 0 else 0.0 for p, f in zip(pw, fr)]
    return StimulationCommand.from_arrays(pw, fr, cur, t_ns)


def zero_command(stamp_ns: int = 0) -> StimulationCommand:
    """All channels off: pulse width 0 us, frequency 0 Hz, current 0 mA."""
    z = (0.0,) * N_CHANNELS
    return StimulationCommand(z, z, z, stamp_ns)


def structural_problems(cmd: StimulationCommand) -> list[str]:
    """What is wrong with the command's shape (empty list = well formed).

    Checks: channels are exactly CHANNELS in that order (unknown, missing, duplicate, order);
    each array has one value per channel; every value finite; stamp_ns a non-negative int.
    """
    problems: list[str] = []
    chans = tuple(cmd.channels)
    if chans != CHANNELS:
        unknown = [c for c in chans if c not in CHANNELS]
        missing = [c for c in CHANNELS if c not in chans]
        dup = sorted(name for name, n in Counter(chans).items() if n > 1)    # linear: a message may be huge
        if unknown:
            problems.append(f"channels: unknown channel(s) {unknown}")
        if missing:
            problems.append(f"channels: missing channel(s) {missing}")
        if dup:
            problems.append(f"channels: duplicate channel(s) {dup}")
        if not (unknown or missing or dup):
            problems.append(f"channels: order must be {list(CHANNELS)}, got {list(chans)}")
    for fname in ("pulse_width_us", "frequency_hz", "current_ma"):
        vals = getattr(cmd, fname)
        if len(vals) != len(chans) or len(vals) != N_CHANNELS:
            problems.append(f"{fname}: length must be {N_CHANNELS} (one per channel), got {len(vals)}")
        if all(map(math.isfinite, vals)):
            continue
        for k, v in enumerate(vals):
            if not math.isfinite(v):
                problems.append(f"{fname}[{_label(chans, k)}]: must be finite, got {v!r}")
    if isinstance(cmd.stamp_ns, bool) or not isinstance(cmd.stamp_ns, int) or cmd.stamp_ns < 0:
        problems.append(f"stamp_ns: must be a non-negative int, got {cmd.stamp_ns!r}")
    return problems


def _label(chans: Sequence[str], k: int) -> str:
    return chans[k] if k < len(chans) else str(k)
