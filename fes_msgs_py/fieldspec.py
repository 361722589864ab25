"""Parameter specifications written once, on the core dataclasses' fields (no ROS).

``described(default, "what [unit]", lo=..., hi=...)`` is a dataclass field whose metadata holds
the description, range and choices; the node kit derives node parameters from it
(``fes_graph.params.params_from_dataclass``) and :func:`range_problems` checks a value
against the same numbers, so each limit is written in one place.
"""
from __future__ import annotations

from dataclasses import Field, field, fields
import math
from typing import Any

SPEC = "fes_spec"


def described(default: Any, description: str, *, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False, choices: tuple[str, ...] = (), tune: bool = True) -> Any:
    """A dataclass field with its default and its specification (range [lo, hi], or (lo, hi]
    with lo_open; choices for strings); tune=False keeps it out of ``fes-tune``'s search space
    (an implementation choice such as the compiled tick, not a property of the controller)."""
    spec = {"description": description, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "tune": tune}
    return field(default=default, metadata={SPEC: spec})


def spec_of(f: Field[Any]) -> dict[str, Any] | None:
    """The specification of a field made by :func:`described` (None for other fields)."""
    return f.metadata.get(SPEC)


def range_problems(obj: object) -> list[str]:
    """Fields of a dataclass instance outside their specification (empty list = all fine)."""
    problems: list[str] = []
    for f in fields(obj):  # type: ignore[arg-type]
        spec = spec_of(f)
        if spec is None:
            continue
        v = getattr(obj, f.name)
        name = f"{type(obj).__name__}.{f.name}"
        if spec["choices"] and v not in spec["choices"]:
            problems.append(f"{name} must be one of {', '.join(spec['choices'])}, got {v!r}")
        if spec["lo"] is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            problems.append(f"{name} must be a finite number, got {v!r}")
        elif v < spec["lo"] or v > spec["hi"] or (spec["lo_open"] and v == spec["lo"]):
            problems.append(f"{name} must be in {'(' if spec['lo_open'] else '['}{spec['lo']:g}, "
                            f"{spec['hi']:g}], got {v!r}")
    return problems
