"""Node parameters: typed, ranged specifications, declared on an rclpy node and checked.

:class:`Param` is one parameter (its default's type is the parameter's type); :func:`check_param`
converts and checks a value (:class:`ConfigError`, one line, otherwise); :func:`declare_params`
declares a tuple of them read-only with descriptor and range and refuses any parameter given to
the node (``--params-file`` section for its name or ``/**``, ``-p``) that it does not declare
(:func:`refuse_undeclared`).
"""
from __future__ import annotations

from dataclasses import fields

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from fes_msgs_py.paramspec import (ConfigError, Param, accepted, check_param, one_line, params_from_dataclass,
                                   unknown_param_message)


#: Parameters every rclpy node declares itself (rclpy.time_source, rclpy.type_description_service).
ROS_STANDARD_PARAMS: tuple[Param, ...] = (
    Param("use_sim_time", False, "rclpy: the node clock follows /clock"),
    Param("start_type_description_service", True, "rclpy: serve ~/get_type_description"),
)

#: Declared by every graph node (in its PARAMETERS); read by ``fes_graph.main.run_node``.
RT_PRIORITY = Param("rt_priority", 0, "SCHED_FIFO priority of every thread of the node once it is built, with its "
                    "memory locked and an RLIMIT_RTTIME guard; 0: the default scheduler (fes-launch --rt gives "
                    "each node its priority; docs/REALTIME.md)", 0, 99)


def param_help(prog: str, about: str, params: tuple[Param, ...]) -> str:
    """The ``--help`` text of a graph node: usage, the first paragraph of `about` (the node
    module's docstring), and every parameter with its type, range or choices and default."""
    lines = [f"usage: {prog} [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]", ""]
    lines += [about.strip().split("\n\n")[0], "", "parameters (read-only; unknown names are refused):"]
    for p in params + ROS_STANDARD_PARAMS:
        lines += [f"  {p.name} ({accepted(p)}; default {p.default!r})", f"      {p.description}"]
    return "\n".join(lines)


def declare_params(node, params: tuple[Param, ...]) -> dict[str, object]:
    """Declare every parameter (read-only, with descriptor and range) and check its value.

    Declared with dynamic typing so that ``-p rate_hz:=100`` (an int) is accepted for a float
    parameter; the type, range and choices are checked by :func:`check_param`.
    """
    values: dict[str, object] = {}
    for p in params:
        desc = ParameterDescriptor(description=p.description, read_only=True, dynamic_typing=True)
        if p.choices:
            desc.additional_constraints = f"one of {', '.join(p.choices)}"
        if p.lo is not None and isinstance(p.default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(p.lo), to_value=float(p.hi), step=0.0)]
        elif p.lo is not None and isinstance(p.default, int) and not isinstance(p.default, bool):
            desc.integer_range = [IntegerRange(from_value=int(p.lo), to_value=int(p.hi), step=0)]
        try:
            value = node.declare_parameter(p.name, p.default, desc).value
        except ParameterException as exc:
            raise ConfigError(f"parameter {p.name}: {one_line(exc)}") from None
        values[p.name] = check_param(p, value)
    refuse_undeclared(node)
    return values


def refuse_undeclared(node: Node) -> None:
    """ConfigError (one line) when the node was given a parameter it does not declare.

    rclpy keeps every value given to the node (its ``--params-file`` section or ``/**``, and
    ``-p``) in ``node._parameter_overrides``, declared or not; a typo there would otherwise be
    ignored silently.  Call after every declaration.
    """
    unknown = sorted(k for k in node._parameter_overrides if not node.has_parameter(k))
    if unknown:
        declared = sorted(node._parameters)
        raise ConfigError(unknown_param_message(node.get_name(), unknown[0], declared)
                          + (f"; also {', '.join(map(repr, unknown[1:]))}" if unknown[1:] else ""))


def dataclass_from_params(cls: type, values: dict[str, object], prefix: str = "", **fixed: object):
    """cls built from the checked values of :func:`params_from_dataclass`'s parameters (plus
    ``fixed`` fields); ConfigError (one line) when the dataclass refuses them."""
    kw = {f.name: values[prefix + f.name] for f in fields(cls) if prefix + f.name in values}
    try:
        return cls(**kw, **fixed)
    except ValueError as exc:
        raise ConfigError(one_line(exc)) from None


#: The ROS-free parts (fes_msgs_py.paramspec) are re-exported: the nodes import them from here.
__all__ = ["ConfigError", "Param", "accepted", "check_param", "one_line", "params_from_dataclass",
           "unknown_param_message", "ROS_STANDARD_PARAMS", "RT_PRIORITY", "param_help", "declare_params",
           "refuse_undeclared", "dataclass_from_params"]
