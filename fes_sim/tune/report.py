"""What ``fes-tune`` writes: the chosen trial, its held-out validation, best.yaml, tune.md, figures.

* The chosen trial: among the feasible complete trials, the lowest weighted objective J
  (``objectives.weighted``; for ``--objective pareto`` the same J picks one of the Pareto front).
* Validation: the defaults and the chosen options (and, with ``--compare DIM``, the best feasible
  trial of every value of the categorical option DIM) run on the held-out scenarios
  (``scenarios.HELD_OUT``: seeds never used while tuning), on the same Dask client.
* ``best.yaml``: the chosen options as a ROS 2 params file, the controller's section
  (``strategy`` and ``<strategy>_<option>``), accepted by ``fes-launch --params-file`` and
  ``fes-sim --params-file``.
* ``tune.md``: the study, the search space, the best trials, the validation table (default vs
  tuned, mean and worst over the held-out set), the comparison, and the figures
  (``history.png``, ``pareto.png`` for --objective pareto, ``importances.png``).
"""
from __future__ import annotations

from datetime import datetime, timezone
import math
from pathlib import Path
from typing import Any
import warnings

from fes_sim.tune.objectives import OBJECTIVES, WEIGHTS, Limits, aggregate, feasible, weighted
from fes_sim.tune.scenarios import cases
from fes_sim.tune.space import SearchSpace

BEST_TABLE_ROWS = 10


def feasible_trials(study: Any) -> list[Any]:
    from optuna.trial import TrialState
    return [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.user_attrs.get("feasible")]


def chosen_trial(study: Any) -> Any | None:
    """The feasible complete trial of lowest J (None without one)."""
    trials = feasible_trials(study)
    return min(trials, key=lambda t: (t.user_attrs["weighted"], t.number)) if trials else None


def best_per_value(study: Any, name: str) -> dict[Any, Any]:
    """value of categorical option `name` -> its feasible trial of lowest J."""
    out: dict[Any, Any] = {}
    for t in sorted(feasible_trials(study), key=lambda t: (t.user_attrs["weighted"], t.number)):
        out.setdefault(t.params.get(name), t)
    return out


def validate(client: Any, strategy: str, configs: dict[str, dict], held_out: list[dict],
             limits: Limits) -> dict[str, dict]:
    """label -> {per_scenario, mean: aggregate, worst: aggregate, weighted_mean, weighted_worst,
    feasible_scenarios} of each configuration's options on the held-out scenarios."""
    from fes_sim.engine import attempt
    from fes_sim.study import run_case
    from fes_sim.tune.objectives import scenario_values
    todo = [(label, case) for label, options in configs.items() for case in cases(strategy, options, held_out)]
    futures = client.map(attempt, [run_case] * len(todo), [c for _, c in todo], pure=False)
    results = client.gather(futures)
    out: dict[str, dict] = {}
    for (label, case), res in zip(todo, results):
        out.setdefault(label, {"per_scenario": []})["per_scenario"].append(
            {"id": case["id"], **scenario_values(res, limits)})
    for v in out.values():
        per = v["per_scenario"]
        v["mean"], v["worst"] = aggregate(per, "mean"), aggregate(per, "worst")
        v["weighted_mean"] = weighted(v["mean"]["objectives"])
        v["weighted_worst"] = weighted(v["worst"]["objectives"])
        v["feasible_scenarios"] = sum(1 for s in per if feasible(s["constraints"]))
    return out


def params_yaml(strategy: str, options: dict, header: list[str]) -> str:
    """A ROS 2 params file giving the controller `strategy` and its options."""
    import yaml
    body = {"controller": {"ros__parameters": {"strategy": strategy,
                                               **{f"{strategy}_{k}": v for k, v in options.items()}}}}
    return "".join(f"# {line}\n" for line in header) + yaml.safe_dump(body, sort_keys=False)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def verdict(tuned: dict, defaults: dict) -> str:
    """How the tuned options compare with the defaults on the held-out set: J mean and the number
    of feasible scenarios both (a lower J bought with a violated constraint is not "as good")."""
    better_j = tuned["weighted_mean"] <= defaults["weighted_mean"] + 1e-12
    as_feasible = tuned["feasible_scenarios"] >= defaults["feasible_scenarios"]
    if better_j and as_feasible:
        return "at least as good as"
    if better_j:
        return "better in J mean but feasible on FEWER scenarios than"
    return "WORSE in J mean than" + ("" if as_feasible else ", and feasible on FEWER scenarios than,")


