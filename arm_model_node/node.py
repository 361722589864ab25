"""Arm-model node (console script ``fes-arm-model-node``): the patient's voluntary arm support.

Subscribes ``shoulder_state``; answers every message with ``handle_wrench`` carrying the
*same* stamp (the load for that tick), computed by ``arm_model_node.arm.ArmModel`` at
t_s = (stamp - the run's start) * 1e-9 (``fes_msgs_py.timebase.RunStart``: the start the plant's tag
announces, else the first stamp answered).  The learned reference starts at the seated pose it is given (``seated_*``,
fes-launch computes it from the patient) or the patient's seated equilibrium, exactly as
``fes_sim.runner.run`` builds it.  Publishes ``/diagnostics``.  Stateless: a repeated
stamp gets the same answer.

Bad input is rejected, never answered (``docs/SAFETY.md``): a shoulder_state that does
not decode (NaN/inf, position/speed/rate out of range, not a planar unit quaternion, sec < 0 or
nanosec >= 1e9) or whose stamp is more than ``max_stamp_skew_s`` behind the node clock or
``max_stamp_ahead_s`` ahead of it (in lockstep one less ahead is held until ``/clock`` reaches it)
is counted per reason in /diagnostics (``shoulder_state_rejected_<reason>``, WARN while recent); no
handle_wrench is published for it.  The node clock is sim time in lockstep (use_sim_time true:
stamps compared directly) and the wall clock in realtime, where the stamps (ROS time) are
compared against wall clock - offset, the offset learned from the first accepted stamp and
re-learned from each accepted one.  shoulder_state is subscribed best-effort in realtime
(``fes_msgs_py.qos.subscription_qos``).  No valid
shoulder_state for ``sensor_timeout_s`` (steady clock) is an ERROR.

Trust (``fes_graph.trust``): handle_wrench is signed with the run's key (``auth_key_file``), and
shoulder_state must be (``input_trust`` signed; or come from ``input_publishers``); an intrusion
is ERROR and no handle_wrench is published from then on.

Run alone::

    fes-arm-model-node --ros-args -p velocity_input:=plain -p force_y_limit_n:=300.0 -p auth_key_file:=RUN/auth.key

Parameters: every field of ``ArmParams`` (limits and normalisers, > 0) and ``velocity_input``;
``max_stamp_skew_s`` (1.0 s), ``max_stamp_ahead_s`` (0.05 s) and ``sensor_timeout_s`` (0.5 s).
"""
from __future__ import annotations

from dataclasses import fields
import sys

from rclpy.node import Node

from arm_model_node.arm import VELOCITY_INPUTS, ArmModel, ArmParams
from fes_msgs_py import auth, convert, signed
from fes_msgs_py import topics as T
from fes_graph.counting import PublishCounts
from fes_msgs_py.qos import qos_for, subscription_qos
from arm_model_node.core import ArmCore, reference_from_seated_pose
from fes_msgs_py.seated import SeatedPose
from fes_plant_node.patient_param import PATIENT_PARAM, patient_from_param
from fes_plant_node.seated_pose import patient_seated_pose
from fes_graph.diagnostics import DiagnosticsReporter
from fes_graph.inputs import INPUT_PARAMS, clocks, follow_sim_clock, input_policy, steady_ns
from fes_graph.main import run_node
from fes_graph.names import ARM_NODE
from fes_graph.params import ConfigError, RT_PRIORITY, Param, dataclass_from_params, declare_params, one_line
from fes_graph.trust import TRUST_PARAMS, InputTrust

_DEFAULTS = ArmParams()
#: shoulder_state decoded with the run's start the plant's tag announces (fes_msgs_py.timebase.RunStart)
_SHOULDER = convert.with_tag_times(convert.shoulder_state_from_msg)
PARAMETERS: tuple[Param, ...] = tuple(
    Param(f.name, getattr(_DEFAULTS, f.name), f"ArmParams.{f.name} (see arm_model_node/arm.py)",
          choices=VELOCITY_INPUTS) if f.name == "velocity_input" else
    Param(f.name, float(getattr(_DEFAULTS, f.name)), f"ArmParams.{f.name} (see arm_model_node/arm.py)",
          0.0, 1e4, lo_open=True)
    for f in fields(ArmParams)) + (
    PATIENT_PARAM,
    Param("seated_pose_from_patient", True, "true: the reference starts at the patient's seated equilibrium; "
          "false: at the seated pose given by the seated_* parameters (fes-launch gives it)"),
    *(Param(f"seated_{f.name}", 0.0, f"seated pose given: SeatedPose.{f.name} (fes_msgs_py/seated.py)", -10.0, 10.0)
      for f in fields(SeatedPose)),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s, steady clock]", 0.01, 60.0),
    RT_PRIORITY,
    *INPUT_PARAMS,
    Param("auth_key_file", "", "per-run key (fes_msgs_py.auth, 64 hex, mode 0600): handle_wrench is signed with "
          "it, shoulder_state must be (input_trust signed); fes-launch makes one; required"),
    *TRUST_PARAMS,
)


class ArmModelNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(ARM_NODE, **kwargs)
        self.publish_counts = PublishCounts()
        self.params = declare_params(self, PARAMETERS)
        arm_params = dataclass_from_params(ArmParams, self.params)
        pose = (patient_seated_pose(patient_from_param(self.params).params) if self.params["seated_pose_from_patient"]
                else dataclass_from_params(SeatedPose, self.params, "seated_"))
        policy = input_policy(self, self.params)
        try:
            key = auth.load_key(str(self.params["auth_key_file"]))
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._signer = auth.Signer(key, T.HANDLE_WRENCH)
        self.core = ArmCore(ArmModel(arm_params, reference_from_seated_pose(pose)), policy, steady_ns())
        self.trust = InputTrust(self, self.params, (T.SHOULDER_STATE,), key, policy.sim_time,
                                lambda: self.get_clock().now().nanoseconds)
        self._wrench_pub = self.publish_counts.counted(self, self.create_publisher(convert.WrenchStamped, T.HANDLE_WRENCH,
                                                               qos_for(T.HANDLE_WRENCH)))
        self._shoulder_sub = self.create_subscription(convert.Odometry, T.SHOULDER_STATE, self._on_shoulder,
                                                      subscription_qos(T.SHOULDER_STATE, policy.sim_time))
        self._clock_sub = follow_sim_clock(self, self._on_clock)
        self.diagnostics = DiagnosticsReporter(self, "arm model", self._status,
                                               self.params["diagnostics_period_s"])
        self.get_logger().info(f"ready: velocity_input={arm_params.velocity_input}")

    def _on_shoulder(self, msg) -> None:
        self._send(self.core.on_shoulder_input(self.trust.checked(T.SHOULDER_STATE, _SHOULDER, msg), *clocks(self)))

    def _on_clock(self, clock_ns: int, steady: int) -> None:
        for answer in self.core.on_clock(clock_ns, steady):
            self._send(answer)

    def _send(self, answer) -> None:
        if answer is not None and self.trust.intrusion is None:       # after an intrusion: no answer, ever
            self._wrench_pub.publish(signed.sign(self._signer, convert.shoulder_load_msg(*answer),
                                                 self.get_clock().now().nanoseconds))

    def _status(self) -> tuple[int, str, dict]:
        return self.trust.with_status(self.core.status(steady_ns()))

    def final_state(self) -> dict:
        """The exit record's final state: the diagnostics values."""
        return self._status()[2]


def main(argv: list[str] | None = None) -> int:
    return run_node("fes-arm-model-node", ArmModelNode, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
