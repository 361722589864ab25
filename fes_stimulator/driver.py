"""StimulatorDriver: authority + SafetyGate + backend, the whole logic of the driver node (no ROS).

The node's callbacks call exactly one method each with a converted input and the node
clock's time in int nanoseconds; everything the backend receives has passed the gate.
While inactive (lifecycle), commands are ignored and nothing is applied.

Authority (``fes_msgs_py.auth``, :class:`Authority`): a command whose tag does not authorise it
(unsigned, bad MAC, replayed, stale, future) never reaches the gate - no output, no watchdog
feed - and is counted per reason.  Every output is signed for the plant.  Control operations
(``reset_estop``, ``activate``, ``deactivate``) need an authorised tag on the wall clock, at
most ``CONTROL_MAX_AGE_S`` old, signed for this driver instance's nonce (announced in
/diagnostics as ``control_nonce``).  A latched emergency stop and the highest accepted control
sequence are kept in an :class:`~fes_stimulator.estop_store.EstopStore` and restored by a
restarted driver.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable

from fes_msgs_py import auth
from .backend import StimulatorBackend
from .estop_store import EstopStore
from fes_msgs_py.stimulation import StimulationCommand, zero_command
from .safety import GateOutput, SafetyGate

#: Age window of control operations [s, wall clock] (fes-stim-control signs just before it sends).
CONTROL_MAX_AGE_S = 1.0
#: /diagnostics stays WARN this long after the last unauthorised command [s, driver's clock].
UNAUTHORISED_WARN_S = 10.0

class DeviceFault(RuntimeError):
    """The backend's device failed (vanished, refused): output zero, the driver stops (exit 1)."""


# diagnostic levels (same numbers as diagnostic_msgs/DiagnosticStatus)
OK, WARN, ERROR, STALE = 0, 1, 2, 3


@dataclass(frozen=True)
class Health:
    """ROS-free diagnostic report: level (OK/WARN/ERROR/STALE), message, key/values."""

    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)


class Authority:
    """The per-run key in use: checks commands and control operations, signs applied outputs.

    max_command_age_s / max_command_future_s: the accepted age of a command's ``sent`` time on
    the driver's clock [s]."""

    def __init__(self, key: bytes, max_command_age_s: float = 0.25, max_command_future_s: float = 0.5) -> None:
        self.commands = auth.Verifier(key, auth.COMMAND, max_command_age_s, max_command_future_s)
        #: this driver instance's nonce, announced in /diagnostics (``control_nonce``): control
        #: operations sign it, so one signed for an earlier instance is refused as replayed
        self.nonce = auth.new_nonce()
        self.control = auth.Verifier(key, auth.CONTROL, CONTROL_MAX_AGE_S, CONTROL_MAX_AGE_S, instance=self.nonce)
        self.applied = auth.Signer(key, auth.APPLIED)

    def command_problem(self, cmd: StimulationCommand, tag: str, now_ns: int) -> str | None:
        return auth.stimulation_problem(self.commands, cmd, tag, now_ns)

    def control_problem(self, op: str, nonce: str, tag: str, wall_ns: int) -> str | None:
        return self.control.problem(tag, 0, (op, nonce), (), wall_ns)

    def applied_tag(self, out: StimulationCommand, now_ns: int) -> str:
        return auth.sign_stimulation(self.applied, out, now_ns)


