"""SafetyGate: limits, command watchdog and emergency stop (no ROS).

Nothing unsafe leaves the gate, whatever the controller sends:

* **Validation, never clamping.**  :meth:`SafetyGate.check` lists every problem of a command
  (shape: channels exactly ``CHANNELS`` in order, one value per channel, finite, stamp; limits:
  0 <= pulse width <= max (and >= the device's non-zero floor if it is on), 0 <= current <= max,
  frequency 0 (off) or in [min, max]).  A command with *any* problem is rejected whole.
* **On rejection** (``on_reject``): ``"hold"`` (default) keeps delivering the last valid
  output - a single corrupt packet must not drop a standing patient - but only until the
  watchdog expires; ``"zero"`` switches every channel off at once.
* **Watchdog.**  No *valid* command for ``watchdog_s`` (default 0.1 s) of the caller's clock
  (the node's clock, so sim time works) -> every channel **ramps** to zero over
  ``ramps.ramp_down_s`` (``fes_stimulator.ramps``; :meth:`tick` returns each ramp step),
  reported as tripped.  It is evaluated on every :meth:`submit` and :meth:`tick`.  The next
  valid command clears it and output ramps up again.  The reference time is set by
  :meth:`reset` (activation); time running backwards (a restarted sim clock) restarts the
  reference at the new time.  A valid command stamped *ahead* of the caller's clock feeds it
  up to its stamp, at most one ``watchdog_s`` ahead of the clock: the clock lags (a sim-time
  node whose best-effort ``/clock`` samples were lost under load) and the command proves the
  controller alive at its stamp.  Without that, the next ``/clock`` sample jumps the clock past
  the reference and trips the watchdog before the queued commands are taken.
* **Ramp up and rate of rise.**  Every output rises at most at ``rise_rate_max_us_per_s``; for
  ``ramp_up_s`` after a start (:meth:`reset`), an e-stop reset or a watchdog recovery, at most
  at ``pulse_width_max_us / ramp_up_s``.  Timed by command stamps (``fes_stimulator.ramps``).
* **Emergency stop**, latched: :meth:`set_estop` (True) -> zero immediately and on every later
  command until :meth:`reset_estop` - which succeeds only once the estop input is released
  (the last :meth:`set_estop` was False).  A False estop input alone never resumes output.
  The stop is immediate (no ramp); the resume ramps up.
* **Controlled stop** (:meth:`begin_stop`: the node is told to stop, SIGINT / SIGTERM): the
  output ramps to zero over ``ramp_down_s`` from where it is, on the stop's own clock, and no
  command is taken any more; only the emergency stop is faster (immediate zero).
* **Update period.**  A valid command arriving less than ``limits.min_update_period_s`` after
  the last device update is *deferred*: counted, feeds the watchdog, but the output holds the
  previous update (the device could not take it).  Default period 0 (simulation).

Every output of :meth:`submit` carries the stamp of the command it answers; output values are
always a command that passed :meth:`check` with pulse widths lowered by a ramp or rise limit
(never raised), or all zeros.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Callable

from fes_msgs_py.stimulation import StimulationCommand, structural_problems, zero_command
from fes_msgs_py.validate import bounded
from .limits import DeviceLimits
from .ramps import RampParams, ramped_down, rise_limited, with_pulse_widths

ON_REJECT_CHOICES = ("hold", "zero")


def limit_problems(cmd: StimulationCommand, limits: DeviceLimits) -> list[str]:
    """Limit violations of cmd's finite values (shape problems: see structural_problems)."""
    problems: list[str] = []
    pw_max, pw_floor, i_max = limits.pulse_width_max_us, limits.pulse_width_min_nonzero_us, limits.current_max_ma
    f_min, f_max = limits.frequency_min_hz, limits.frequency_max_hz
    isfinite = math.isfinite
    for ch, pw, f, i in zip(cmd.channels, cmd.pulse_width_us, cmd.frequency_hz, cmd.current_ma):
        if isfinite(pw):
            if not 0.0 <= pw <= pw_max:
                problems.append(f"pulse_width_us[{ch}]: must be in [0, {pw_max:g}] us, got {pw!r}")
            elif 0.0 < pw < pw_floor:
                problems.append(f"pulse_width_us[{ch}]: must be 0 or >= {pw_floor:g} us (device floor), got {pw!r}")
        if isfinite(i) and not 0.0 <= i <= i_max:
            problems.append(f"current_ma[{ch}]: must be in [0, {i_max:g}] mA, got {i!r}")
        if isfinite(f) and f != 0.0 and not f_min <= f <= f_max:
            problems.append(f"frequency_hz[{ch}]: must be 0 (off) or in [{limits.frequency_min_hz:g}, "
                            f"{limits.frequency_max_hz:g}] Hz, got {f!r}")
    return problems


