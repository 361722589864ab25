"""The study of ``fes-tune``: Optuna's ask-and-tell on its RDB storage, each trial on a Dask worker.

* The study lives in Optuna's RDB storage (SQLite by default, any SQLAlchemy URL); it keeps what it
  was made with (strategy, objective, aggregate, search space, scenarios: :func:`study_config`) and
  refuses to continue under another (:class:`TuneError`).  Its first trial is the strategy's
  defaults (enqueued), so the tuned result is compared with them on the same scenarios.
* ``trials`` is the study's total: a run asks only for the trials missing.  The driver keeps one
  trial in flight per Dask worker thread; each finished trial is told at once (committed to the
  storage), so a killed run loses at most the trials in flight.  Those stay RUNNING in the storage:
  the next run marks them failed (``lost``) and enqueues their parameters again, so they are
  evaluated after all and not counted twice.
* A trial runs its configuration on every scenario of the set (``scenarios.cases``,
  ``fes_sim.study.run_case``) in its worker; it records per-scenario objectives and constraints,
  their aggregate as user attributes, and the worst constraints as the trial's constraints
  (``Trial.set_constraint``: a violated one makes the trial infeasible for the samplers).  A run that raises scores nan: the trial
  is told FAIL (counted as finished, with its error).
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable
import uuid

from dataclasses import asdict

from fes_sim.tune.objectives import CONSTRAINTS, OBJECTIVES, Limits, aggregate, feasible, scenario_values, weighted
from fes_sim.tune.scenarios import cases
from fes_sim.tune.space import SearchSpace

MODES = ("weighted", "pareto")


class TuneError(ValueError):
    """A study that cannot go on as asked (one line; ``fes-tune`` exits 2)."""


def evaluate(strategy: str, options: dict, scenarios: list[dict], how: str, limits: Limits) -> dict:
    """One configuration on a scenario set (runs in a Dask worker): per_scenario (id,
    objectives, constraints[, error]), the aggregate objectives and the worst constraints,
    the worker's wall seconds and its CPU seconds (the trial's cost, whatever else runs)."""
    from fes_sim.engine import attempt
    from fes_sim.study import run_case
    start, cpu = time.perf_counter(), time.process_time()
    per = []
    for case in cases(strategy, options, scenarios):
        per.append({"id": case["id"], **scenario_values(attempt(run_case, case), limits)})
    return {"per_scenario": per, **aggregate(per, how), "wall_s": time.perf_counter() - start,
            "cpu_s": time.process_time() - cpu}


def study_config(space: SearchSpace, mode: str, how: str, scenarios: list[dict], limits: Limits) -> dict:
    return {"space": space.describe(), "objective": mode, "aggregate": how,
            "scenarios": [s["id"] for s in scenarios], "limits": asdict(limits)}


def make_sampler(mode: str, seed: int) -> Any:
    import optuna
    if mode == "weighted":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    return optuna.samplers.NSGAIISampler(seed=seed, population_size=20)


def open_study(storage: str, name: str, space: SearchSpace, mode: str, how: str, scenarios: list[dict],
               limits: Limits, seed: int = 0) -> Any:
    """The study `name` in `storage`, made (with the defaults enqueued) or loaded; TuneError when it
    exists with another configuration or the storage cannot be opened."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = study_config(space, mode, how, scenarios, limits)
    directions = ["minimize"] if mode == "weighted" else ["minimize"] * len(OBJECTIVES)
    try:
        study = optuna.create_study(storage=storage, study_name=name, directions=directions,
                                    sampler=make_sampler(mode, seed), load_if_exists=True)
    except ValueError as exc:        # e.g. the same name with other directions
        raise TuneError(f"study {name!r} in {storage}: {' '.join(str(exc).split())}") from None
    except Exception as exc:         # sqlalchemy: a URL it cannot open
        raise TuneError(f"--storage {storage}: {type(exc).__name__}: {' '.join(str(exc).split())[:200]}") from None
    stored = study.user_attrs.get("config")
    if stored is None:
        study.set_user_attr("config", config)
        study.enqueue_trial(space.default_params(), user_attrs={"baseline": True})
    elif stored != config:
        diff = [k for k in config if stored.get(k) != config[k]]
        raise TuneError(f"study {name!r} in {storage} was made with another {', '.join(diff)} "
                        f"({stored[diff[0]]!r}); give another --study or the same options")
    return study


