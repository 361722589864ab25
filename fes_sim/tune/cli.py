"""``fes-tune STRATEGY``: tune a strategy's options on the emulated patient (Optuna, Dask).

    fes-tune pdmr --trials 200 --out out/tune-pdmr
    fes-tune chrelms --space docs/examples/tune_chrelms_h.yaml --compare h --out out/tune-chrelms

A study in Optuna's RDB storage (default ``sqlite:///OUT/study.db``; any SQLAlchemy URL), resumable:
``--trials N`` is the study's total and the same command continues the same study (a killed run
loses at most the trials in flight, which are evaluated again).  Each trial runs the strategy with
its options on a scenario set (``fes_sim/tune/scenarios.py``) in a Dask worker (a local cluster, one
worker per core, or ``--scheduler ADDR``).  The search space comes from the strategy's options
(``fes_sim/tune/space.py``); ``--space FILE.yaml`` narrows or fixes them.  Objectives and constraints:
``fes_sim/tune/objectives.py``.  At the end the chosen options are validated against the defaults on
held-out scenarios and written: ``OUT/best.yaml`` (``fes-launch --params-file``, ``fes-sim
--params-file``), ``OUT/tune.md``, figures.  The study can be watched with ``optuna-dashboard
sqlite:///OUT/study.db`` (docs/TUNE.md).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

from fes_sim.argtypes import positive_int

EXIT_USAGE = 2
EXIT_NO_FEASIBLE = 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):   # one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from fes_sim.tune.objectives import AGGREGATES, LIMITS
    from fes_sim.tune.optimize import MODES
    from fes_sim.tune.scenarios import HELD_OUT, TUNING
    p = _Parser(prog="fes-tune", description=__doc__.replace("``", ""),
                epilog="Exit status: 0 done (best.yaml written); 1 no feasible trial (tune.md says so, no best.yaml); "
                       "2 bad input (unknown strategy, --space key, a study made with other options), one line.",
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("strategy", metavar="STRATEGY", help="a registered strategy with options (chrelms, pdmr, or a "
                   "plug-in's)")
    p.add_argument("--trials", type=positive_int, default=200, metavar="N",
                   help="the study's total number of trials (default 200); a study that has them runs none")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default out/tune-STRATEGY): study.db, best.yaml, tune.md, tune.json, figures")
    p.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna RDB storage, an SQLAlchemy URL (default sqlite:///DIR/study.db)")
    p.add_argument("--study", default=None, metavar="NAME", help="study name in the storage (default STRATEGY)")
    p.add_argument("--space", type=Path, default=None, metavar="FILE.yaml",
                   help="narrow or fix options: {option: [choices] | {low, high, log} | value}")
    p.add_argument("--objective", choices=MODES, default="weighted",
                   help="weighted: one weighted sum J (TPE); pareto: four objectives (NSGA-II, Pareto front)")
    p.add_argument("--aggregate", choices=AGGREGATES, default="worst",
                   help="objectives over the scenarios: worst case (default: a configuration is as good as its "
                        "worst scenario, the cautious choice for a patient) or mean (constraints: always the worst)")
    p.add_argument("--scenarios", type=positive_int, default=len(TUNING), metavar="K",
                   help=f"the first K of the {len(TUNING)} tuning scenarios a trial is judged on (default all)")
    p.add_argument("--held-out", type=positive_int, default=len(HELD_OUT), metavar="K",
                   help=f"the first K of the {len(HELD_OUT)} held-out validation scenarios (default all)")
    p.add_argument("--max-cop-outside-s", type=float, default=LIMITS.cop_outside_s, metavar="S",
                   help=f"constraint: COP outside the foot after seat-off at most S s in every scenario "
                        f"(default {LIMITS.cop_outside_s:g})")
    p.add_argument("--max-com-behind-heel-m", type=float, default=LIMITS.com_behind_heel_m, metavar="M",
                   help=f"constraint: the COM at most M m behind the heel after seat-off in every scenario "
                        f"(default {LIMITS.com_behind_heel_m:g})")
    p.add_argument("--compare", default=None, metavar="OPTION",
                   help="also validate the best feasible trial of every value of this categorical option (e.g. h)")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="local Dask workers (default one per core)")
    p.add_argument("--scheduler", default=None, metavar="ADDR", help="an existing Dask scheduler (tcp://HOST:8786)")
    p.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _loadavg() -> str:
    path = Path("/proc/loadavg")
    return " ".join(path.read_text().split()[:3]) if path.exists() else "n/a"


def _fail(message: str) -> int:
    print(f"fes-tune: error: {' '.join(message.split())}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from fes_controller_node.strategies import strategy_names
    from fes_sim.tune.scenarios import HELD_OUT, TUNING
    from fes_sim.tune.space import SpaceError, load_space
    if args.strategy not in strategy_names():
        return _fail(f"unknown strategy {args.strategy!r}; choose one of {', '.join(strategy_names())}")
    if args.scenarios > len(TUNING) or args.held_out > len(HELD_OUT):
        return _fail(f"--scenarios is at most {len(TUNING)}, --held-out at most {len(HELD_OUT)}")
    if args.scheduler is not None and args.workers is not None:
        return _fail("--workers and --scheduler: give one (the scheduler's workers are its own)")
    from fes_msgs_py.fieldspec import range_problems
    from fes_sim.tune.objectives import Limits
    limits = Limits(args.max_cop_outside_s, args.max_com_behind_heel_m)
    if range_problems(limits):
        return _fail("; ".join(range_problems(limits)))
    try:
        space = load_space(args.strategy, args.space)
    except SpaceError as exc:
        return _fail(str(exc))
    if not space.dimensions:
        return _fail(f"nothing to tune: every option of {args.strategy} is fixed")
    if args.compare is not None and args.compare not in {d.name for d in space.dimensions if d.kind == "categorical"}:
        return _fail(f"--compare {args.compare}: not a tuned categorical option "
                     f"({', '.join(d.name for d in space.dimensions if d.kind == 'categorical') or 'none'})")
    out = args.out or Path("out") / f"tune-{args.strategy}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _fail(f"--out {out}: {exc.strerror or exc}")
    storage = args.storage or f"sqlite:///{out / 'study.db'}"
    scenarios, held_out = list(TUNING[:args.scenarios]), list(HELD_OUT[:args.held_out])
    from fes_sim.tune.optimize import TuneError, counted, open_study, optimize, progress_bar
    try:
        study = open_study(storage, args.study or args.strategy, space, args.objective, args.aggregate, scenarios,
                           limits, args.seed)
    except TuneError as exc:
        return _fail(str(exc))

    from fes_sim.engine import dask_client
    from fes_sim.tune import report
    before = counted(study)
    load_start = _loadavg()
    with dask_client(args.scheduler, args.workers) as client:
        workers = len(client.nthreads())
        print(f"fes-tune: study {study.study_name!r} in {storage}: {before} of {args.trials} trials done; "
              f"{len(scenarios)} scenarios a trial on {workers} Dask workers ({args.scheduler or 'local cluster'})",
              file=sys.stderr, flush=True)
        update, bar = progress_bar(args.trials, before, not args.quiet)
        start = time.perf_counter()
        try:
            ran = optimize(study, space, args.objective, args.aggregate, scenarios, limits, args.trials, client,
                           update)
        finally:
            bar.close()
        wall = time.perf_counter() - start
        load = _loadavg()
        chosen = report.chosen_trial(study)
        validation: dict[str, dict] = {}
        if chosen is not None:
            configs = {"defaults": {**space.defaults}, "tuned": chosen.user_attrs["options"]}
            if args.compare is not None:
                for value, t in report.best_per_value(study, args.compare).items():
                    configs[f"{args.compare} = {value} (trial {t.number})"] = t.user_attrs["options"]
            print(f"fes-tune: validating {len(configs)} configurations on {len(held_out)} held-out scenarios",
                  file=sys.stderr, flush=True)
            validation = report.validate(client, args.strategy, configs, held_out, limits)
    from optuna.trial import TrialState
    mine = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL))
            if "wall_s" in t.user_attrs][-ran:] if ran else []
    worker_s = sum(t.user_attrs["wall_s"] for t in mine) / len(mine) if mine else float("nan")
    cpu_s = sum(t.user_attrs.get("cpu_s", float("nan")) for t in mine) / len(mine) if mine else float("nan")
    timing = {"ran": ran, "wall_s": wall, "per_trial_s": wall / ran if ran else float("nan"), "workers": workers,
              "load": load, "load_start": load_start, "worker_s": worker_s, "cpu_s": cpu_s,
              "per_run_s": worker_s / len(scenarios), "per_run_cpu_s": cpu_s / len(scenarios)}
    written = report.figures(study, args.objective, out)
    (out / "tune.md").write_text(report.tune_md(study, storage, space, args.objective, args.aggregate, limits, chosen,
                                                validation, held_out, args.compare, written, timing))
    summary = {"study": study.study_name, "storage": storage, "trials": counted(study), "timing": timing,
               "chosen": None if chosen is None else {"number": chosen.number, "params": chosen.params,
                                                      "options": chosen.user_attrs["options"],
                                                      "weighted": chosen.user_attrs["weighted"]},
               "validation": {k: {kk: v[kk] for kk in ("weighted_mean", "weighted_worst", "feasible_scenarios", "mean",
                                                        "worst")} for k, v in validation.items()}}
    (out / "tune.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    print(f"fes-tune: {ran} trials in {wall:.1f} s ({timing['per_trial_s']:.2f} s each, load {load}); "
          f"wrote {out / 'tune.md'}", file=sys.stderr)
    if chosen is None:
        print("fes-tune: no feasible trial: no best.yaml", file=sys.stderr)
        return EXIT_NO_FEASIBLE
    header = [f"fes-tune {args.strategy}: trial {chosen.number} of study {study.study_name!r} ({storage}),",
              f"J {chosen.user_attrs['weighted']:.4f} on {len(scenarios)} tuning scenarios ({args.aggregate});",
              f"held-out J mean {validation['tuned']['weighted_mean']:.4f} (defaults "
              f"{validation['defaults']['weighted_mean']:.4f}).",
              "Use: fes-launch --params-file best.yaml ... / fes-sim --params-file best.yaml ..."]
    (out / "best.yaml").write_text(report.params_yaml(args.strategy, chosen.user_attrs["options"], header))
    print(f"fes-tune: chosen trial {chosen.number}: {json.dumps(chosen.params)} -> {out / 'best.yaml'}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
