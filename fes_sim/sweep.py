"""`fes-study sweep SPEC.yaml --out DIR`: patients x strategies x parameters x seeds on Dask.

The spec (an example: docs/examples/sweep.yaml) is checked strictly before anything runs: an
unknown key, a wrong type or an empty range is an error that names the key.

    patients: [paper, other]             # required: paper | other (fes_plant_node.patients)
    strategies: [chrelms, pdmr]          # required: registered strategies
    seeds: [0, 1]                        # optional, default [0]: seed of the inverse-model error
    parameters:                          # optional grid, every combination:
      force_scale: [0.40, 0.45]          #   a list of numbers,
      reference.lean_deg: {linspace: [30, 40, 3]}   # or {linspace: [start, stop, num]}
    montecarlo:                          # optional: `draws` points, each parameter ~ U(low, high)
      draws: 4
      seed: 1                            #   the draws' own seed (default 0)
      uniform: {error_level: [0.1, 0.3]}

Parameters: PARAMETERS, and `reference.<field>` for every field of ReferenceParams (plus
`reference.lean_deg`, in degrees).  Runs: patients x strategies x grid points x draws x seeds,
each id `<patient>_<strategy>_g<grid point>_d<draw>_s<seed>`.  Writes DIR/runs.jsonl (rows as
they finish) and DIR/table.csv (sorted by id).
"""
from __future__ import annotations

from dataclasses import fields
import itertools
import math
from pathlib import Path

import numpy as np

from arm_model_node.reference import ReferenceParams
from fes_controller_node.strategies import strategy_names
from fes_sim.cases import run_case
from fes_sim.engine import run_cases, table_csv

PATIENTS = ("paper", "other")
#: Case parameters of fes_sim.cases.run_case a spec may vary.
PARAMETERS = ("force_scale", "seated_shank_deg", "error_level")
TOP_KEYS = ("patients", "strategies", "seeds", "parameters", "montecarlo")
MONTECARLO_KEYS = ("draws", "seed", "uniform")


class SpecError(ValueError):
    """A bad sweep spec; the message names the key."""


def parameter_names() -> tuple[str, ...]:
    return PARAMETERS + tuple(f"reference.{f.name}" for f in fields(ReferenceParams)) + ("reference.lean_deg",)


def _mapping(value, key: str, allowed: tuple[str, ...] | None = None) -> dict:
    if not isinstance(value, dict):
        raise SpecError(f"{key}: expected a mapping, got {type(value).__name__}")
    if allowed is not None:
        for k in value:
            if k not in allowed:
                raise SpecError(f"{key}.{k}: unknown key; allowed: {', '.join(allowed)}")
    return value


def _list(value, key: str) -> list:
    if not isinstance(value, list):
        raise SpecError(f"{key}: expected a list, got {type(value).__name__}")
    if not value:
        raise SpecError(f"{key}: empty list")
    return value


