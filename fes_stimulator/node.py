"""Stimulator-driver node (rclpy lifecycle node; console script ``fes-stimulator-driver``).

Subscribes ``stimulation/command``, ``fes/estop`` and ``fes/stimulator_control``; publishes
``stimulation/applied`` (one message per authorised command and per ramp step, same header
stamp, signed for the plant, only while *active*) and ``/diagnostics``.  Commands must carry
the controller's tag (key file ``auth_key_file``, ``fes_msgs_py.auth``); anything else is
ignored and counted.  The lifecycle's own ROS services are switched off: configure/activate
happen at start (``autostart``) or by an authorised ``activate`` / ``deactivate`` on
``fes/stimulator_control``, and ``reset_estop`` there clears a latched emergency stop once
``fes/estop`` is false (``fes-stim-control``); each operation must be signed for this
instance's nonce, announced as ``control_nonce`` in /diagnostics.  SIGINT / SIGTERM: a
controlled stop (every channel ramps to zero over ``ramp_down_s``, :meth:`StimulatorDriverNode.ramp_to_zero`),
then exit.  A device fault (the RehaStim 2 gone) zeroes, reports ERROR and exits 1.  All logic
is in ``fes_stimulator.driver`` / ``safety``; callbacks are one line.

Run::

    python -m fes_stimulator.node --ros-args -p watchdog_s:=0.1 -p use_sim_time:=true

Parameters (read-only after start; ranges enforced at start, a bad value exits with code 2
and a one-line message): see ``PARAMETERS`` below.  ``autostart`` (default true) configures
and activates the node itself, so no lifecycle manager is needed.
"""
from __future__ import annotations

import os
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from rclpy.task import Future

from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_msgs_py.qos import flood_qos, qos_for
from fes_graph.counting import PublishCounts

from fes_graph.main import run_node
from fes_graph.params import ConfigError, RT_PRIORITY, Param, dataclass_from_params, declare_params, one_line, params_from_dataclass
from fes_graph.run_records import RUN_DIR_ENV
from fes_graph.trust import TRUST_PARAMS, ClockGuard
from fes_msgs_py import auth

from .backend import BACKENDS, make_backend
from .check_budget import CheckBudget
from fes_msgs_py.stimulation import StimulationCommand
from .driver import Authority, DeviceFault, StimulatorDriver
from .estop_store import EstopStore, default_path
from .limits import DeviceLimits
from .ramps import RampParams
from .safety import ON_REJECT_CHOICES, SafetyGate

NODE_NAME = "stimulator_driver"
#: Tagged commands authenticated back to back at most (the CheckBudget's bucket): a burst of
#: republished ticks' commands after a stall fits.
CHECK_BURST = 50


PARAMETERS: tuple[Param, ...] = params_from_dataclass(DeviceLimits) + params_from_dataclass(RampParams) + (
    Param("watchdog_s", 0.1, "longest time without a valid command before all channels ramp to zero "
           "[s, node clock]; up to 10 s only for a driver on a bench without a patient, whose commands come "
           "by hand (the node tests); fes-launch, a patient's graph, refuses more than 0.5 s", 0.001, 10.0),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s, steady clock]", 0.01, 60.0),
    RT_PRIORITY,
    Param("on_reject", "hold", "output after a rejected command: 'hold' the last valid one "
           "(until the watchdog) or 'zero'", choices=ON_REJECT_CHOICES),
    Param("backend", "sim", f"stimulator backend: one of {sorted(BACKENDS)}", choices=tuple(sorted(BACKENDS))),
    Param("autostart", True, "configure and activate at start (no lifecycle manager needed)"),
    Param("auth_key_file", "", "per-run key (fes_msgs_py.auth, 64 hex, mode 0600) that authorises "
          "stimulation messages; fes-launch makes one; required"),
    Param("max_command_age_s", 0.25, "reject a command signed longer ago than this on the driver's clock "
          "[s] (stale; at most 0.5 s: an older command is no answer to the patient's state)", 0.001, 0.5),
    Param("max_command_future_s", 0.5, "reject a command signed further ahead of the driver's clock than "
          "this [s]", 0.001, 0.5),
    Param("max_checked_commands_per_s", 400.0, "signed commands authenticated per second at most (steady clock; "
          "it must exceed the tick rate: fes-launch gives 4 x --rate-hz): beyond it a tagged command is dropped "
          "and counted (rate_limited), so a flood signed with a wrong key cannot stall the driver "
          "(fes_stimulator/check_budget.py)", 10.0, 100000.0),
    *(p for p in TRUST_PARAMS if p.name == "clock_publisher"),     # use_sim_time: ClockGuard
    Param("estop_state_file", "", "file that keeps a latched emergency stop across driver restarts "
          "until an authorised reset; '' = <$FES_RUN_DIR or ~/.local/state/fes_standing_up>/<node>.estop"),
    # backend rehastim2 (fes_stimulator/rehastim2.py); limits are tightened to the device's
    Param("rehastim2.port", "", "serial port of the RehaStim 2, e.g. /dev/ttyUSB0"),
    Param("rehastim2.electrodes", "gluteal:1,quadriceps:2,hamstrings:3,triceps_surae:4,tibialis:5",
          "channel -> electrode 1..8, '<channel>:<n>,...'"),
    Param("rehastim2.calibration_file", "", "patient calibration (YAML/JSON): threshold_ma, max_ma per channel"),
    Param("rehastim2.frequency_hz", 30.0, "the strategy's stimulation frequency [Hz]; the nearest "
          "realisable main interval is used (reported) or the start is refused", 1.0, 50.0),
    Param("rehastim2.frequency_tolerance_hz", 0.5, "largest accepted |realised - requested| frequency [Hz]",
          0.0, 10.0),
    Param("rehastim2.startup_timeout_s", 3.0, "time for the device to answer at configure [s]", 0.1, 60.0),
    Param("rehastim2.keepalive_s", 0.5, "device keep-alive period, sent only while commands arrive this "
          "recently [s]", 0.05, 0.9),
)


