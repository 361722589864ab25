"""Node parameters: typed, ranged specifications, declared on an rclpy node and checked.

:class:`Param` is one parameter (its default's type is the parameter's type); :func:`check_param`
converts and checks a value (:class:`ConfigError`, one line, otherwise); :func:`declare_params`
declares a tuple of them read-only with descriptor and range and refuses any parameter given to
the node (``--params-file`` section for its name or ``/**``, ``-p``) that it does not declare
(:func:`refuse_undeclared`).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import difflib
import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from fes_msgs_py.fieldspec import spec_of


class ConfigError(ValueError):
    """A parameter value a node cannot start with (one-line message)."""


def one_line(exc: BaseException | str) -> str:
    return " ".join(str(exc).split())


@dataclass(frozen=True)
class Param:
    """A node parameter: default (its type is the parameter's type), description, range."""

    name: str
    default: object
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    lo_open: bool = False       # range (lo, hi] instead of [lo, hi]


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


def unknown_param_message(node_name: str, key: str, declared: list[str]) -> str:
    """One line naming the node and the undeclared key, with the closest declared names."""
    by_lower = {n.lower(): n for n in declared}
    close = difflib.get_close_matches(key.lower(), list(by_lower), n=2, cutoff=0.75)
    hint = f" (did you mean {' or '.join(by_lower[c] for c in close)}?)" if close else ""
    return f"{node_name}: unknown parameter {key!r}{hint}"


def accepted(p: Param) -> str:
    """What p accepts: 'one of a, b', or its type with its range ('float in [0, 1]')."""
    if p.choices:
        return f"one of {', '.join(p.choices)}"
    kind = type(p.default).__name__
    return kind if p.lo is None else f"{kind} in {'(' if p.lo_open else '['}{p.lo:g}, {p.hi:g}]"


def check_param(p: Param, value) -> object:
    """The value converted to p's type and checked; ConfigError (one line) otherwise."""
    kind = type(p.default)
    bad = ConfigError(f"parameter {p.name}: expected {accepted(p)}, got {value!r} "
                      f"(default {p.default!r}; {p.description})")
    if kind is bool:
        if not isinstance(value, bool):
            raise bad
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        value = float(value)
        if not math.isfinite(value):
            raise bad
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
    elif kind is str:
        if not isinstance(value, str):
            raise bad
    if p.lo is not None and (value < p.lo or value > p.hi or (p.lo_open and value == p.lo)):
        raise bad
    if p.choices and value not in p.choices:
        raise bad
    return value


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


def params_from_dataclass(cls: type, prefix: str = "", owner: str = "") -> tuple[Param, ...]:
    """A Param for every field of cls made with ``fes_msgs_py.fieldspec.described`` (name
    ``<prefix><field>``, default, description, range and choices from the field)."""
    out = []
    for f in fields(cls):
        spec = spec_of(f)
        if spec is None:
            continue
        desc = spec["description"] + (f" ({owner or cls.__name__}.{f.name})")
        out.append(Param(prefix + f.name, f.default, desc, spec["lo"], spec["hi"], tuple(spec["choices"]),
                         spec["lo_open"]))
    return tuple(out)


def dataclass_from_params(cls: type, values: dict[str, object], prefix: str = "", **fixed: object):
    """cls built from the checked values of :func:`params_from_dataclass`'s parameters (plus
    ``fixed`` fields); ConfigError (one line) when the dataclass refuses them."""
    kw = {f.name: values[prefix + f.name] for f in fields(cls) if prefix + f.name in values}
    try:
        return cls(**kw, **fixed)
    except ValueError as exc:
        raise ConfigError(one_line(exc)) from None