def figures(study: Any, mode: str, out: Path) -> list[str]:
    """history.png, pareto.png (pareto), importances.png; the names written (a figure Optuna
    cannot draw, e.g. importances with fewer than 2 complete trials, is left out and said so)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    warnings.filterwarnings("ignore", message="PedAnovaImportanceEvaluator computes")
    j = lambda t: t.user_attrs.get("weighted", math.nan)  # noqa: E731
    written = []
    plots = [("history.png", lambda: ovm.plot_optimization_history(study, target=j, target_name="J (weighted sum)")),
             ("importances.png", lambda: ovm.plot_param_importances(study, target=j, target_name="J"))]
    if mode == "pareto":
        plots.append(("pareto.png", lambda: ovm.plot_pareto_front(
            study, targets=lambda t: (t.values[0], t.values[3]), target_names=["arm impulse [N s]", "dose [ms]"])))
    for name, draw in plots:
        try:
            ax = draw()
        except (ValueError, RuntimeError) as exc:
            written.append(f"({name} not drawn: {' '.join(str(exc).split())})")
            continue
        ax.figure.set_size_inches(7, 4.5)
        ax.figure.tight_layout()
        ax.figure.savefig(out / name, dpi=110)
        plt.close(ax.figure)
        written.append(name)
    return written


def _timing_text(timing: dict) -> str:
    if not timing["ran"]:
        return "This run: no trial (the study had its total); the validation below is this run's."
    return (f"This run: {timing['ran']} trials in {timing['wall_s']:.1f} s wall ({timing['per_trial_s']:.2f} s per "
            f"trial, {timing['workers']} workers, load average {timing['load_start']} at the start, {timing['load']} "
            f"at the end); a trial's cost in its worker {timing['worker_s']:.2f} s wall, {timing['cpu_s']:.2f} s CPU "
            f"({timing['per_run_s']:.3f} s wall, {timing['per_run_cpu_s']:.3f} s CPU per run).")


def tune_md(study: Any, storage: str, space: SearchSpace, mode: str, how: str, limits: Limits, chosen: Any,
            validation: dict[str, dict], held_out: list[dict], compare: str | None, written: list[str],
            timing: dict) -> str:
    from optuna.trial import TrialState
    trials = study.get_trials(deepcopy=False)
    states = {s.name: sum(1 for t in trials if t.state == s) for s in TrialState}
    lines = [f"# fes-tune {space.strategy}: study `{study.study_name}`", "",
             f"Written {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC.  Storage `{storage}`; "
             f"objective `{mode}` ({'J = ' + WEIGHTS.text() if mode == 'weighted' else 'NSGA-II on ' + ', '.join(OBJECTIVES) + '; J picks one of the front'}), "
             f"aggregate over the scenarios: `{how}`; constraints the worst case (COP outside <= {limits.cop_outside_s:g} s, "
             f"COM behind the heel <= {limits.com_behind_heel_m:g} m, stood up, no gate rejection).", "",
             f"Trials: {', '.join(f'{k.lower()} {v}' for k, v in states.items() if v)}; feasible "
             f"{len(feasible_trials(study))}.  " + _timing_text(timing), "",
             "## Search space", "", "| option | tuned over | description |", "|---|---|---|"]
    lines += [f"| `{d.name}` | {d.text()} | {d.description} |" for d in space.dimensions]
    lines += [f"| `{k}` | fixed: {_fmt(v)} | |" for k, v in sorted(space.fixed.items())]
    lines += ["", f"## Best trials (feasible, lowest J first; at most {BEST_TABLE_ROWS})", ""]
    names = [d.name for d in space.dimensions]
    lines += ["| trial | J | " + " | ".join(OBJECTIVES) + " | " + " | ".join(names) + " |",
              "|" + "---|" * (2 + len(OBJECTIVES) + len(names))]
    ranked = sorted(feasible_trials(study), key=lambda t: (t.user_attrs["weighted"], t.number))[:BEST_TABLE_ROWS]
    for t in ranked:
        tag = " (defaults)" if t.user_attrs.get("baseline") else ""
        lines.append(f"| {t.number}{tag} | {t.user_attrs['weighted']:.4f} | "
                     + " | ".join(_fmt(t.user_attrs["objectives"][k]) for k in OBJECTIVES) + " | "
                     + " | ".join(_fmt(t.params.get(n)) for n in names) + " |")
    if chosen is None:
        lines += ["", "**No feasible trial**: nothing chosen, no best.yaml."]
        return "\n".join(lines) + "\n"
    lines += ["", f"Chosen: trial {chosen.number} (J {chosen.user_attrs['weighted']:.4f} on the tuning scenarios), "
              "written to `best.yaml`.", "",
              f"## Validation on the {len(held_out)} held-out scenarios (seeds never used while tuning)", "",
              "| configuration | J mean | J worst | feasible scenarios | "
              + " | ".join(f"{k} mean / worst" for k in OBJECTIVES) + " |",
              "|" + "---|" * (4 + len(OBJECTIVES))]
    for label, v in validation.items():
        lines.append(f"| {label} | {v['weighted_mean']:.4f} | {v['weighted_worst']:.4f} | "
                     f"{v['feasible_scenarios']}/{len(v['per_scenario'])} | "
                     + " | ".join(f"{_fmt(v['mean']['objectives'][k])} / {_fmt(v['worst']['objectives'][k])}"
                                  for k in OBJECTIVES) + " |")
    d, b = validation.get("defaults"), validation.get("tuned")
    if d and b:
        lines += ["", f"On the held-out scenarios the tuned options are {verdict(b, d)} the defaults: J mean "
                  f"{b['weighted_mean']:.4f} vs {d['weighted_mean']:.4f} ({100 * (b['weighted_mean'] / d['weighted_mean'] - 1):+.1f} %), "
                  f"worst {b['weighted_worst']:.4f} vs {d['weighted_worst']:.4f}; feasible scenarios "
                  f"{b['feasible_scenarios']} vs {d['feasible_scenarios']} of {len(b['per_scenario'])}."]
    if compare is not None:
        lines += ["", f"Rows `{compare} = ...`: the best feasible trial of each value of `{compare}`, validated the same way."]
    lines += ["", "## Per held-out scenario (J of one run; x: a constraint violated)", "",
              "| scenario | " + " | ".join(validation) + " |", "|" + "---|" * (1 + len(validation))]
    for i, s in enumerate(held_out):
        cells = []
        for v in validation.values():
            row = v["per_scenario"][i]
            cells.append(f"{weighted(row['objectives']):.4f}{'' if feasible(row['constraints']) else ' x'}")
        lines.append(f"| {s['id']} | " + " | ".join(cells) + " |")
    lines += ["", "## Figures", ""]
    lines += [f"![{w}]({w})" if w.endswith(".png") else w for w in written]
    return "\n".join(lines) + "\n"