#: Steps of the controlled stop's ramp, and the shortest time between two (a RehaStim 2 takes an
#: update every 20 ms at most): ramp_down_s 0.5 s -> 25 steps of 20 ms.
STOP_RAMP_STEPS = 25
STOP_STEP_MIN_S = 0.02
#: How much longer than ramp_down_s the stop spins before it gives up (a starved machine) [s].
STOP_SPIN_MARGIN_S = 2.0


def stop_step_s(ramp_down_s: float) -> float:
    """The period of the controlled stop's steps [s]: ramp_down_s / STOP_RAMP_STEPS, at least 20 ms."""
    return max(STOP_STEP_MIN_S, ramp_down_s / STOP_RAMP_STEPS)


def estop_path(values: dict[str, object], node_name: str) -> str:
    """The e-stop latch file: the parameter, else the run directory's, else the state directory's."""
    return str(values["estop_state_file"]) or str(default_path(node_name, os.environ.get(RUN_DIR_ENV)))


def build_driver(values: dict[str, object], on_apply, node_name: str = NODE_NAME) -> StimulatorDriver:
    """Core objects from parameter values; ConfigError (one line) when inconsistent."""
    try:
        key = auth.load_key(str(values["auth_key_file"]))
        authority = Authority(key, float(values["max_command_age_s"]), float(values["max_command_future_s"]))
        limits = dataclass_from_params(DeviceLimits, values)
        ramps = dataclass_from_params(RampParams, values)
        if values["on_reject"] not in ON_REJECT_CHOICES:
            raise ValueError(f"on_reject must be one of {ON_REJECT_CHOICES}, got {values['on_reject']!r}")
        backend = make_backend(str(values["backend"]), settings={
            k.split(".", 1)[1]: v for k, v in values.items() if k.startswith(f"{values['backend']}.")})
        gate = SafetyGate(backend.limits(limits), float(values["watchdog_s"]), str(values["on_reject"]),
                          extra_check=backend.problems, ramps=ramps)
    except ValueError as exc:
        raise ConfigError(one_line(exc)) from None
    return StimulatorDriver(gate, backend, on_output=on_apply, authority=authority,
                            estop_store=EstopStore(estop_path(values, node_name)))


