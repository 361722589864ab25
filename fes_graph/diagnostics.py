"""``/diagnostics`` of one graph node: periodically (steady clock) and on demand."""
from __future__ import annotations

from typing import Callable

from rclpy.clock import Clock, ClockType

from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for


class DiagnosticsReporter:
    """Publishes ``/diagnostics`` for one node: periodically (steady clock) and on demand.

    node: a graph node (with its ``publish_counts``); status: callable returning (level,
    message, values); the status name is
    ``"<node name>: <what>"`` so fes-launch can tell the nodes apart; stamp_ns: the stamp's clock
    [ns] (default the node's clock: sim time where the node uses it; the plant, which is the
    clock in lockstep, gives its own plant time).
    """

    def __init__(self, node, what: str, status: Callable[[], tuple[int, str, dict]],
                 period_s: float = 1.0, hardware_id: str = "sim",
                 stamp_ns: Callable[[], int] | None = None) -> None:
        self._node = node
        self._stamp_ns = stamp_ns or (lambda: node.get_clock().now().nanoseconds)   # the node's clock
        self._name = f"{node.get_name()}: {what}"
        self._status = status
        self._hardware_id = hardware_id
        self._convert = convert
        self._pub = node.publish_counts.counted(node, node.create_publisher(convert.DiagnosticArray, T.DIAGNOSTICS,
                                                        qos_for(T.DIAGNOSTICS)))
        self._timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        level, message, values = self._status()
        values = {**values, **self._node.publish_counts.subscriber_report(self._node)}
        c = self._convert
        status = c.diagnostic_status(self._name, level, message, values, self._hardware_id)
        stamp = max(0, self._stamp_ns())
        self._pub.publish(c.diagnostic_array(stamp, [status]))


def fmt_ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"