class StimulatorDriver:
    """Composes a SafetyGate and a StimulatorBackend; see fes_stimulator.safety for rules.

    authority None: every command is taken as authorised (in-process tests of the gate only;
    the node always has one).  estop_store: where a latched stop survives a restart."""

    def __init__(self, gate: SafetyGate, backend: StimulatorBackend,
                 on_output: Callable[[StimulationCommand], None] | None = None, *,
                 authority: Authority | None = None, estop_store: EstopStore | None = None) -> None:
        self.gate = gate
        self.backend = backend
        self._on_output = on_output      # every delivered output (the node publishes it as applied)
        self.authority = authority
        self.estop_store = estop_store
        self.active = False
        self.device_fault = ""            # the backend's fault once seen: every later command ignored
        self.last_result: GateOutput | None = None
        self.last_control = ""
        if estop_store is not None and estop_store.latched():
            gate.restore_latch()
        if estop_store is not None and authority is not None:      # the replay state kept with the latch
            authority.control.last_seq = estop_store.control_last_seq()

    def activate(self, now_ns: int) -> None:
        """Start delivering: output zero, watchdog counts from now."""
        self.active = True
        self._deliver(self.gate.reset(now_ns))

    def deactivate(self, now_ns: int) -> None:
        """Stop delivering: a final all-zero output, then the backend stops."""
        if self.active:
            self._deliver(zero_command(int(now_ns)))
        self.active = False
        self.backend.stop()

    def on_command(self, cmd: StimulationCommand, now_ns: int, tag: str = "") -> GateOutput | None:
        """A command arrived: check its authority, gate it and apply the result (one output per
        authorised command; None when inactive or unauthorised)."""
        if not self.active or self.gate.stopping or self.device_fault:
            return None
        if self.authority is not None and self.authority.command_problem(cmd, tag, now_ns) is not None:
            return None
        self.last_result = self.gate.submit(cmd, now_ns)
        self._deliver(self.last_result.output)
        return self.last_result

    def on_unsigned_command(self, now_ns: int) -> None:
        """A command without a tag, sorted out from its header before it was deserialized (a
        flood): counted as ``on_command`` would count it (``auth_rejected[unsigned]``), no output."""
        if self.active and self.authority is not None:
            self.authority.commands.problem("", 0, (), (), now_ns)

    def on_tick(self, now_ns: int) -> StimulationCommand | None:
        """Watchdog tick: applies and returns the zero output if the watchdog trips now.  A
        backend fault (the device vanished) latches zero in the gate (not in the e-stop file: a
        restart with a working device needs no reset), is delivered and raises DeviceFault."""
        if not self.active or self.gate.stopping:
            return None
        fault = self.backend.fault()
        if fault and not self.device_fault:      # fails closed: zero from now on, reported, the node stops
            self.device_fault = fault
            self._deliver(self.gate.reset(now_ns))       # the gate's output zero: nothing to ramp at the stop
            raise DeviceFault(f"device fault: {fault}; output zero")
        out = self.gate.tick(now_ns)
        if out is not None:
            self._deliver(out)
        return out

    def begin_stop(self, now_ns: int) -> bool:
        """A controlled stop at now_ns (the stop's clock): from now on the output only ramps to
        zero (:meth:`stop_step`), commands are ignored.  False when there is nothing to ramp
        (inactive, or the output is zero already)."""
        if not self.active or self.gate.output.is_zero():
            return False
        self.gate.begin_stop(now_ns)
        return True

    def stop_step(self, now_ns: int, stamp_ns: int) -> StimulationCommand:
        """One step of the controlled stop's ramp (now_ns: the stop's clock), delivered."""
        out = self.gate.stop_step(now_ns, stamp_ns)
        self._deliver(out)
        return out

    def on_estop(self, asserted: bool, now_ns: int) -> StimulationCommand | None:
        """Emergency-stop input; latches zero output when asserted (also while inactive)."""
        out = self.gate.set_estop(asserted, now_ns)
        if out is not None and self.estop_store is not None:
            self.estop_store.latch("fes/estop asserted")
        if out is not None and self.active:
            self._deliver(out)
        return out

    def on_control(self, op: str, nonce: str, tag: str, wall_ns: int | None = None) -> tuple[bool, str]:
        """An operation on fes/stimulator_control (nonce: the driver instance it was signed for):
        (authorised and done, message).  reset_estop is done here; activate / deactivate are only
        authorised here (the node runs the lifecycle transition).  An authorised operation's
        sequence is stored with the latch (a restarted driver continues above it)."""
        wall = time.time_ns() if wall_ns is None else wall_ns
        if not op:
            ok, msg = False, "unknown operation"
        elif self.authority is None:
            ok, msg = False, "no authority configured"
        else:
            problem = self.authority.control_problem(op, nonce, tag, wall)
            if problem is None and self.estop_store is not None and self.authority.control.last_seq is not None:
                self.estop_store.store_control_seq(self.authority.control.last_seq)
            ok, msg = (False, problem) if problem else self._control(op)
        parsed = auth.parse_tag(tag)
        ref = f" #{parsed[0]}" if parsed else ""      # the sender finds its own answer by its seq
        self.last_control = f"{op or '?'}{ref}: {'done' if ok else 'refused'}: {msg}"
        return ok, msg

    def _control(self, op: str) -> tuple[bool, str]:
        if op != "reset_estop":
            return True, "authorised"
        ok, msg = self.gate.reset_estop()
        if ok and self.estop_store is not None:
            self.estop_store.clear()
        return ok, msg

    def applied_tag(self, out: StimulationCommand, now_ns: int) -> str:
        """The tag the plant checks on stimulation/applied ('' without authority)."""
        return "" if self.authority is None else self.authority.applied_tag(out, now_ns)

    def _deliver(self, out: StimulationCommand) -> None:
        self.backend.apply(out)
        if self._on_output is not None:
            self._on_output(out)

    def health(self, now_ns: int | None = None) -> Health:
        """Level, message and values for /diagnostics at now_ns (the driver's clock; None: as of
        the last event).  Unauthorised commands give WARN for ``UNAUTHORISED_WARN_S`` after the
        last one, then the level returns to OK (their counts stay in the values)."""
        s = self.gate.status()
        values = {
            "backend": self.backend.name,
            "active": str(self.active).lower(),
            "accepted": str(s.accepted),
            "rejected": str(s.rejected),
            "deferred": str(s.deferred),
            "blocked_by_estop": str(s.blocked),
            "watchdog_s": f"{self.gate.watchdog_s:g}",
            "watchdog_tripped": str(s.watchdog_tripped).lower(),
            "watchdog_trips": str(s.watchdog_trips),
            "estop_latched": str(s.estop_latched).lower(),
            "estop_input": str(s.estop_input).lower(),
            "output_is_zero": str(s.output_is_zero).lower(),
            "last_rejection": s.last_rejection,
            "last_rejection_stamp_ns": str(s.last_rejection_stamp_ns),
            "on_reject": self.gate.on_reject,
            "ramping_down": str(s.ramping_down).lower(),
            "stopping": str(s.stopping).lower(),
            "rise_limited": str(s.rise_limited),
            "last_control": self.last_control,
        }
        if self.authority is not None:
            values["control_nonce"] = self.authority.nonce
            values.update(self.authority.commands.counts.as_values("auth_"))
            values.update(self.authority.control.counts.as_values("control_"))
        if self.estop_store is not None:
            values["estop_state_file"] = str(self.estop_store.path)
        values.update(self.backend.status())
        for key, n in sorted(s.reasons_seen.items()):
            values[f"rejected[{key}]"] = str(n)
        values["device_fault"] = self.device_fault
        if self.device_fault:
            return Health(ERROR, f"device fault: {self.device_fault}; output zero", values)
        if s.estop_latched:
            return Health(ERROR, "emergency stop latched: output zero", values)
        if not self.active:
            return Health(WARN, "inactive: no output", values)
        if s.stopping:
            return Health(WARN, "stopping: every channel ramps to zero", values)
        if s.watchdog_tripped:
            return Health(ERROR, f"watchdog: no valid command for {self.gate.watchdog_s:g} s, output zero", values)
        if self.last_result is not None and not self.last_result.accepted:
            return Health(WARN, f"last command rejected ({s.rejected} in total): {s.last_rejection}", values)
        counts = self.authority.commands.counts if self.authority is not None else None
        if counts is not None and counts.last_rejected_ns is not None:
            ago_s = None if now_ns is None else (now_ns - counts.last_rejected_ns) / 1e9
            if ago_s is None or ago_s < UNAUTHORISED_WARN_S:
                when = "" if ago_s is None else f" {max(ago_s, 0.0):.1f} s ago"
                # what changes goes after the first ':' (the node reports each new message prefix at once)
                return Health(WARN, f"unauthorised commands ignored: {values['auth_rejected']}, "
                                    f"last{when}: {counts.last_reason}", values)
        return Health(OK, "ok", values)