def _number(value, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{key}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(f"{key}: must be finite, got {value!r}")
    return float(value)


def _integer(value, key: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(f"{key}: expected an integer, got {value!r}")
    if value < minimum:
        raise SpecError(f"{key}: must be >= {minimum}, got {value}")
    return value


def _choices(value, key: str, allowed: tuple[str, ...]) -> list[str]:
    out = _list(value, key)
    for i, v in enumerate(out):
        if v not in allowed:
            raise SpecError(f"{key}[{i}]: {v!r} is not one of {', '.join(allowed)}")
    if len(set(out)) != len(out):
        raise SpecError(f"{key}: repeated entries")
    return out


def _values(value, key: str) -> list[float]:
    """A parameter's range: a list of numbers or {linspace: [start, stop, num]}."""
    if isinstance(value, dict):
        _mapping(value, key, ("linspace",))
        if "linspace" not in value:
            raise SpecError(f"{key}: expected a list or {{linspace: [start, stop, num]}}")
        ls = _list(value["linspace"], f"{key}.linspace")
        if len(ls) != 3:
            raise SpecError(f"{key}.linspace: expected [start, stop, num], got {ls!r}")
        lo, hi = _number(ls[0], f"{key}.linspace[0]"), _number(ls[1], f"{key}.linspace[1]")
        return [float(v) for v in np.linspace(lo, hi, _integer(ls[2], f"{key}.linspace[2]", 1))]
    return [_number(v, f"{key}[{i}]") for i, v in enumerate(_list(value, key))]


def check_spec(spec) -> dict:
    """The spec normalised: patients, strategies, seeds, grid {name: values}, draws (a list of
    {name: value}, [{}] without montecarlo).  Raises SpecError naming the bad key."""
    spec = _mapping(spec, "spec", TOP_KEYS)
    for k in ("patients", "strategies"):
        if k not in spec:
            raise SpecError(f"{k}: required")
    names = parameter_names()
    out = {"patients": _choices(spec["patients"], "patients", PATIENTS),
           "strategies": _choices(spec["strategies"], "strategies", strategy_names()),
           "seeds": [_integer(s, f"seeds[{i}]", 0) for i, s in enumerate(_list(spec.get("seeds", [0]), "seeds"))]}
    if len(set(out["seeds"])) != len(out["seeds"]):
        raise SpecError("seeds: repeated entries")
    grid = _mapping(spec.get("parameters", {}), "parameters", names)
    out["grid"] = {k: _values(v, f"parameters.{k}") for k, v in grid.items()}
    out["draws"] = [{}]
    if "montecarlo" in spec:
        mc = _mapping(spec["montecarlo"], "montecarlo", MONTECARLO_KEYS)
        if "draws" not in mc or "uniform" not in mc:
            raise SpecError("montecarlo: needs draws and uniform")
        draws = _integer(mc["draws"], "montecarlo.draws", 1)
        uniform = _mapping(mc["uniform"], "montecarlo.uniform", names)
        if not uniform:
            raise SpecError("montecarlo.uniform: empty mapping")
        bounds: dict[str, tuple[float, float]] = {}
        for k, v in uniform.items():
            key = f"montecarlo.uniform.{k}"
            if k in out["grid"]:
                raise SpecError(f"{key}: also in parameters")
            pair = _list(v, key)
            if len(pair) != 2:
                raise SpecError(f"{key}: expected [low, high], got {pair!r}")
            lo, hi = _number(pair[0], f"{key}[0]"), _number(pair[1], f"{key}[1]")
            if not lo < hi:
                raise SpecError(f"{key}: low must be < high, got {pair!r}")
            bounds[k] = (lo, hi)
        rng = np.random.default_rng(_integer(mc.get("seed", 0), "montecarlo.seed", 0))
        out["draws"] = [{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in bounds.items()} for _ in range(draws)]
    varied = set(out["grid"]) | set(out["draws"][0])
    if {"reference.lean_deg", "reference.lean_angle_rad"} <= varied:
        raise SpecError("reference.lean_deg: the same lean as reference.lean_angle_rad; vary one of them")
    return out


def read_yaml(path: Path, error: type[ValueError], prefix: str):
    """The YAML document at `path`; `error` ("<prefix>: <reason>", one line) when it cannot be
    read or is not YAML (the sweep spec, fes-tune's --space)."""
    import yaml
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise error(f"{prefix}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{prefix}: not YAML: {' '.join(str(exc).split())}") from None


def load_spec(path: Path) -> dict:
    return check_spec(read_yaml(path, SpecError, str(path)))


def _apply(case: dict, name: str, value: float) -> None:
    if name.startswith("reference."):
        case.setdefault("reference", {})[name.removeprefix("reference.")] = value
    else:
        case[name] = value


def sweep_cases(spec: dict) -> list[dict]:
    """Every run of a checked spec (check_spec) as a fes_sim.cases.run_case case."""
    grid = [dict(zip(spec["grid"], values)) for values in itertools.product(*spec["grid"].values())]
    out = []
    for patient, strategy, (g, point), (d, draw), seed in itertools.product(
            spec["patients"], spec["strategies"], enumerate(grid), enumerate(spec["draws"]), spec["seeds"]):
        case = {"id": f"{patient}_{strategy}_g{g:04d}_d{d:04d}_s{seed}", "strategy": strategy,
                "individual": patient, "seed": seed}
        for name, value in {**point, **draw}.items():
            _apply(case, name, value)
        out.append(case)
    return out


def run_spec(todo: list[dict], out: Path, scheduler: str | None, workers: int | None) -> list[dict]:
    """Run the cases of a spec (sweep_cases), write DIR/runs.jsonl and DIR/table.csv; the results."""
    out.mkdir(parents=True, exist_ok=True)
    results = run_cases(run_case, todo, out / "runs.jsonl", scheduler, workers)
    (out / "table.csv").write_text(table_csv(results))
    return results
