"""Node kit for input checks: the parameters, the policy from them, and the two clocks a core's
input callback is given (``fes_msgs_py.inputs``)."""
from __future__ import annotations

import time

from fes_graph.params import Param
from fes_msgs_py.inputs import InputPolicy

INPUT_PARAMS: tuple[Param, ...] = (
    Param("max_stamp_skew_s", 1.0, "reject an input whose stamp is further than this ahead of or behind "
          "the node clock [s]: sim time in lockstep; in realtime wall clock - the offset learned from the "
          "accepted stamps (must exceed the plant's republish_s)", 0.001, 3600.0),
    Param("sensor_timeout_s", 0.5, "no valid input for this long is an ERROR in /diagnostics "
          "[s, steady clock]", 0.01, 3600.0),
)


def input_policy(node, params: dict) -> InputPolicy:
    """The node's InputPolicy: its INPUT_PARAMS values and whether it runs on sim time."""
    return InputPolicy(max_stamp_skew_s=params["max_stamp_skew_s"], sensor_timeout_s=params["sensor_timeout_s"],
                       sim_time=bool(node.get_parameter("use_sim_time").value))


def clocks(node) -> tuple[int, int]:
    """(node clock [ns]: sim time or wall clock, steady clock [ns]) for a core's input call."""
    return node.get_clock().now().nanoseconds, time.monotonic_ns()


def steady_ns() -> int:
    """The steady clock [ns] the cores' sensor timeouts run on."""
    return time.monotonic_ns()