def command_problems(cmd: StimulationCommand, limits: DeviceLimits) -> list[str]:
    """Every reason to reject cmd under limits (empty list = acceptable)."""
    return structural_problems(cmd) + limit_problems(cmd, limits)


@dataclass(frozen=True)
class Verdict:
    """Result of :meth:`SafetyGate.check`: accepted or not, with every reason."""

    accepted: bool
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class GateOutput:
    """What :meth:`SafetyGate.submit` decided for one command.

    output: the command to deliver (stamp = the submitted command's stamp); accepted: the
    command passed every check; deferred: accepted but held back by the update period;
    blocked: the emergency stop is latched; reasons: why it was rejected or blocked.
    """

    output: StimulationCommand
    accepted: bool
    deferred: bool = False
    blocked: bool = False
    reasons: tuple[str, ...] = ()


@dataclass
class GateStatus:
    """Counters and state for diagnostics (a snapshot; see :meth:`SafetyGate.status`)."""

    accepted: int = 0
    rejected: int = 0
    deferred: int = 0
    blocked: int = 0
    watchdog_trips: int = 0
    watchdog_tripped: bool = False
    ramping_down: bool = False
    stopping: bool = False
    rise_limited: int = 0
    estop_latched: bool = False
    estop_input: bool = False
    last_rejection: str = ""
    last_rejection_stamp_ns: int = -1
    last_valid_ns: int | None = None
    output_is_zero: bool = True
    reasons_seen: dict[str, int] = field(default_factory=dict)


