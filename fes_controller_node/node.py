"""Controller node (console script ``fes-controller-node``): a stimulation strategy in the graph.

Subscribes ``joint_states`` and ``handle_wrench``; once joint_states of stamp t_k (and, for a
strategy that reads the handle load, i.e. chrelms, handle_wrench of t_k) are there, asks the strategy (``make_strategy(strategy, ...)``) with
t_s = (t_k - the run's start) * 1e-9 and publishes ``stimulation/command`` stamped t_k (current 100 mA on active
channels, as ``fes_sim.runner``), signed with the run's key (``auth_key_file``,
``fes_msgs_py.auth``: seq, the node clock's time of sending, HMAC) - the driver takes nothing else.  A repeated stamp gets the cached answer (a stateful strategy
is asked once per tick).  Publishes ``/diagnostics``.  Pairing logic: ``fes_controller_node.core.ControllerCore``.

Bad input is rejected, never answered (``docs/SAFETY.md``): a joint_states or
handle_wrench that does not decode (NaN/inf, names not exactly ankle/knee/hip in order, wrong
lengths, |phi| > pi, rates or loads out of range, sec < 0 or nanosec >= 1e9) or whose stamp is
more than ``max_stamp_skew_s`` behind the node clock or ``max_stamp_ahead_s`` ahead of it (in
lockstep one less ahead of the sim clock is held until ``/clock`` reaches it) is counted per reason in /diagnostics
(``joint_states_rejected_<reason>``, WARN while recent) and never reaches the strategy.  The
node clock: in lockstep (use_sim_time true) sim time from the plant's /clock, against which
the stamps (plant time) are compared directly; in realtime (use_sim_time false) the stamps
are ROS time (the plant's, or a sensor driver's wall clock) and are compared against
wall clock - offset, the offset (wall - stamp) learned from the first accepted stamp and
re-learned from each accepted one (this follows the start handshake's republished tick 0 and
a sender's clock offset; a jump beyond the skew is rejected).  The strategy's time t_s counts
from the start the plant's signed tag announces (its tick-0 stamp; a realtime plant moves it
when it restamps a republished tick 0, whose copies get the cached answer), else from the first
stamp answered (``fes_msgs_py.timebase.RunStart``).  QoS of the sensor inputs:
``fes_msgs_py.qos.subscription_qos`` (best-effort in realtime: a driver publishing with
``qos_profile_sensor_data`` is received).  No valid joint_states for ``sensor_timeout_s`` (steady
clock) is an ERROR ("no valid joint_states for X s"); no command is published until valid
input returns (the stimulator driver's watchdog ramps stimulation down meanwhile).

Trust (``fes_graph.trust``, ``docs/SAFETY.md``): with ``input_trust`` signed (default) only
inputs signed with the run's key are taken (the plant's joint_states, the arm model's
handle_wrench); with ``publishers`` only those of the nodes in ``input_publishers``.  An intrusion
(a stranger publishing an input in publishers trust, a second ``/clock`` publisher with sim time)
is ERROR in /diagnostics and no command is published from then on.  Physically impossible
inputs (``fes_msgs_py.plausible``: rates that do not fit the angles, loads beyond the arms') are
refused and counted (``implausible``).

Run alone::

    fes-controller-node --ros-args -p strategy:=pdmr -p rate_hz:=100 -p max_stamp_skew_s:=1.0 \
        -p sensor_timeout_s:=0.5
"""
from __future__ import annotations

import sys

from rclpy.node import Node

from fes_controller_node.strategies import make_strategy, options_from_params, strategy_names, strategy_parameters, warm_up
from fes_plant_node.patient_param import PATIENT_PARAM, patient_from_param
from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_graph.counting import PublishCounts
from fes_msgs_py.qos import qos_for, subscription_qos
from fes_controller_node.core import ControllerCore
from fes_msgs_py import auth
from fes_graph.diagnostics import DiagnosticsReporter
from fes_graph.inputs import INPUT_PARAMS, clocks, follow_sim_clock, input_policy, steady_ns
from fes_graph.trust import LOAD_BOUND_PARAMS, RATE_BOUND_PARAMS, TRUST_PARAMS, InputTrust, plausibility
from fes_graph.main import run_node
from fes_graph.names import CONTROLLER_NODE
from fes_graph.params import ConfigError, RT_PRIORITY, Param, declare_params, one_line