def counted(study: Any) -> int:
    """Trials that count toward --trials: complete, or failed with an error (not lost)."""
    from optuna.trial import TrialState
    return sum(1 for t in study.get_trials(deepcopy=False)
               if t.state == TrialState.COMPLETE or (t.state == TrialState.FAIL and "error" in t.user_attrs))


def requeue_lost(study: Any) -> int:
    """Trials left RUNNING by a killed run: told FAIL and their parameters enqueued again; how many."""
    from optuna.trial import TrialState
    lost = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for t in lost:
        study.tell(t.number, state=TrialState.FAIL)
        study.enqueue_trial(t.params, user_attrs={"requeued_from": t.number, **t.user_attrs})
    return len(lost)


def tell(study: Any, trial: Any, result: dict, mode: str, options: dict) -> None:
    """Record one evaluated trial: its constraints (Trial.set_constraint: the samplers and the Pareto
    front treat a trial with one > 0 as infeasible), user attributes, then its values."""
    from optuna.trial import TrialState
    obj = result["objectives"]
    for key in CONSTRAINTS:
        trial.set_constraint(key, result["constraints"][key])
    for key, value in (("objectives", obj), ("constraints", result["constraints"]),
                       ("per_scenario", result["per_scenario"]), ("options", options),
                       ("wall_s", result["wall_s"]), ("cpu_s", result.get("cpu_s", math.nan)),
                       ("feasible", feasible(result["constraints"]))):
        trial.set_user_attr(key, value)
    errors = [s["error"] for s in result["per_scenario"] if "error" in s]
    if errors or any(math.isnan(v) for v in obj.values()):
        trial.set_user_attr("error", errors[0] if errors else "nan objective")
        study.tell(trial, state=TrialState.FAIL)
        return
    j = weighted(obj)
    trial.set_user_attr("weighted", j)
    study.tell(trial, [j] if mode == "weighted" else [obj[k] for k in OBJECTIVES])


def optimize(study: Any, space: SearchSpace, mode: str, how: str, scenarios: list[dict], limits: Limits,
             trials: int, client: Any, progress: Callable[[int, dict | None], None] | None = None) -> int:
    """Run the study up to `trials` counted trials on the Dask client; the number run now."""
    from distributed import as_completed
    requeue_lost(study)
    slots = max(1, sum(client.nthreads().values()))
    distributions = space.distributions()
    pending: dict[Any, tuple[Any, dict]] = {}
    done_before = counted(study)
    stream = as_completed()
    tag = uuid.uuid4().hex[:8]

    def submit() -> None:
        trial = study.ask(distributions)
        options = space.options(trial.params)
        future = client.submit(evaluate, space.strategy, options, scenarios, how, limits,
                               key=f"tune-{tag}-{trial.number}", pure=False)
        pending[future] = (trial, options)
        stream.add(future)

    while done_before + len(pending) < trials and len(pending) < slots:
        submit()
    ran = 0
    for future in stream:
        trial, options = pending.pop(future)
        try:
            result = future.result()
        except Exception as exc:     # the worker died (KilledWorker) or was lost
            per = [{"id": "worker", "error": f"{type(exc).__name__}: {exc}",
                    **scenario_values({"error": str(exc)})}]
            result = {"per_scenario": per, **aggregate(per, how), "wall_s": math.nan}
        tell(study, trial, result, mode, options)
        ran += 1
        if progress is not None:
            progress(ran, result)
        if done_before + ran + len(pending) < trials:
            submit()
    return ran


def progress_bar(total: int, initial: int, enabled: bool) -> tuple[Callable[[int, dict | None], None], Any]:
    """A tqdm bar on stderr (trials, rate, ETA, the last trial's J and feasibility); (update, bar)."""
    from tqdm import tqdm
    bar = tqdm(total=total, initial=initial, desc="fes-tune", unit="trial", file=sys.stderr, disable=not enabled,
               dynamic_ncols=True, mininterval=1.0)
    best = [math.inf]

    def update(_: int, result: dict | None) -> None:
        if result is not None and feasible(result["constraints"]):
            j = weighted(result["objectives"])
            if j < best[0]:
                best[0] = j
        bar.update(1)
        bar.set_postfix_str(f"best feasible J {best[0]:.3f}" if math.isfinite(best[0]) else "no feasible trial yet")

    return update, bar
