"""A node core's input checks (no ROS): accept a decoded input or reject it with a reason,
count the rejections, and time how long there has been no valid input.

A callback decodes its message with ``fes_msgs_py.convert.decoded`` (the value, or the
``validate.InputError`` the decoder raised) and hands it to its core, which asks an
:class:`InputGuard`; only an accepted value reaches the core's logic (the strategy, the arm
model).  Rejected: every ``InputError`` under its reason (``validate.REASONS``; the node shell
turns an unauthenticated or untrusted message into one, ``fes_graph.trust``), a well-formed stamp
too far from the receiving node's clock (:class:`StampCheck`, reason ``stamp_far``) and a
physically impossible value (a :class:`PlausibleCheck`, reason ``implausible``).

Stamps [int ns] are plant time since the start of the run in lockstep and ROS time (the
wall clock) in realtime (``fes_msgs_py.timebase``).  Two clocks are used:

* the node clock [ns] (``clock_ns``): sim time from ``/clock`` in lockstep (use_sim_time true),
  the wall clock in realtime;
* the steady clock [ns] (``steady_ns``, monotonic): rejection recency and the sensor timeout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from fes_msgs_py.validate import REASONS, InputError, bounded

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class InputPolicy:
    """How strict a node is with its inputs.

    max_stamp_skew_s [s]: largest |stamp - expected stamp| accepted (:class:`StampCheck`); in
    realtime it must exceed the plant's ``republish_s`` (0.5 s: the start handshake repeats
    tick 0 that often).  sensor_timeout_s [s, steady clock]: no valid input for longer is an
    ERROR.  sim_time: the node clock is sim time (lockstep) rather than the wall clock
    (realtime).  recent_s [s, steady clock]: /diagnostics stays WARN this long after a rejection.
    """

    max_stamp_skew_s: float = 1.0
    sensor_timeout_s: float = 0.5
    sim_time: bool = True
    recent_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_stamp_skew_s", "sensor_timeout_s", "recent_s"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"InputPolicy.{name} must be > 0 s, got {value!r}")


class StampCheck:
    """Is a well-formed stamp [ns] plausible against the node clock [ns]?

    * sim time (lockstep): the node clock *is* plant time (``/clock`` from the plant), so the
      expected stamp is ``clock_ns``.
    * wall clock (realtime): stamps are ROS time, but the sender's clock may be offset from
      ours (another machine) and the plant's stamps trail the wall clock by its start
      handshake (plant time stands still while tick 0 is republished), so an offset
      ``clock_ns - stamp_ns`` is learned from the first accepted stamp and re-learned from
      every accepted one; the expected stamp is ``clock_ns - offset``.  Re-learning follows the
      plant through its start handshake (tick 0 republished until the graph answers, after
      which its stamps advance with the wall clock); a jump of more than the skew ahead or
      behind is still rejected.  Before the first accepted stamp every stamp is accepted.

    One check may serve several topics of the same sender's time base (the controller's
    joint_states and handle_wrench).
    """

    def __init__(self, max_skew_s: float, sim_time: bool) -> None:
        self.max_skew_ns = round(max_skew_s * NS_PER_S)
        self.sim_time = sim_time
        self._offset_ns: int | None = None    # realtime: clock_ns - stamp_ns of the last accepted

    def expected_ns(self, clock_ns: int) -> int | None:
        """The stamp [ns] expected now; None while realtime has no offset yet."""
        if self.sim_time:
            return clock_ns
        return None if self._offset_ns is None else clock_ns - self._offset_ns

    def problem(self, stamp_ns: int, clock_ns: int) -> str | None:
        """One-line reason why stamp_ns is too far from the expected stamp, or None."""
        expected = self.expected_ns(clock_ns)
        if expected is None or abs(stamp_ns - expected) <= self.max_skew_ns:
            return None
        ahead = stamp_ns - expected
        basis = "the sim clock" if self.sim_time else "wall clock - learned offset"
        return (f"stamp {stamp_ns / NS_PER_S:.9f} s is {abs(ahead) / NS_PER_S:.6g} s "
                f"{'ahead of' if ahead > 0 else 'behind'} the expected {expected / NS_PER_S:.9f} s "
                f"({basis}; max_stamp_skew_s {self.max_skew_ns / NS_PER_S:g})")

    def accepted(self, stamp_ns: int, clock_ns: int) -> None:
        """Record an accepted stamp (realtime: it re-learns the offset)."""
        if not self.sim_time:
            self._offset_ns = clock_ns - stamp_ns


class PlausibleCheck(Protocol):
    """A physical check of one input topic's decoded values (``fes_msgs_py.plausible``): a
    reason to refuse an item, or None; told of every item accepted."""

    def problem(self, item: Any) -> str | None: ...

    def accepted(self, item: Any) -> None: ...


class InputGuard:
    """One input topic of a node core: accept or reject, count per reason, time the silence.

    topic: name in messages and /diagnostics keys; stamp_of: the stamp [ns] of an accepted
    decoded value; start_steady_ns: the node's start [steady ns] (the sensor timeout runs from
    it until the first valid input).
    """

    def __init__(self, topic: str, stamp_of: Callable[[Any], int], stamps: StampCheck,
                 policy: InputPolicy, start_steady_ns: int, plausible: "PlausibleCheck | None" = None) -> None:
        self.topic = topic
        self._stamp_of = stamp_of
        self._plausible = plausible
        self.stamps = stamps
        self.timeout_ns = round(policy.sensor_timeout_s * NS_PER_S)
        self.recent_ns = round(policy.recent_s * NS_PER_S)
        self.rejected = dict.fromkeys(REASONS, 0)
        self.last_rejection: str | None = None          # "reason: message"
        self._last_rejected_ns: int | None = None
        self._last_valid_ns: int | None = None
        self._start_ns = start_steady_ns

    def admit(self, item: Any, clock_ns: int, steady_ns: int) -> bool:
        """True if item (a decoded value or an InputError) is accepted; a rejection is counted."""
        if isinstance(item, InputError):
            self._reject(item.reason, str(item), steady_ns)
            return False
        stamp = self._stamp_of(item)
        problem = self.stamps.problem(stamp, clock_ns)
        if problem is not None:
            self._reject("stamp_far", problem, steady_ns)
            return False
        problem = None if self._plausible is None else self._plausible.problem(item)
        if problem is not None:
            self._reject("implausible", problem, steady_ns)
            return False
        self.stamps.accepted(stamp, clock_ns)
        if self._plausible is not None:
            self._plausible.accepted(item)
        self._last_valid_ns = steady_ns
        return True

    def _reject(self, reason: str, message: str, steady_ns: int) -> None:
        self.rejected[reason] += 1
        self.last_rejection = f"{reason}: {bounded(message)}"
        self._last_rejected_ns = steady_ns

    def silence_s(self, steady_ns: int) -> float:
        """[s] since the last valid input (since the start if none yet)."""
        since = self._start_ns if self._last_valid_ns is None else self._last_valid_ns
        return (steady_ns - since) / NS_PER_S

    def timed_out(self, steady_ns: int) -> bool:
        return self.silence_s(steady_ns) * NS_PER_S > self.timeout_ns

    def status(self, steady_ns: int, required: bool = True) -> tuple[int, str, dict[str, object]]:
        """(level 0 OK / 1 WARN / 2 ERROR, one-line message, /diagnostics values).

        ERROR: no valid input for longer than the sensor timeout (only if the input is
        required); WARN: a rejection within the last ``recent_s``; the values hold every
        reason's count and the last rejection.
        """
        total = sum(self.rejected.values())
        t = self.topic
        values: dict[str, object] = {f"{t}_rejected": total,
                                     **{f"{t}_rejected_{r}": n for r, n in self.rejected.items()},
                                     f"{t}_last_rejection": self.last_rejection or "-",
                                     f"{t}_valid_age_s": "-" if self._last_valid_ns is None
                                     else f"{self.silence_s(steady_ns):.3f}"}
        if required and self.timed_out(steady_ns):
            none = " (none yet)" if self._last_valid_ns is None else ""
            return 2, f"no valid {t} for {self.silence_s(steady_ns):.1f} s{none}", values
        if self._last_rejected_ns is not None and steady_ns - self._last_rejected_ns <= self.recent_ns:
            return 1, f"{total} {t} rejected, last {self.last_rejection}", values
        return 0, "", values


def combined_status(statuses: list[tuple[int, str, dict[str, object]]], summary: str
                    ) -> tuple[int, str, dict[str, object]]:
    """Several guards' statuses as one: the worst level, the non-OK messages and then the
    node's summary joined by '; ', every value."""
    level = max((s[0] for s in statuses), default=0)
    messages = [s[1] for s in statuses if s[0] > 0] + [summary]
    values: dict[str, object] = {}
    for s in statuses:
        values.update(s[2])
    return level, "; ".join(messages), values
