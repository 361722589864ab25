"""``fes-fake-sensors``: a fake sensor driver for the hardware recipe (docs/HARDWARE.md).

Publishes ``joint_states``, ``shoulder_state`` and ``handle_wrench`` the way a sensor driver
does: BEST_EFFORT (``fes_msgs_py.qos.SENSOR_DRIVER_QOS``, rclpy's ``qos_profile_sensor_data``),
stamped with ROS time (the wall clock when it samples; all three of one tick alike), at
``rate_hz`` on the steady clock (a late timer skips samples, as a sensor that kept sampling).
The patient (``fes_sim.fake_sensors``): an in-process run of ``trajectory_s`` seconds with
``trajectory_strategy``; seated until the node ``wait_for_node`` subscribes ``joint_states``
('' = at once), ``seated_s`` seconds more, then rising tick by tick, then standing until
stopped (SIGINT / SIGTERM).  With ``auth_key_file`` (the run's key) every message is signed
(``fes_msgs_py.signed``, sent = the stamp); without it the driver is unsigned, like a third-party
one (the controller then needs ``input_trust:=publishers``, ``docs/HARDWARE.md``).  Run alone::

    fes-fake-sensors --ros-args -p rate_hz:=100 -p trajectory_strategy:=pdmr -p seated_s:=1.0
"""
from __future__ import annotations

import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fes_controller_node.strategies import strategy_names
from fes_graph.counting import PublishCounts
from fes_graph.main import run_node
from fes_graph.params import ConfigError, Param, declare_params, one_line
from fes_msgs_py import auth, convert, signed
from fes_msgs_py import topics as T
from fes_msgs_py.qos import SENSOR_DRIVER_QOS
from fes_sim.fake_sensors import SampleSchedule, rising_trajectory

PARAMETERS: tuple[Param, ...] = (
    Param("rate_hz", 100.0, "sample rate [Hz] (the controller's rate_hz)", 1.0, 1000.0),
    Param("trajectory_strategy", "pdmr", "the strategy of the in-process run the patient follows",
          choices=strategy_names()),
    Param("trajectory_s", 3.0, "length of that run [s]: seated, rising, standing", 0.1, 60.0),
    Param("seated_s", 1.0, "seated this long [s] after wait_for_node subscribed, then the rise", 0.0, 600.0),
    Param("wait_for_node", "controller", "the rise waits for this node among the joint_states subscribers "
          "('' = start at once)"),
    Param("auth_key_file", "", "the run's key (fes_msgs_py.auth; fes-launch makes <run dir>/auth.key): every message "
          "is signed with it (fes_msgs_py.signed), as the controller's default input_trust signed wants; '' = "
          "unsigned, as a third-party driver that cannot sign (the controller then needs input_trust publishers)"),
)


class FakeSensorsNode(Node):
    """Thin shell: a steady timer publishing SampleSchedule's sample of each sensor tick."""

    def __init__(self, **kwargs) -> None:
        super().__init__("fake_sensors", **kwargs)
        self.publish_counts = PublishCounts()
        p = self.params = declare_params(self, PARAMETERS)
        try:
            samples = rising_trajectory(str(p["trajectory_strategy"]), float(p["trajectory_s"]), float(p["rate_hz"]))
            self.schedule = SampleSchedule(samples, float(p["rate_hz"]), float(p["seated_s"]))
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._pubs = {topic: self.publish_counts.counted(self, self.create_publisher(
            T.msg_type(topic), topic, SENSOR_DRIVER_QOS)) for topic in (T.JOINT_STATES, T.SHOULDER_STATE,
                                                                       T.HANDLE_WRENCH)}
        try:
            key = auth.load_key(str(p["auth_key_file"])) if p["auth_key_file"] else None
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._signers = {} if key is None else {topic: auth.Signer(key, topic) for topic in self._pubs}
        self._tick_ns = round(1e9 / float(p["rate_hz"]))
        self._start_ns = time.monotonic_ns()
        self._last_n = -1
        self.create_timer(1.0 / float(p["rate_hz"]), self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"ready: {len(samples)} samples of {p['trajectory_strategy']} at {p['rate_hz']:g} Hz, "
                               f"best-effort, wall-clock stamps")

    def _on_timer(self) -> None:
        n = (time.monotonic_ns() - self._start_ns) // self._tick_ns
        if n == self._last_n:
            return
        self._last_n = n
        if self.schedule.rise_tick is None and self._subscribed():
            self.schedule.rise(n)
            self.get_logger().info(f"{self.params['wait_for_node'] or 'start'}: rising in {self.params['seated_s']:g} s")
        s, stamp = self.schedule.sample(n), self.get_clock().now().nanoseconds
        for topic, msg in ((T.JOINT_STATES, convert.joint_state_msg(s.joint_angle_rad, s.joint_rate_rad_s, stamp)),
                           (T.SHOULDER_STATE, convert.shoulder_state_msg(s.shoulder, stamp)),
                           (T.HANDLE_WRENCH, convert.shoulder_load_msg(s.load, stamp))):
            signer = self._signers.get(topic)
            self._pubs[topic].publish(msg if signer is None else signed.sign(signer, msg, stamp))

    def _subscribed(self) -> bool:
        name = self.params["wait_for_node"]
        return not name or any(i.node_name == name for i in self.get_subscriptions_info_by_topic(
            self._pubs[T.JOINT_STATES].topic_name))


def main(argv: list[str] | None = None) -> int:
    return run_node("fes-fake-sensors", FakeSensorsNode, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
