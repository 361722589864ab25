"""A node core's input checks (no ROS): accept a decoded input or reject it with a reason,
count the rejections, and time how long there has been no valid input.

A callback decodes its message with ``fes_msgs_py.convert.decoded`` (the value, or the
``validate.InputError`` the decoder raised) and hands it to its core, which asks an
:class:`InputGuard`; only an accepted value reaches the core's logic (the strategy, the arm
model).  Rejected: every ``InputError`` under its reason (``validate.REASONS``; the node shell
turns an unauthenticated or untrusted message into one, ``fes_graph.trust``), a well-formed stamp
too far behind the receiving node's clock (:class:`StampCheck`, reason ``stamp_far``) or ahead of
it (reason ``stamp_ahead``), and a physically impossible value (a :class:`PlausibleCheck`, reason
``implausible``).

Stamps [int ns] are plant time since the start of the run in lockstep and ROS time (the
wall clock) in realtime (``fes_msgs_py.timebase``).  Two clocks are used:

* the node clock [ns] (``clock_ns``): sim time from ``/clock`` in lockstep (use_sim_time true),
  the wall clock in realtime;
* the steady clock [ns] (``steady_ns``, monotonic): rejection recency and the sensor timeout.

A stamp ahead of what its sender can have sent (``stamp_ahead``) is refused before anything
else, and in lockstep one slightly ahead of the sim clock is held until ``/clock`` reaches it
(:class:`InputGuard`): a stamp from the future is never answered, so it never becomes a core's
last answered stamp (``docs/SAFETY.md``, "Stamps ahead").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from fes_msgs_py.validate import REASONS, InputError, bounded

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class InputPolicy:
    """How strict a node is with its inputs.

    max_stamp_skew_s [s]: largest distance a stamp may lie *behind* the expected stamp
    (:class:`StampCheck`); in realtime it must exceed the plant's ``republish_s`` (0.5 s: the
    start handshake repeats tick 0 that often).  A stamp behind is never harmful (older than the
    last answer, it is not answered), so this bound is loose.  max_stamp_ahead_s [s]: largest
    distance a stamp may lie *ahead* of the newest stamp its sender can have sent by now; 0.05 s
    = 5 ticks at 100 Hz, half the stimulator driver's 0.1 s watchdog, so a stamp that is
    accepted ahead can hold the controller's answers back for less than the watchdog (realtime)
    and a lockstep stamp ahead of the sim clock is held until ``/clock`` reaches it, never
    answered early (the plant's next tick is then still answered: no stall).
    sensor_timeout_s [s, steady clock]: no valid input for longer is an ERROR.  sim_time: the
    node clock is sim time (lockstep) rather than the wall clock (realtime).  recent_s [s,
    steady clock]: /diagnostics stays WARN this long after a rejection.
    """

    max_stamp_skew_s: float = 1.0
    max_stamp_ahead_s: float = 0.05
    sensor_timeout_s: float = 0.5
    sim_time: bool = True
    recent_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_stamp_skew_s", "max_stamp_ahead_s", "sensor_timeout_s", "recent_s"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"InputPolicy.{name} must be > 0 s, got {value!r}")


class Lowest:
    """The smallest offset [ns] accepted in one time base (a realtime ahead reference of
    :class:`StampCheck`), re-learned from a run of agreeing refusals (:meth:`refused`); basis:
    what the reference is, as a refusal names it."""

    def __init__(self, max_ahead_ns: int, basis: str) -> None:
        self.max_ahead_ns = max_ahead_ns
        self.basis = basis
        self.value: int | None = None
        self._run: list[int] = []                 # offsets refused as ahead since the last accepted

    def accepted(self, offset_ns: int) -> None:
        self._run.clear()
        if self.value is None or offset_ns < self.value:
            self.value = offset_ns

    def refused(self, offset_ns: int) -> None:
        """:data:`RELEARN_AHEAD_RUN` refused in a row, no accepted one between them, whose offsets
        agree within ``max_stamp_ahead_s``, mean the reference was learned from a late message
        (a first sample delivered 0.14 s late made every prompt one after it 0.139 s "ahead",
        refused for good: 2467 of 2473 on CI): it is re-learned from them (their smallest).  A
        lone spoofed stamp, or a burst the sender's own accepted stamps interrupt, moves nothing."""
        self._run.append(offset_ns)
        if len(self._run) >= RELEARN_AHEAD_RUN:
            if max(self._run) - min(self._run) <= self.max_ahead_ns:
                self.value = min(self._run)
            self._run.clear()


class StampCheck:
    """Is a well-formed stamp [ns] plausible against the node clock [ns]?

    Two references, one per side:

    * behind (:meth:`behind_problem`, ``max_stamp_skew_s``): the expected stamp.  Sim time
      (lockstep): ``clock_ns`` (``/clock`` from the plant *is* plant time).  Wall clock
      (realtime): stamps are ROS time, but the sender's clock may be offset from ours (another
      machine) and the plant's stamps trail the wall clock by its start handshake (plant time
      stands still while tick 0 is republished), so an offset ``clock_ns - stamp_ns`` is learned
      from the first accepted stamp and re-learned from every accepted one; the expected stamp
      is ``clock_ns - offset``.  This follows the plant through its handshake.
    * ahead (:meth:`ahead_ns`, ``max_stamp_ahead_s``): the newest stamp the sender can have sent
      by now.  Sim time: ``clock_ns`` (the plant publishes ``/clock`` before a tick's data).  Wall
      clock: ``clock_ns - smallest offset accepted`` - an offset is transport latency plus the
      sender's lag, so the smallest one seen is the least delayed message: a delayed message
      never moves this reference, and the plant's stamps, whose lag only grows (the handshake),
      are never ahead of it.  An accepted stamp ahead of it lowers it (a sender's clock running
      fast is followed), by at most ``max_stamp_ahead_s`` per accepted message.  That reference
      holds the receiver's delays: one starved when it read its first message learns it late,
      and the prompt ones after look ahead (:class:`Lowest` re-learns it from 10 of them: 0.2 s
      without a command at 50 Hz).  So a realtime input whose tag says when its sender signed it
      (``sent_ns``: the graph's own senders) is judged in the sender's clock instead: ``sent_ns -
      smallest lag accepted``, a lag ``sent_ns - stamp_ns`` being what the sender took from
      stamping to signing, with no transport or receiver delay in it.

    Before the first accepted stamp every stamp is accepted (realtime: nothing to compare with;
    a tagged input before the first tagged one is accepted: judged against the wall clock).
    One check may serve several topics of the same sender's time base (the controller's
    joint_states and handle_wrench).
    """

    def __init__(self, max_skew_s: float, sim_time: bool, max_ahead_s: float) -> None:
        self.max_skew_ns = round(max_skew_s * NS_PER_S)
        self.max_ahead_ns = round(max_ahead_s * NS_PER_S)
        self.sim_time = sim_time
        self._offset_ns: int | None = None        # realtime: clock_ns - stamp_ns of the last accepted
        # realtime: the smallest clock_ns - stamp_ns accepted, and the smallest sent_ns - stamp_ns
        self._wall = Lowest(self.max_ahead_ns, "wall clock - smallest accepted offset")
        self._sent = Lowest(self.max_ahead_ns, "its tag's sent time - smallest accepted lag")

    @classmethod
    def of(cls, policy: InputPolicy) -> "StampCheck":
        """The check a policy asks for."""
        return cls(policy.max_stamp_skew_s, policy.sim_time, policy.max_stamp_ahead_s)

    def expected_ns(self, clock_ns: int) -> int | None:
        """The stamp [ns] expected now (the behind reference); None while realtime has no offset yet."""
        if self.sim_time:
            return clock_ns
        return None if self._offset_ns is None else clock_ns - self._offset_ns

    def _base(self, clock_ns: int, sent_ns: int | None) -> tuple[Lowest, int]:
        """(the realtime ahead reference, the clock [ns] it is in) for an input sent at sent_ns."""
        if sent_ns is not None and self._sent.value is not None:
            return self._sent, sent_ns
        return self._wall, clock_ns

    def latest_ns(self, clock_ns: int, sent_ns: int | None = None) -> int | None:
        """The newest stamp [ns] the sender can have sent by now (the ahead reference; None while
        realtime has none yet); sent_ns: the input's tag's sent time [ns], None if it has none."""
        if self.sim_time:
            return clock_ns
        ref, now = self._base(clock_ns, sent_ns)
        return None if ref.value is None else now - ref.value

    def ahead_ns(self, stamp_ns: int, clock_ns: int, sent_ns: int | None = None) -> int:
        """[ns] stamp_ns lies ahead of :meth:`latest_ns` (<= 0: not ahead; 0 without a reference)."""
        latest = self.latest_ns(clock_ns, sent_ns)
        return 0 if latest is None else stamp_ns - latest

    def ahead_problem(self, stamp_ns: int, clock_ns: int, sent_ns: int | None = None) -> str | None:
        """One-line reason why stamp_ns is further ahead than ``max_stamp_ahead_s``, or None."""
        ahead = self.ahead_ns(stamp_ns, clock_ns, sent_ns)
        if ahead <= self.max_ahead_ns:
            return None
        latest = stamp_ns - ahead
        basis = "the sim clock" if self.sim_time else self._base(clock_ns, sent_ns)[0].basis
        return (f"stamp {stamp_ns / NS_PER_S:.9f} s is {ahead / NS_PER_S:.6g} s ahead of the newest possible "
                f"{latest / NS_PER_S:.9f} s ({basis}; max_stamp_ahead_s {self.max_ahead_ns / NS_PER_S:g})")

    def behind_problem(self, stamp_ns: int, clock_ns: int) -> str | None:
        """One-line reason why stamp_ns is further behind the expected stamp than the skew, or None."""
        expected = self.expected_ns(clock_ns)
        if expected is None or expected - stamp_ns <= self.max_skew_ns:
            return None
        basis = "the sim clock" if self.sim_time else "wall clock - learned offset"
        return (f"stamp {stamp_ns / NS_PER_S:.9f} s is {(expected - stamp_ns) / NS_PER_S:.6g} s behind the "
                f"expected {expected / NS_PER_S:.9f} s ({basis}; max_stamp_skew_s {self.max_skew_ns / NS_PER_S:g})")

    def refused_ahead(self, stamp_ns: int, clock_ns: int, sent_ns: int | None = None) -> None:
        """Record a stamp refused as ahead (realtime): in the reference that refused it (:meth:`Lowest.refused`)."""
        if not self.sim_time:
            ref, now = self._base(clock_ns, sent_ns)
            ref.refused(now - stamp_ns)

    def accepted(self, stamp_ns: int, clock_ns: int, sent_ns: int | None = None) -> None:
        """Record an accepted stamp (realtime: it re-learns the offset, and lowers the smallest
        offset and, tagged, the smallest lag)."""
        if not self.sim_time:
            self._offset_ns = clock_ns - stamp_ns
            self._wall.accepted(self._offset_ns)
            if sent_ns is not None:
                self._sent.accepted(sent_ns - stamp_ns)


def tagged_sent(item: tuple[Any, ...]) -> int | None:
    """An :class:`InputGuard`'s ``sent_of`` for items decoded as ``(value, stamp_ns, run start,
    sent_ns)`` (``fes_msgs_py.convert.with_tag_times``): the sent time [ns], None without one
    (also for an item decoded without its tag, ``(value, stamp_ns)``)."""
    return None if len(item) < 4 or item[3] is None else int(item[3])


#: Stamps refused as ahead in a row (no accepted one between them) that re-learn a realtime
#: ahead reference when their offsets agree (:meth:`Lowest.refused`): 0.1 s at 100 Hz.
RELEARN_AHEAD_RUN = 10

#: Most inputs an :class:`InputGuard` holds ahead of the sim clock (5 ticks at 100 Hz fit in
#: max_stamp_ahead_s; more is a flood of distinct future stamps: refused, counted).
MAX_HELD = 64


class PlausibleCheck(Protocol):
    """A physical check of one input topic's decoded values (``fes_msgs_py.plausible``): a
    reason to refuse an item, or None; told of every item accepted."""

    def problem(self, item: Any) -> str | None: ...

    def accepted(self, item: Any) -> None: ...


class InputGuard:
    """One input topic of a node core: accept or reject, count per reason, time the silence.

    topic: name in messages and /diagnostics keys; stamp_of: the stamp [ns] of an accepted
    decoded value; sent_of: its tag's sent time [ns] or None (:class:`StampCheck`; None: the
    topic's decoder reads none); start_steady_ns: the node's start [steady ns] (the sensor timeout runs from
    it until the first valid input).

    Sim time (lockstep): a well-formed input stamped ahead of the sim clock, but by no more than
    ``max_stamp_ahead_s``, is *held* (:attr:`held`, at most :data:`MAX_HELD`), not admitted:
    :meth:`release` admits it once ``/clock`` has reached its stamp (a tick's data that overtook
    its ``/clock``, a replayed bag's periodic clock).  So nothing stamped ahead of the clock is
    ever answered, and a core's last answered stamp never passes the plant's current tick.
    """

    def __init__(self, topic: str, stamp_of: Callable[[Any], int], stamps: StampCheck,
                 policy: InputPolicy, start_steady_ns: int, plausible: "PlausibleCheck | None" = None,
                 sent_of: Callable[[Any], int | None] | None = None) -> None:
        self.topic = topic
        self._stamp_of = stamp_of
        self._sent_of = sent_of
        self._plausible = plausible
        self.stamps = stamps
        self.timeout_ns = round(policy.sensor_timeout_s * NS_PER_S)
        self.recent_ns = round(policy.recent_s * NS_PER_S)
        self.rejected = dict.fromkeys(REASONS, 0)
        self.last_rejection: str | None = None          # "reason: message"
        self._last_rejected_ns: int | None = None
        self._last_valid_ns: int | None = None
        self._start_ns = start_steady_ns
        self._held: dict[int, Any] = {}                   # stamp -> the newest item of that stamp
        self.held = 0                                     # items held ahead of the clock, ever

    def admit(self, item: Any, clock_ns: int, steady_ns: int) -> bool:
        """True if item (a decoded value or an InputError) is accepted; a rejection is counted,
        an item held ahead of the sim clock returns False (see :meth:`release`)."""
        if isinstance(item, InputError):
            self._reject(item.reason, str(item), steady_ns)
            return False
        stamp = self._stamp_of(item)
        sent = None if self._sent_of is None else self._sent_of(item)
        problem = self.stamps.ahead_problem(stamp, clock_ns, sent)
        if problem is not None:
            self.stamps.refused_ahead(stamp, clock_ns, sent)
            self._reject("stamp_ahead", problem, steady_ns)
            return False
        if self.stamps.sim_time and self.stamps.ahead_ns(stamp, clock_ns) > 0:
            if stamp not in self._held and len(self._held) >= MAX_HELD:
                self._reject("stamp_ahead", f"stamp {stamp / NS_PER_S:.9f} s ahead of the sim clock and "
                             f"{MAX_HELD} inputs held already", steady_ns)
                return False
            self._held[stamp] = item
            self.held += 1
            return False
        problem = self.stamps.behind_problem(stamp, clock_ns)
        if problem is not None:
            self._reject("stamp_far", problem, steady_ns)
            return False
        problem = self._implausible(item)
        if problem is not None:
            self._reject("implausible", problem, steady_ns)
            return False
        self._accept(item, stamp, clock_ns, steady_ns, sent)
        return True

    def release(self, clock_ns: int, steady_ns: int) -> list[Any]:
        """The held items the sim clock [ns] has reached, oldest stamp first, now accepted
        (call it on every ``/clock``); a held item found physically impossible is refused then."""
        out = []
        for s in sorted(s for s in self._held if s <= clock_ns):
            item = self._held.pop(s)
            problem = self._implausible(item)
            if problem is not None:
                self._reject("implausible", problem, steady_ns)
                continue
            self._accept(item, s, clock_ns, steady_ns)
            out.append(item)
        return out

    def _implausible(self, item: Any) -> str | None:
        return None if self._plausible is None else self._plausible.problem(item)

    def _accept(self, item: Any, stamp: int, clock_ns: int, steady_ns: int, sent: int | None = None) -> None:
        self.stamps.accepted(stamp, clock_ns, sent)
        if self._plausible is not None:
            self._plausible.accepted(item)
        self._last_valid_ns = steady_ns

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
                                     f"{t}_held_ahead": self.held,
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
