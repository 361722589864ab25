"""IMU estimator node (console script ``fes-imu-estimator``): three segment IMUs -> the contract's
``joint_states`` and ``shoulder_state``, as an IMU-based FES system measures them.

Subscribes ``imu/shank``, ``imu/thigh``, ``imu/trunk`` (sensor_msgs/Imu, best-effort sensor QoS:
the plant with ``sensors:=imu`` or real IMU drivers); once the three samples of a stamp are in,
publishes ``joint_states`` and ``shoulder_state`` with that stamp (the complementary filter of
``fes_imu_estimator.estimator``; pairing, repeated and stale stamps: ``fes_imu_estimator.core``)
and ``/diagnostics``.  The chain (segment lengths, gravity) is the patient's (``patient``); the
IMUs' mounting points are given as fractions of their segments (``*_mount_fraction``, the same
names and defaults as the plant's ``imu_*``).  In lockstep run it with ``use_sim_time:=true``.

Run alone::

    fes-imu-estimator --ros-args -p use_sim_time:=true -p k_p_per_s:=2.0 -p auth_key_file:=RUN/auth.key

Bad input is rejected and counted per topic and reason (``imu_<segment>_rejected_<reason>`` in
/diagnostics), never answered; no valid IMU sample for ``sensor_timeout_s`` is an ERROR.

Trust (``fes_graph.trust``): joint_states and shoulder_state are signed with the run's key
(``auth_key_file``); imu/* must be signed (the plant signs them; ``input_trust`` signed) or come
from the nodes in ``input_publishers`` (IMU drivers that cannot sign: ``input_trust`` publishers).
"""
from __future__ import annotations

import sys

from rclpy.node import Node

from fes_graph.counting import PublishCounts
from fes_graph.diagnostics import DiagnosticsReporter
from fes_graph.inputs import INPUT_PARAMS, clocks, follow_sim_clock, input_policy, steady_ns
from fes_graph.main import run_node
from fes_graph.names import ESTIMATOR_NODE
from fes_graph.params import (ConfigError, RT_PRIORITY, Param, dataclass_from_params, declare_params, one_line,
                              params_from_dataclass)
from fes_graph.trust import TRUST_PARAMS, InputTrust
from fes_imu_estimator.core import EstimatorCore
from fes_imu_estimator.estimator import FilterParams, SegmentAngleEstimator
from fes_msgs_py import auth, convert, signed
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for
from fes_plant_node.imu import ImuParams
from fes_plant_node.patient_param import PATIENT_PARAM, patient_from_param

_MOUNTS = ("shank_mount_fraction", "thigh_mount_fraction", "trunk_mount_fraction")
PARAMETERS: tuple[Param, ...] = (
    PATIENT_PARAM,
    *(p for p in params_from_dataclass(ImuParams) if p.name in _MOUNTS),
    *params_from_dataclass(FilterParams),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s, steady clock]", 0.01, 60.0),
    RT_PRIORITY,
    *INPUT_PARAMS,
    Param("auth_key_file", "", "per-run key (fes_msgs_py.auth, 64 hex, mode 0600): joint_states and shoulder_state "
          "are signed with it, imu/* must be (input_trust signed); fes-launch makes one; required"),
    *TRUST_PARAMS,
)


class ImuEstimatorNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__(ESTIMATOR_NODE, **kwargs)
        self.publish_counts = PublishCounts()
        self.params = declare_params(self, PARAMETERS)
        seg = patient_from_param(self.params).params.segments
        chain = (seg.length_m[0], seg.length_m[1], seg.shoulder_m)
        mount = tuple(self.params[m] * length for m, length in zip(_MOUNTS, chain))
        estimator = SegmentAngleEstimator(chain, mount, seg.gravity_m_s2,  # type: ignore[arg-type]
                                          dataclass_from_params(FilterParams, self.params))
        policy = input_policy(self, self.params)
        self.core = EstimatorCore(estimator, policy, steady_ns())
        try:
            key = auth.load_key(str(self.params["auth_key_file"]))
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._signers = {topic: auth.Signer(key, topic) for topic in (T.JOINT_STATES, T.SHOULDER_STATE)}
        self.trust = InputTrust(self, self.params, tuple(T.IMU_TOPICS.values()), key, policy.sim_time,
                                lambda: self.get_clock().now().nanoseconds)
        self._pubs = {topic: self.publish_counts.counted(self, self.create_publisher(T.msg_type(topic), topic,
                                                                                     qos_for(topic)))
                      for topic in (T.JOINT_STATES, T.SHOULDER_STATE)}
        self._subs = [self.create_subscription(convert.Imu, topic, self._callback(segment), qos_for(topic))
                      for segment, topic in T.IMU_TOPICS.items()]
        self._clock_sub = follow_sim_clock(self, self._on_clock)
        self.diagnostics = DiagnosticsReporter(self, "imu estimator", self._status,
                                               self.params["diagnostics_period_s"])
        self.get_logger().info(f"ready: k_p {estimator.params.k_p_per_s:g} /s, k_i {estimator.params.k_i_per_s2:g} "
                               f"/s^2, acceleration compensated: {estimator.params.compensate_acceleration}")

    def _callback(self, segment: str):
        def on_imu(msg) -> None:
            item = self.trust.checked(T.IMU_TOPICS[segment],
                                      convert.with_tag_times(lambda m: convert.imu_from_msg(m, segment)), msg)
            self._send(self.core.on_imu_input(segment, item, *clocks(self)))
        return on_imu

    def _on_clock(self, clock_ns: int, steady: int) -> None:
        for answer in self.core.on_clock(clock_ns, steady):
            self._send(answer)

    def _send(self, answer) -> None:
        if answer is not None and self.trust.intrusion is None:       # after an intrusion: no estimate, ever
            est, stamp, start = answer          # the run's start the plant announced, passed on
            now = self.get_clock().now().nanoseconds
            for topic, msg in ((T.JOINT_STATES, convert.joint_state_msg(est.joint_angle_rad, est.joint_rate_rad_s, stamp)),
                               (T.SHOULDER_STATE, convert.shoulder_state_msg(est.shoulder, stamp))):
                self._pubs[topic].publish(signed.sign(self._signers[topic], msg, now, start))

    def _status(self) -> tuple[int, str, dict]:
        return self.trust.with_status(self.core.status(steady_ns()))

    def final_state(self) -> dict:
        """The exit record's final state: the diagnostics values."""
        return self._status()[2]


def main(argv: list[str] | None = None) -> int:
    return run_node("fes-imu-estimator", ImuEstimatorNode, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