PARAMETERS: tuple[Param, ...] = (
    Param("strategy", "none", "stimulation strategy (fes_controller_node.strategies registry)",
          choices=strategy_names()),
    Param("rate_hz", 100.0, "control tick rate [Hz] the strategy is designed for (inverse model, "
          "integrators)", 1.0, 1000.0),
    PATIENT_PARAM,
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s, steady clock]", 0.01, 60.0),
    RT_PRIORITY,
    Param("auth_key_file", "", "per-run key (fes_msgs_py.auth, 64 hex, mode 0600) that authorises "
          "stimulation messages; fes-launch makes one; required"),
    *INPUT_PARAMS,
    *TRUST_PARAMS,
    *LOAD_BOUND_PARAMS,
    *RATE_BOUND_PARAMS,
) + strategy_parameters()


def strategy_kwargs(params: dict) -> dict:
    """make_strategy keyword arguments for the chosen strategy from the node's parameters."""
    options = options_from_params(params["strategy"], params)
    return {"rate_hz": params["rate_hz"], "plant_params": patient_from_param(params).params, **options}


class ControllerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(CONTROLLER_NODE, **kwargs)
        self.publish_counts = PublishCounts()
        self.params = declare_params(self, PARAMETERS)
        try:
            kwargs = strategy_kwargs(self.params)
            strategy = make_strategy(self.params["strategy"], **kwargs)
            warm_up(self.params["strategy"], **kwargs)  # before we can be matched
        except (ValueError, ImportError) as exc:
            raise ConfigError(f"strategy {self.params['strategy']}: {one_line(exc)}") from None
        try:
            key = auth.load_key(str(self.params["auth_key_file"]))
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._signer = auth.Signer(key, auth.COMMAND)
        policy = input_policy(self, self.params)
        self.core = ControllerCore(strategy, policy, steady_ns(), plausibility(self.params))
        self.trust = InputTrust(self, self.params, (T.JOINT_STATES, T.HANDLE_WRENCH), key, policy.sim_time,
                                lambda: self.get_clock().now().nanoseconds)
        self._cmd_pub = self.publish_counts.counted(self, self.create_publisher(convert.JointState, T.STIM_COMMAND,
                                                            qos_for(T.STIM_COMMAND)))
        self._ctl_subs = [
            self.create_subscription(convert.JointState, T.JOINT_STATES, self._on_joints,
                                     subscription_qos(T.JOINT_STATES, policy.sim_time)),
            self.create_subscription(convert.WrenchStamped, T.HANDLE_WRENCH, self._on_wrench,
                                     subscription_qos(T.HANDLE_WRENCH, policy.sim_time)),
        ]
        self._clock_sub = follow_sim_clock(self, self._on_clock)
        self.diagnostics = DiagnosticsReporter(self, "controller", self._status,
                                               self.params["diagnostics_period_s"])
        self.get_logger().info(f"ready: strategy={strategy.name} rate_hz={self.params['rate_hz']:g}")

    def _on_joints(self, msg) -> None:
        self._send(self.core.on_joints_input(self.trust.checked(T.JOINT_STATES, convert.joint_state_from_msg, msg),
                                             *clocks(self)))

    def _on_wrench(self, msg) -> None:
        self._send(self.core.on_load_input(self.trust.checked(T.HANDLE_WRENCH, convert.shoulder_load_from_msg, msg),
                                           *clocks(self)))

    def _on_clock(self, clock_ns: int, steady: int) -> None:
        for cmd in self.core.on_clock(clock_ns, steady):
            self._send(cmd)

    def _send(self, cmd) -> None:
        if cmd is not None and self.trust.intrusion is None:      # after an intrusion: no command, ever
            tag = auth.sign_stimulation(self._signer, cmd, self.get_clock().now().nanoseconds)
            self._cmd_pub.publish(convert.stim_command_msg(cmd, tag))

    def _status(self) -> tuple[int, str, dict]:
        c = self.core
        level, message, inputs = c.status(steady_ns())
        return self.trust.with_status((level, message, {"strategy": c.strategy.name, "answered": c.answered,
                                                        "repeated": c.repeated, "ignored_old_stamps": c.ignored,
                                                        **inputs}))

    def final_state(self) -> dict:
        """The exit record's final state: the diagnostics values."""
        return self._status()[2]


def main(argv: list[str] | None = None) -> int:
    return run_node("fes-controller-node", ControllerNode, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
