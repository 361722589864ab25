"""Node kit for input checks: the parameters, the policy from them, and the two clocks a core's
input callback is given (``fes_msgs_py.inputs``)."""
from __future__ import annotations

import time
from typing import Any, Callable

from fes_graph.params import Param
from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for
from fes_msgs_py.inputs import InputPolicy

INPUT_PARAMS: tuple[Param, ...] = (
    Param("max_stamp_skew_s", 1.0, "reject an input whose stamp is further than this behind the node clock "
          "[s]: sim time in lockstep; in realtime wall clock - the offset learned from the accepted stamps "
          "(must exceed the plant's republish_s)", 0.001, 3600.0),
    Param("max_stamp_ahead_s", 0.05, "reject an input stamped further than this ahead of the newest stamp its "
          "sender can have sent [s]: the sim clock in lockstep (a stamp ahead by less is held until /clock "
          "reaches it); in realtime wall clock - the smallest offset accepted (fes_msgs_py.inputs.StampCheck; "
          "keep it below the driver's watchdog_s)", 0.001, 1.0),
    Param("sensor_timeout_s", 0.5, "no valid input for this long is an ERROR in /diagnostics "
          "[s, steady clock]", 0.01, 3600.0),
)


def input_policy(node, params: dict) -> InputPolicy:
    """The node's InputPolicy: its INPUT_PARAMS values and whether it runs on sim time."""
    return InputPolicy(max_stamp_skew_s=params["max_stamp_skew_s"], max_stamp_ahead_s=params["max_stamp_ahead_s"],
                       sensor_timeout_s=params["sensor_timeout_s"],
                       sim_time=bool(node.get_parameter("use_sim_time").value))


def follow_sim_clock(node, release: Callable[[int, int], None]) -> Any:
    """Lockstep (use_sim_time true): a ``/clock`` subscription calling release(clock [ns] of the
    message, steady clock [ns]), so a core admits the inputs it held ahead of the sim clock
    (``fes_msgs_py.inputs.InputGuard.release``); realtime: nothing (None).  The message's own
    time is used: rclpy's clock subscription may run after this one."""
    if not node.get_parameter("use_sim_time").value:
        return None
    return node.create_subscription(T.msg_type(T.CLOCK), T.CLOCK,
                                    lambda msg: release(convert.clock_from_msg(msg), steady_ns()), qos_for(T.CLOCK))


def clocks(node) -> tuple[int, int]:
    """(node clock [ns]: sim time or wall clock, steady clock [ns]) for a core's input call."""
    return node.get_clock().now().nanoseconds, time.monotonic_ns()


def steady_ns() -> int:
    """The steady clock [ns] the cores' sensor timeouts run on."""
    return time.monotonic_ns()
