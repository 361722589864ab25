"""The search space of ``fes-tune STRATEGY``, read from the strategy registry.

Every field of the strategy's options dataclass made with ``fes_msgs_py.fieldspec.described`` is
a dimension, from its metadata alone (so a strategy of another package is tunable with no code
here):

* ``choices`` (e.g. CHRELMS's ``h``: H(z)'s family) -> categorical over the choices;
* a ``bool`` (e.g. PDMR's ``hold_when_standing``: the standing switch) -> categorical {false, true};
* an ``int`` / ``float`` with ``lo``/``hi`` -> uniform on [lo, hi] (lo excluded when ``lo_open``);
* ``tune=False`` (the compiled-or-Python switch), no metadata, or a number without a range ->
  fixed at its default (listed as fixed).

``--space FILE.yaml`` narrows it, a mapping of option field -> one of::

    h: [one, lowpass]                          # a categorical's subset (or numbers to choose from)
    h_lowpass_s: {low: 0.02, high: 1.0, log: true}   # a narrower numeric range (log: log-uniform)
    loop_gain: 1.0                             # fixed at this value

each checked against the field's own specification (type, range, choices); a key that is no
option field is refused, named (:class:`SpaceError`; ``fes-tune`` exits 2).
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
import math
from pathlib import Path
from typing import Any

from fes_msgs_py.fieldspec import spec_of
from fes_msgs_py.paramspec import ConfigError, Param, check_param, params_from_dataclass

RANGE_KEYS = ("low", "high", "log")


class SpaceError(ValueError):
    """A bad search space (its message names the key)."""


@dataclass(frozen=True)
class Dimension:
    """One tuned option: kind "float" | "int" (low, high [the field's unit], log) or
    "categorical" (choices)."""

    name: str
    kind: str
    description: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()

    def distribution(self) -> Any:
        from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution
        if self.kind == "categorical":
            return CategoricalDistribution(self.choices)
        if self.kind == "int":
            return IntDistribution(int(self.low), int(self.high), log=self.log)   # type: ignore[arg-type]
        return FloatDistribution(self.low, self.high, log=self.log)    # type: ignore[arg-type]

    def text(self) -> str:
        if self.kind == "categorical":
            return "{" + ", ".join(str(c) for c in self.choices) + "}"
        return f"[{self.low:g}, {self.high:g}]{' log' if self.log else ''}"


@dataclass(frozen=True)
class SearchSpace:
    """The strategy, its tuned dimensions and its fixed options (field -> value)."""

    strategy: str
    dimensions: tuple[Dimension, ...]
    fixed: dict[str, Any]
    defaults: dict[str, Any]

    def distributions(self) -> dict[str, Any]:
        return {d.name: d.distribution() for d in self.dimensions}

    def options(self, params: dict[str, Any]) -> dict[str, Any]:
        """make_strategy options of a trial's parameters (the fixed ones added)."""
        return {**self.fixed, **params}

    def default_params(self) -> dict[str, Any]:
        """The options' defaults as a trial's parameters (the study's first trial), each clipped into
        a narrowed range, or the first choice of a narrowed set, it lies outside of (the baseline is
        then the nearest configuration in the space; the held-out validation runs the defaults
        themselves)."""
        out = {}
        for d in self.dimensions:
            v = self.defaults[d.name]
            if d.kind == "categorical":
                out[d.name] = v if v in d.choices else d.choices[0]
            else:
                out[d.name] = min(max(v, d.low), d.high)  # type: ignore[type-var]
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-able description (kept in the study, compared on resume)."""
        return {"strategy": self.strategy, "tuned": {d.name: d.text() for d in self.dimensions},
                "fixed": {k: v for k, v in sorted(self.fixed.items())}}


def _options_class(strategy: str) -> type:
    from fes_controller_node.strategies import spec
    options = spec(strategy).options
    if options is None:
        raise SpaceError(f"strategy {strategy!r} has no options: nothing to tune")
    return options


def space_of(strategy: str) -> SearchSpace:
    """The full search space of a registered strategy (module docstring)."""
    cls = _options_class(strategy)
    dims, fixed, defaults = [], {}, {}
    for f in fields(cls):
        default = f.default if f.default is not MISSING else None
        defaults[f.name] = default
        spec = spec_of(f)
        if spec is None or not spec.get("tune", True):
            fixed[f.name] = default
        elif spec["choices"]:
            dims.append(Dimension(f.name, "categorical", spec["description"], choices=tuple(spec["choices"])))
        elif isinstance(default, bool):
            dims.append(Dimension(f.name, "categorical", spec["description"], choices=(False, True)))
        elif isinstance(default, (int, float)) and spec["lo"] is not None:
            lo = float(spec["lo"])
            if spec["lo_open"]:
                lo = math.nextafter(lo, math.inf)
            kind = "int" if isinstance(default, int) else "float"
            dims.append(Dimension(f.name, kind, spec["description"], lo, float(spec["hi"])))
        else:
            fixed[f.name] = default
    return SearchSpace(strategy, tuple(dims), fixed, defaults)


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpaceError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _checked(param: Param, value: Any, key: str) -> Any:
    try:
        return check_param(param, value)
    except ConfigError as exc:
        raise SpaceError(f"{key}: {exc}") from None


def narrowed(space: SearchSpace, doc: Any, source: str = "--space") -> SearchSpace:
    """The space narrowed by a --space mapping (module docstring); SpaceError names the bad key."""
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise SpaceError(f"{source}: expected a mapping of option -> values, got {type(doc).__name__}")
    params = {p.name: p for p in params_from_dataclass(_options_class(space.strategy))}
    dims = {d.name: d for d in space.dimensions}
    fixed = dict(space.fixed)
    known = sorted(space.defaults)
    for name, value in doc.items():
        key = f"{source}: {name}"
        if name not in space.defaults:
            raise SpaceError(f"{key}: not an option of {space.strategy} (options: {', '.join(known)})")
        param = params.get(name)
        dim = dims.get(name)
        if isinstance(value, list):
            if not value:
                raise SpaceError(f"{key}: empty list")
            if param is None:
                raise SpaceError(f"{key}: has no specification to check values against; fix it to one value")
            values = tuple(_checked(param, v, f"{key}[{i}]") for i, v in enumerate(value))
            if len(set(values)) != len(values):
                raise SpaceError(f"{key}: repeated values")
            if len(values) == 1:
                fixed[name] = values[0]
                dims.pop(name, None)
            else:
                desc = dim.description if dim else param.description
                dims[name] = Dimension(name, "categorical", desc, choices=values)
                fixed.pop(name, None)
        elif isinstance(value, dict):
            bad = sorted(set(value) - set(RANGE_KEYS))
            if bad:
                raise SpaceError(f"{key}.{bad[0]}: unknown key; allowed: {', '.join(RANGE_KEYS)}")
            if dim is None or dim.kind == "categorical":
                raise SpaceError(f"{key}: a range needs a numeric option with a range "
                                 f"({'categorical' if dim else 'not tunable'})")
            if "low" not in value or "high" not in value:
                raise SpaceError(f"{key}: a range needs low and high")
            low, high = _number(value["low"], f"{key}.low"), _number(value["high"], f"{key}.high")
            log = value.get("log", False)
            if not isinstance(log, bool):
                raise SpaceError(f"{key}.log: expected true or false, got {log!r}")
            assert dim.low is not None and dim.high is not None
            if not dim.low <= low < high <= dim.high:
                raise SpaceError(f"{key}: [{low:g}, {high:g}] must be a non-empty range inside the option's own "
                                 f"[{dim.low:g}, {dim.high:g}]")
            if log and low <= 0:
                raise SpaceError(f"{key}: log needs low > 0, got {low:g}")
            if dim.kind == "int" and (low != int(low) or high != int(high)):
                raise SpaceError(f"{key}: an integer option needs integer bounds")
            dims[name] = Dimension(name, dim.kind, dim.description, low, high, log)
        else:
            fixed[name] = _checked(param, value, key) if param is not None else value
            dims.pop(name, None)
    order = [d.name for d in space.dimensions] + [n for n in dims if n not in {d.name for d in space.dimensions}]
    return SearchSpace(space.strategy, tuple(dims[n] for n in order if n in dims), fixed, space.defaults)


def load_space(strategy: str, path: Path | None) -> SearchSpace:
    """space_of(strategy), narrowed by the YAML file at `path` (None: the full space)."""
    space = space_of(strategy)
    if path is None:
        return space
    from fes_sim.sweep import read_yaml
    return narrowed(space, read_yaml(path, SpaceError, f"--space {path}"), f"--space {path}")