class StimulatorDriverNode(LifecycleNode):
    """Thin shell around StimulatorDriver; kwargs go to rclpy's Node (e.g. context)."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, enable_communication_interface=False, **kwargs)
        self.publish_counts = PublishCounts()
        self.params = declare_params(self, PARAMETERS)
        self.driver = build_driver(self.params, self._publish_applied, node_name)
        self.check_budget = CheckBudget(float(self.params["max_checked_commands_per_s"]), burst=CHECK_BURST)
        self._applied_pub = None
        self._drv_subs: list = []
        self._watchdog_timer = None
        self._last_level: tuple[int, str] | None = None
        self._last_estop: tuple[bool, bool] | None = None
        self.configure_error = ""
        self._diag_pub = self.publish_counts.counted(self, self.create_publisher(convert.DiagnosticArray, T.DIAGNOSTICS,
                                                             qos_for(T.DIAGNOSTICS)))
        self._diag_timer = self.create_timer(float(self.params["diagnostics_period_s"]), self.publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._control_sub = self.create_subscription(convert.String, T.STIM_CONTROL, self._on_control,
                                                     qos_for(T.STIM_CONTROL))
        # on sim time the watchdog and the commands' age follow /clock: one publisher, the plant
        self.clock_guard = (ClockGuard(self, str(self.params["clock_publisher"]), self._stop_on_clock_intrusion)
                            if self.get_parameter("use_sim_time").value else None)

    # -- helpers ----------------------------------------------------------------------------
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _publish_applied(self, cmd: StimulationCommand) -> None:
        now = self._now_ns()                # one clock read per output: the tag and the health
        if self._applied_pub is not None:
            self._applied_pub.publish(convert.stim_command_msg(cmd, self.driver.applied_tag(cmd, now)))
        self._diagnostics_on_change(now)

    def _diagnostics_on_change(self, now_ns: int) -> None:
        level, message, _ = self._health(now_ns)
        key = (level, message.split(":", 1)[0])
        if key != self._last_level:
            self._last_level = key
            self.publish_diagnostics()

    def _health(self, now_ns: int) -> tuple[int, str, dict[str, str]]:
        """(level, message, values): the driver's health, the commands rate-limited and, on sim
        time, the /clock guard's (an intrusion is ERROR: no command taken, the output ramps down)."""
        h = self.driver.health(now_ns)
        level, message = h.level, h.message
        values = {**h.values, "rate_limited": str(self.check_budget.limited)}
        if self.clock_guard is not None:
            values.update(self.clock_guard.values())
            if self.clock_guard.intrusion is not None:
                level, message = convert.DIAG_ERROR, f"intrusion: {self.clock_guard.intrusion}"
        return level, message, values

    def publish_diagnostics(self) -> None:
        level, message, values = self._health(self._now_ns())
        values.update(self.publish_counts.subscriber_report(self))
        status = convert.diagnostic_status(f"{self.get_name()}: stimulation safety", level, message, values,
                                           hardware_id=self.driver.backend.name)
        self._diag_pub.publish(convert.diagnostic_array(self._now_ns(), [status]))

    # -- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            self.get_logger().info(self.driver.backend.start())
        except Exception as exc:     # no device, or it refused: the transition fails with the reason
            self.configure_error = one_line(exc)
            self.get_logger().error(self.configure_error)
            return TransitionCallbackReturn.FAILURE
        self._applied_pub = self.publish_counts.counted(self, self.create_lifecycle_publisher(
            convert.JointState, T.STIM_APPLIED, qos_for(T.STIM_APPLIED)))
        self._drv_subs = [
            self.create_subscription(convert.JointState, T.STIM_COMMAND, self._on_command, flood_qos(T.STIM_COMMAND),
                                     raw=True),      # an unsigned flood sorted out from the header
            self.create_subscription(convert.Bool, T.ESTOP, self._on_estop, qos_for(T.ESTOP)),
        ]
        # the watchdog's checks (and a ramp's steps): restarted by every accepted command, so the
        # fifth check after the last one falls on the watchdog's deadline (_on_command)
        self._watchdog_timer = self.create_timer(self.driver.gate.watchdog_s / 5.0, self._on_tick)
        return super().on_configure(state)

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        ret = super().on_activate(state)  # enables the lifecycle publisher first
        self.driver.activate(self._now_ns())
        return ret

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self.driver.deactivate(self._now_ns())  # final zero output while still enabled
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self.driver.deactivate(self._now_ns())
        self._release()
        return super().on_shutdown(state)

    def _release(self) -> None:
        for s in self._drv_subs:
            self.destroy_subscription(s)
        if self._watchdog_timer is not None:
            self.destroy_timer(self._watchdog_timer)
        if self._applied_pub is not None:
            self.destroy_lifecycle_publisher(self._applied_pub._pub)   # the CountingPublisher's
        self._drv_subs, self._watchdog_timer, self._applied_pub = [], None, None

    def final_state(self) -> dict:
        """The exit record's final state: the driver's health values and the commands rate-limited."""
        return self._health(self._now_ns())[2]

    def stop_output(self) -> None:
        """Final zero (if active) and backend stop; safe to call more than once."""
        self.driver.deactivate(self._now_ns())

    def close(self) -> None:
        """What run_node calls on the way out (SIGINT / SIGTERM): the controlled stop, then the
        final zero and the backend's stop."""
        self.ramp_to_zero()
        self.stop_output()

    def ramp_to_zero(self) -> None:
        """The controlled stop: every channel ramps from its output to zero over ``ramp_down_s``
        on the steady clock (in lockstep the sim clock stands still once a node is gone), one
        signed ``stimulation/applied`` per step (:func:`stop_step_s`); the executor keeps
        spinning, so an e-stop still zeroes at once.  Nothing to do when inactive or at zero."""
        ramp = self._begin_stop_ramp("controlled stop") if self.executor is not None else None
        if ramp is None:
            return
        timer, done, steps = ramp
        self.executor.spin_until_future_complete(done, timeout_sec=self.driver.gate.ramps.ramp_down_s
                                                 + STOP_SPIN_MARGIN_S)
        self.destroy_timer(timer)
        self.get_logger().info(f"controlled stop: {steps[0]} steps, output "
                               f"{'zero' if self.driver.gate.output.is_zero() else 'not zero yet: the final zero follows'}")

    def _begin_stop_ramp(self, why: str):
        """Begin the controlled stop's ramp on the steady clock: (its timer, a Future done at
        zero, [steps so far]), or None when there is nothing to ramp."""
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if not self.driver.begin_stop(steady.now().nanoseconds):
            return None
        if self._watchdog_timer is not None:
            self._watchdog_timer.cancel()              # the stop times the ramp now
        self.get_logger().info(f"{why}: ramping to zero over {self.driver.gate.ramps.ramp_down_s:g} s")
        done: Future = Future()
        steps = [0]

        def step() -> None:
            if done.done():
                return
            steps[0] += 1
            if self.driver.stop_step(steady.now().nanoseconds, self._now_ns()).is_zero():
                done.set_result(True)

        timer = self.create_timer(stop_step_s(self.driver.gate.ramps.ramp_down_s), step, clock=steady)
        step()
        return timer, done, steps

    def _stop_on_clock_intrusion(self) -> None:
        """A /clock intrusion: the controlled stop on the steady clock, since the sim clock the
        watchdog would ramp on is the stranger's to move; its timer ends at zero."""
        ramp = self._begin_stop_ramp("/clock intrusion")
        if ramp is not None:
            timer, done, _ = ramp
            done.add_done_callback(lambda _f: timer.cancel())

    # -- callbacks (one line each) ----------------------------------------------------------
    def _on_command(self, raw: bytes) -> None:
        head = convert.raw_header(raw)
        if head is not None and head[1]:
            return self.driver.on_unsigned_command(self._now_ns())
        if not self.check_budget.take(time.monotonic_ns()):
            return None
        if self.clock_guard is not None and not self.clock_guard.trusted():
            return self._diagnostics_on_change(self._now_ns())
        msg = convert.from_raw(raw, convert.JointState)
        fed = self.driver.on_command(convert.stim_command_from_msg(msg, check=False), self._now_ns(), convert.auth_tag(msg))
        if fed is not None and fed.accepted:
            self._watchdog_timer.reset()

    def _on_estop(self, msg) -> None:
        self.driver.on_estop(convert.estop_from_msg(msg), self._now_ns())
        self._diagnostics_on_estop()

    def _diagnostics_on_estop(self) -> None:
        """/diagnostics at once when the e-stop's input or latch changed (fes-stim-control waits for it)."""
        s = self.driver.gate.status()
        if (s.estop_input, s.estop_latched) != self._last_estop:
            self._last_estop = (s.estop_input, s.estop_latched)
            self.publish_diagnostics()

    def _on_tick(self) -> None:
        try:
            self.driver.on_tick(self._now_ns())
        except DeviceFault:                 # reported as ERROR, then the spin ends (exit 1)
            self.publish_diagnostics()
            raise

    def _on_control(self, msg) -> None:
        self.control(*auth.parse_control(msg.data))

    def control(self, op: str, nonce: str, tag: str) -> None:
        """An operation from fes/stimulator_control: authorised by the driver core, then the
        lifecycle transition of an activate / deactivate; every outcome is logged and reported."""
        authorised, _ = self.driver.on_control(op, nonce, tag)
        if authorised and op == "activate" and not self.driver.active:
            if self._state_machine.current_state[1] == "unconfigured":
                self.trigger_configure()
            self.trigger_activate()
        elif authorised and op == "deactivate" and self.driver.active:
            self.trigger_deactivate()
        self.get_logger().info(f"control: {self.driver.last_control}")
        self.publish_diagnostics()


def make_node() -> StimulatorDriverNode:
    """The driver node, configured and activated when `autostart` (no lifecycle manager)."""
    node = StimulatorDriverNode()
    if node.params["autostart"]:
        for step in (node.trigger_configure, node.trigger_activate):
            if step() != TransitionCallbackReturn.SUCCESS:
                raise ConfigError(f"lifecycle transition {step.__name__} failed"
                                  + (f": {node.configure_error}" if node.configure_error else ""))
    node.get_logger().info(f"ready: backend={node.driver.backend.name} "
                           f"active={node.driver.active} watchdog_s={node.driver.gate.watchdog_s:g}")
    return node


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fes-stimulator-driver`` / ``python -m fes_stimulator.node``: the graph's
    node main (own SIGINT/SIGTERM handling, so `close()` publishes the final zero output)."""
    return run_node("fes-stimulator-driver", make_node, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
