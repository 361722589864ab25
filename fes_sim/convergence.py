"""The integrator's convergence study (docs/INTEGRATOR.md): each candidate scheme and step against
the same scheme at 1/8 of the step, for every strategy and both individuals.

Criterion (issue 26, ARCHITECTURE.md): over the whole run, every joint angle within
ANGLE_TOL_DEG of the reference at every tick, and every study metric (fes_sim.metrics'
compute_metrics and the study's extra figures, the ones the claims read) within METRIC_RTOL of
the reference.  A metric's relative deviation is |value - reference| / max(|reference|, floor):
the floor (METRIC_FLOORS, by the metric's unit) keeps a metric that is zero in the reference
(no COP outside the foot, no re-flexion) from demanding exact zero; it is the metric's
resolution as reported, e.g. one tick (10 ms) for a time, so an event time must fall on the same
tick.  Booleans must be equal, a missing value (None) must be missing in both.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
import math

from fes_plant_node.integrator import SCHEMES, Integrator
from fes_sim.cases import run_case

#: Every joint angle within this of the reference at every tick [deg].
ANGLE_TOL_DEG = 0.05
#: Every metric within this relative deviation of the reference [-] (0.1 %).
METRIC_RTOL = 1e-3
#: The reference integrates at step / REFERENCE_DIVISOR.
REFERENCE_DIVISOR = 8
#: Metrics that are not the model's (wall clock, the run's own description).
NOT_COMPARED = ("realtime_factor", "duration_s", "strategy")
#: Floor of the denominator by the metric name's unit suffix (first match wins) [the metric's unit].
METRIC_FLOORS: tuple[tuple[str, float], ...] = (
    ("_deg_s2", 1.0), ("_deg", 1.0), ("_ns", 1.0), ("_n", 1.0), ("_us", 1.0), ("_m", 0.01),
    ("_s", 0.01), ("", 0.01))
#: Strategies and individuals of the study (study.case_plant's `individual`).
STRATEGIES = ("none", "open_loop", "chrelms", "pdmr")
INDIVIDUALS = ("paper", "other")
#: Candidates (scheme, step [s]): steps that divide the 10 ms tick and the 25 ms delay.
CANDIDATES: tuple[tuple[str, float], ...] = tuple(
    (scheme, step) for scheme in ("rk4", "rk3", "rk2") for step in (0.001, 0.00125, 0.0025, 0.005))


def _floor(key: str) -> float:
    """The floor of a dotted key: its leaf's unit, else its parent's (final_angles_deg.knee)."""
    for part in reversed(key.split(".")):
        for suffix, f in METRIC_FLOORS[:-1]:
            if part.endswith(suffix):
                return f
    return METRIC_FLOORS[-1][1]


def flat_metrics(result: dict) -> dict[str, object]:
    """run_case's metrics and extra figures as {dotted key: value} (nested dicts flattened)."""
    out: dict[str, object] = {}

    def walk(prefix: str, v) -> None:
        if isinstance(v, dict):
            for k, w in v.items():
                walk(f"{prefix}.{k}" if prefix else k, w)
        elif isinstance(v, (list, tuple)):
            for k, w in enumerate(v):
                walk(f"{prefix}.{k}", w)
        elif prefix.rsplit(".", 1)[-1] not in NOT_COMPARED:
            out[prefix] = v
    walk("", {**result["metrics"], **result["extra"]})
    return out


def metric_deviations(candidate: dict, reference: dict) -> dict[str, float]:
    """Per metric: relative deviation (module docstring); inf where booleans or None differ."""
    a, r = flat_metrics(candidate), flat_metrics(reference)
    dev: dict[str, float] = {}
    for key, ref in r.items():
        val = a.get(key)
        if ref is None or val is None or isinstance(ref, bool) or isinstance(ref, str):
            dev[key] = 0.0 if val == ref else math.inf
        elif isinstance(ref, float) and math.isnan(ref):
            dev[key] = 0.0 if isinstance(val, float) and math.isnan(val) else math.inf
        else:
            dev[key] = abs(float(val) - float(ref)) / max(abs(float(ref)), _floor(key))
    return dev


def angle_deviation_deg(candidate: dict, reference: dict) -> float:
    """The largest |joint angle - reference| over every tick and joint [deg]."""
    import numpy as np
    a = np.asarray(candidate["joint_angle_deg"])
    r = np.asarray(reference["joint_angle_deg"])
    return float(np.max(np.abs(a - r)))


