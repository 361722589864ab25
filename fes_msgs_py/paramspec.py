"""Node parameters without ROS: their specification, the check of a value, and the reading of a
ROS 2 parameter file (rclpy's YAML) into sections.

:class:`Param` is one parameter (its default's type is the parameter's type); :func:`check_param`
converts and checks a value (:class:`ConfigError`, one line, otherwise);
:func:`params_from_dataclass` makes them from a dataclass's ``described`` fields
(``fes_msgs_py.fieldspec``); :func:`read_sections` reads a ``--params-file``.  The node kit
(``fes_graph.params``) declares them on rclpy nodes; ``fes-launch`` checks a params file with them
before anything starts, ``fes-sim --params-file`` reads the controller's section with them.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import difflib
import math
from pathlib import Path
from typing import Any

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


def check_param(p: Param, value: Any) -> Any:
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


WILDCARDS = ("/**", "/*")


def _flatten(values: dict[str, object], prefix: str = "") -> dict[str, object]:
    """{'a': {'b': 1}} -> {'a.b': 1} (rcl's reading of nested parameter maps)."""
    out: dict[str, object] = {}
    for k, v in values.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, f"{name}."))
        else:
            out[name] = v
    return out


def read_sections(path: str | Path) -> dict[str, dict[str, object]]:
    """section name as written -> {dotted parameter name: value}; ConfigError when the file is
    not a parameter file (unreadable YAML, a section without ``ros__parameters``)."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not a text file: byte 0x{exc.object[exc.start]:02x} at offset {exc.start} is not "
                          f"UTF-8 (a parameter file is YAML text)") from None
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read: {one_line(exc)}") from None
    if not isinstance(doc, dict):
        raise ConfigError("not a parameter file: expected '<node name>:' or '/**:' sections")
    sections = {}
    for name, body in doc.items():
        if not isinstance(body, dict) or not isinstance(body.get("ros__parameters"), dict) or len(body) != 1:
            raise ConfigError(f"section {name!r}: expected exactly 'ros__parameters:' with a map of parameters")
        sections[str(name)] = _flatten(body["ros__parameters"])
    return sections