class SafetyGate:
    """Stateful gate between the controller's commands and the stimulator backend.

    limits: DeviceLimits; watchdog_s: longest gap between valid commands [s] (> 0);
    on_reject: "hold" or "zero" (see module docstring); extra_check: more reasons to reject
    (e.g. a backend's device-specific ``problems``).  Times are int nanoseconds of the
    caller's clock.  ramps: RampParams (ramp down, ramp up, rate of rise).
    """

    def __init__(self, limits: DeviceLimits | None = None, watchdog_s: float = 0.1,
                 on_reject: str = "hold",
                 extra_check: Callable[[StimulationCommand], list[str]] | None = None,
                 ramps: RampParams | None = None) -> None:
        if isinstance(watchdog_s, bool) or not isinstance(watchdog_s, (int, float)) \
                or not math.isfinite(watchdog_s) or watchdog_s <= 0:
            raise ValueError(f"watchdog_s must be a finite number > 0 [s], got {watchdog_s!r}")
        if on_reject not in ON_REJECT_CHOICES:
            raise ValueError(f"on_reject must be one of {ON_REJECT_CHOICES}, got {on_reject!r}")
        self.limits = limits if limits is not None else DeviceLimits()
        self.watchdog_s = float(watchdog_s)
        self.watchdog_ns = round(self.watchdog_s * 1e9)
        self.on_reject = on_reject
        self._extra_check = extra_check
        self._status = GateStatus()
        self._ref_ns: int | None = None      # last valid command (or reset) time
        self._clock_ns: int | None = None    # the latest caller's time seen (to see it run backwards)
        self._last_update_ns: int | None = None
        self._output = zero_command(0)
        self.ramps = ramps if ramps is not None else RampParams()
        self._ramp_down_ns = round(self.ramps.ramp_down_s * 1e9)
        self._ramp_up_ns = round(self.ramps.ramp_up_s * 1e9)
        self._resume_pending = True                  # the first valid command starts a ramp up
        self._resume_stamp: int | None = None
        self._shaped_stamp = 0                       # stamp of the last rise-limited output
        self._trip: tuple[int, StimulationCommand] | None = None   # (t_trip, output then): ramping down
        self._stopping = False                       # a controlled stop: ramping to zero for good

    # -- pure check -------------------------------------------------------------------------
    def check(self, cmd: StimulationCommand) -> Verdict:
        """Accept or reject cmd on its own (no state, no time)."""
        reasons = self._problems(cmd)
        return Verdict(not reasons, tuple(reasons))

    def _problems(self, cmd: StimulationCommand) -> list[str]:
        reasons = command_problems(cmd, self.limits)
        if not reasons and self._extra_check is not None:
            reasons = list(self._extra_check(cmd))
        return reasons

    # -- state ------------------------------------------------------------------------------
    @property
    def extra_check(self) -> Callable[[StimulationCommand], list[str]] | None:
        """The extra reasons to reject given at construction (None: only the limits)."""
        return self._extra_check

    @property
    def output(self) -> StimulationCommand:
        """What is being delivered now (always valid or zero)."""
        return self._output

    def status(self) -> GateStatus:
        s = self._status
        return GateStatus(**{**s.__dict__, "reasons_seen": dict(s.reasons_seen),
                             "output_is_zero": self._output.is_zero(), "ramping_down": self._trip is not None,
                             "stopping": self._stopping,
                             "last_valid_ns": self._ref_ns if s.accepted else None})

    def reset(self, now_ns: int) -> StimulationCommand:
        """Start (or restart) at now_ns: output zero, watchdog counts from now (activation)."""
        self._ref_ns = self._clock_ns = int(now_ns)
        self._last_update_ns = None
        self._status.watchdog_tripped = False
        self._trip = None
        self._resume_pending = True
        self._output = zero_command(int(now_ns))
        return self._output

    def _note_clock(self, now_ns: int) -> None:
        """Record the caller's time; the first time, or a clock run backwards, restarts the reference."""
        if self._ref_ns is None or (self._clock_ns is not None and now_ns < self._clock_ns):
            self._ref_ns = now_ns
        self._clock_ns = now_ns

    def _expired(self, now_ns: int) -> bool:
        self._note_clock(now_ns)
        assert self._ref_ns is not None
        return now_ns - self._ref_ns >= self.watchdog_ns

    def _zero(self, stamp_ns: int) -> StimulationCommand:
        self._trip = None
        self._output = zero_command(stamp_ns)
        return self._output

    def _ramp_output(self, now_ns: int, stamp_ns: int) -> StimulationCommand:
        """The ramp-down output at now_ns (zero once the ramp is over), stamped stamp_ns."""
        assert self._trip is not None
        t_trip, start = self._trip
        if now_ns - t_trip >= self._ramp_down_ns or start.is_zero():
            return self._zero(stamp_ns)
        pw = ramped_down(start.pulse_width_us, (now_ns - t_trip) / 1e9, self.ramps.ramp_down_s,
                         self.limits.pulse_width_min_nonzero_us)
        if self._output.channels == start.channels:     # a clock run backwards never raises the ramp
            pw = tuple(min(p, q) for p, q in zip(pw, self._output.pulse_width_us))
        self._output = StimulationCommand(*with_pulse_widths(pw, start.frequency_hz, start.current_ma), stamp_ns)
        return self._output

    def _shaped(self, cmd: StimulationCommand, stamp: int) -> StimulationCommand:
        """cmd with its pulse widths rise-limited from the last output (ramp up after a resume)."""
        if self._resume_pending:
            self._resume_pending = False
            self._resume_stamp = stamp
            self._shaped_stamp = stamp
        rate = self.ramps.rise_rate_max_us_per_s
        if self._resume_stamp is not None and stamp - self._resume_stamp < self._ramp_up_ns:
            rate = min(rate, self.limits.pulse_width_max_us / self.ramps.ramp_up_s)
        pw = rise_limited(cmd.pulse_width_us, self._output.pulse_width_us, (stamp - self._shaped_stamp) / 1e9,
                          rate, self.limits.pulse_width_min_nonzero_us)
        self._shaped_stamp = max(self._shaped_stamp, stamp)
        if pw == cmd.pulse_width_us:
            if type(cmd) is StimulationCommand and cmd.stamp_ns == stamp:
                return cmd                 # immutable and valid: deliver it as it is
            return StimulationCommand(cmd.pulse_width_us, cmd.frequency_hz, cmd.current_ma, stamp)
        self._status.rise_limited += 1
        return StimulationCommand(*with_pulse_widths(pw, cmd.frequency_hz, cmd.current_ma), stamp)

    def _reject(self, reasons: list[str], stamp_ns: int) -> None:
        s = self._status
        s.rejected += 1
        s.last_rejection = bounded("; ".join(reasons))
        s.last_rejection_stamp_ns = stamp_ns
        for key in {r.split(":", 1)[0].split("[", 1)[0] for r in reasons}:  # per command, per field
            s.reasons_seen[key] = s.reasons_seen.get(key, 0) + 1

    # -- inputs -----------------------------------------------------------------------------
    def submit(self, cmd: StimulationCommand, now_ns: int) -> GateOutput:
        """Judge cmd received at now_ns and return what to deliver (stamped like cmd)."""
        now_ns = int(now_ns)
        stamp = cmd.stamp_ns if isinstance(cmd.stamp_ns, int) and not isinstance(cmd.stamp_ns, bool) \
            and cmd.stamp_ns >= 0 else now_ns
        s = self._status
        reasons = self._problems(cmd)
        if s.estop_latched:
            s.blocked += 1
            if reasons:
                self._reject(reasons, stamp)
            return GateOutput(self._zero(stamp), accepted=False, blocked=True,
                              reasons=("emergency stop latched",) + tuple(reasons))
        if reasons:
            self._reject(reasons, stamp)
            if self.on_reject == "zero":
                self._trip_if_expired(now_ns)
                out = self._zero(stamp)
            elif self._trip_if_expired(now_ns) or self._trip is not None:
                out = self._ramp_output(now_ns, stamp)
            else:
                out = self._output.with_stamp(stamp)
                self._output = out
            return GateOutput(out, accepted=False, reasons=tuple(reasons))
        # valid command
        s.accepted += 1
        self._note_clock(now_ns)
        self._ref_ns = max(now_ns, min(stamp, now_ns + self.watchdog_ns))   # a lagging clock: the stamp
        s.watchdog_tripped = False
        if self._trip is not None:           # recovery during the ramp down: ramp up from here
            self._ramp_output(now_ns, stamp)
            self._trip = None
        period_ns = self.limits.min_update_period_ns
        if (period_ns > 0 and self._last_update_ns is not None
                and 0 <= now_ns - self._last_update_ns < period_ns):
            s.deferred += 1
            self._output = self._output.with_stamp(stamp)
            return GateOutput(self._output, accepted=True, deferred=True)
        self._last_update_ns = now_ns
        self._output = self._shaped(cmd, stamp)
        return GateOutput(self._output, accepted=True)

    def _trip_if_expired(self, now_ns: int) -> bool:
        """Trip the watchdog if it expired (starts the ramp down); True when it trips now."""
        if self._expired(now_ns) and not self._status.watchdog_tripped:
            self._status.watchdog_tripped = True
            self._status.watchdog_trips += 1
            self._resume_pending = True
            assert self._ref_ns is not None
            self._trip = (self._ref_ns + self.watchdog_ns, self._output)   # the ramp starts at the deadline
            return True
        return False

    def tick(self, now_ns: int) -> StimulationCommand | None:
        """Watchdog check at now_ns: returns the output to deliver when the watchdog trips now
        or its ramp down is in progress (the last ramp step is the zero output), else None."""
        now_ns = int(now_ns)
        if self._trip_if_expired(now_ns) or self._trip is not None:
            return self._ramp_output(now_ns, now_ns)
        return None

    # -- controlled stop ----------------------------------------------------------------------
    @property
    def stopping(self) -> bool:
        """A controlled stop began (:meth:`begin_stop`): the output only falls, to zero."""
        return self._stopping

    def begin_stop(self, now_ns: int) -> None:
        """A controlled stop at now_ns (the stop's own clock, e.g. steady: in lockstep the sim
        clock stands still once a node is gone): from the output now, or from the level of a
        ramp down in progress, every channel ramps linearly to zero over ``ramp_down_s``; no
        command is taken any more (the caller stops submitting).  Idempotent."""
        if self._stopping:
            return
        self._stopping = True
        self._trip = (int(now_ns), self._output)

    def stop_step(self, now_ns: int, stamp_ns: int) -> StimulationCommand:
        """The stop ramp's output at now_ns (the clock of :meth:`begin_stop`), stamped stamp_ns;
        all zeros once the ramp is over or an emergency stop zeroed it."""
        if self._trip is None or self._status.estop_latched:
            return self._zero(int(stamp_ns))
        return self._ramp_output(int(now_ns), int(stamp_ns))

    def set_estop(self, asserted: bool, now_ns: int) -> StimulationCommand | None:
        """Emergency-stop input; True latches (returns the zero output when newly latched)."""
        s = self._status
        s.estop_input = bool(asserted)
        if asserted and not s.estop_latched:
            s.estop_latched = True
            return self._zero(int(now_ns))
        return None

    def restore_latch(self) -> None:
        """A latch persisted by an earlier driver (input unknown: taken as released)."""
        self._status.estop_latched = True
        self._zero(self._output.stamp_ns)

    def reset_estop(self) -> tuple[bool, str]:
        """Clear the latch if the estop input is released; returns (done, message)."""
        s = self._status
        if not s.estop_latched:
            return True, "emergency stop was not latched"
        if s.estop_input:
            return False, "emergency stop input still asserted (publish false on fes/estop first)"
        s.estop_latched = False
        self._ref_ns = self._clock_ns = None  # watchdog restarts at the next submit/tick
        self._resume_pending = True
        return True, "emergency stop reset; output stays zero until the next valid command, then ramps up"