def case_for(strategy: str, individual: str, integrator: Integrator, duration_s: float | None = None) -> dict:
    case = {"id": f"{strategy}_{individual}_{integrator.scheme}_{integrator.step_s * 1e3:g}ms",
            "strategy": strategy, "scheme": integrator.scheme, "step_s": integrator.step_s,
            "keep_angles": True}
    if individual != "paper":
        case["individual"] = individual
    if duration_s is not None:
        case["duration_s"] = duration_s
    return case


def compare(strategy: str, individual: str, integrator: Integrator, duration_s: float | None = None,
            runner: Callable[[dict], dict] = run_case) -> dict:
    """One candidate against its reference: angle deviation [deg], worst metric and whether it passes."""
    ref_integrator = Integrator(integrator.scheme, integrator.step_s / REFERENCE_DIVISOR)
    cand = runner(case_for(strategy, individual, integrator, duration_s))
    ref = runner(case_for(strategy, individual, ref_integrator, duration_s))
    dev = metric_deviations(cand, ref)
    worst = max(dev, key=lambda k: dev[k])
    angle = angle_deviation_deg(cand, ref)
    return {"strategy": strategy, "individual": individual, "scheme": integrator.scheme,
            "step_s": integrator.step_s, "angle_dev_deg": angle, "worst_metric": worst,
            "worst_metric_rel": dev[worst], "passes": angle <= ANGLE_TOL_DEG and dev[worst] <= METRIC_RTOL,
            "stood_up": cand["metrics"]["stood_up"]}


def rhs_per_simulated_s(scheme: str, step_s: float) -> float:
    """The candidate's cost: right-hand sides per simulated second."""
    return SCHEMES[scheme][1] / step_s


def study(candidates: Iterable[tuple[str, float]] = CANDIDATES, duration_s: float | None = None,
          progress: Callable[[str], None] | None = None) -> list[dict]:
    """compare() for every candidate, strategy and individual (rows in that order)."""
    rows = []
    for scheme, step in candidates:
        for individual in INDIVIDUALS:
            for strategy in STRATEGIES:
                try:
                    row = compare(strategy, individual, Integrator(scheme, step), duration_s)
                except Exception as exc:  # noqa: BLE001  (a diverged candidate is a row that fails)
                    row = {"strategy": strategy, "individual": individual, "scheme": scheme, "step_s": step,
                           "angle_dev_deg": math.inf, "worst_metric": f"run failed: {type(exc).__name__}: {exc}",
                           "worst_metric_rel": math.inf, "passes": False, "stood_up": None}
                rows.append(row)
                if progress is not None:
                    progress(f"{scheme} {step * 1e3:g} ms {individual} {strategy}: angle "
                             f"{row['angle_dev_deg']:.2g} deg, {row['worst_metric']} {row['worst_metric_rel']:.2g}"
                             f" -> {'pass' if row['passes'] else 'FAIL'}")
    return rows


def cheapest_passing(rows: list[dict]) -> tuple[str, float] | None:
    """The candidate with the fewest right-hand sides per simulated second that passes every row."""
    by: dict[tuple[str, float], bool] = {}
    for r in rows:
        key = (r["scheme"], r["step_s"])
        by[key] = by.get(key, True) and r["passes"]
    ok = [k for k, v in by.items() if v]
    return min(ok, key=lambda k: (rhs_per_simulated_s(*k), -k[1])) if ok else None


def markdown(rows: list[dict]) -> str:
    """The table of docs/INTEGRATOR.md: one line per candidate, its worst row over the 8 runs."""
    lines = ["| scheme | step [ms] | rhs per simulated s | max angle dev [deg] | worst metric (rel. dev.) "
             "| runs passing |", "|---|---|---|---|---|---|"]
    seen: dict[tuple[str, float], list[dict]] = {}
    for r in rows:
        seen.setdefault((r["scheme"], r["step_s"]), []).append(r)
    for (scheme, step), rs in seen.items():
        angle = max(r["angle_dev_deg"] for r in rs)
        w = max(rs, key=lambda r: r["worst_metric_rel"])
        where = f"{w['worst_metric']} ({w['worst_metric_rel']:.2g}; {w['strategy']}, {w['individual']})"
        lines.append(f"| {scheme} | {step * 1e3:g} | {rhs_per_simulated_s(scheme, step):.0f} | {angle:.3g} | "
                     f"{where} | {sum(r['passes'] for r in rs)}/{len(rs)} |")
    return "\n".join(lines)
