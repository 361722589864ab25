"""``fes-sim``: one in-process closed-loop run (no ROS): summary, metrics JSON, figure.

    fes-sim --strategy pdmr --duration 5 --rate-hz 100 --json out.json --plot out.png

Runs ``fes_sim.runner.run`` (plant + arm model + strategy + stimulator safety gate, the node
graph's tick order), prints the human summary (``fes_sim.metrics.summary_text``), and writes
``--json`` ``{"metrics": compute_metrics(...), "config": {...}}`` and ``--plot`` (the
``fes_sim.plots.plot_run`` figure).  Progress goes to stderr when a run takes longer than a
second of wall time (``--quiet`` silences it).
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from fes_sim.argtypes import nonnegative_float, nonnegative_int, positive_float

#: Exit status: bad input (arguments, CSV, output path) or an unavailable strategy.
EXIT_USAGE = 2
#: Exit status: the simulation itself failed (diverged, or a core check rejected a value).
EXIT_RUN_FAILED = 3

class UsageError(Exception):
    """Bad input; the message is the one line printed."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):   # one line, exit 2 (argparse prints usage + error)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from fes_controller_node.strategies import registry
    from fes_controller_node.strategy import STRUCTURES
    from fes_plant_node.patients import PATIENTS
    strategies = "; ".join(f"{n}: {s.help}" for n, s in registry().items())
    p = _Parser(
        prog="fes-sim", description=__doc__.split("\n\n")[0].replace("``", ""),
        epilog=("Exit status: 0 ok; 2 bad input (arguments, reference CSV, output path) or a "
                "strategy that is not available in this installation, with one 'error:' line "
                "on stderr; 3 the simulation failed (e.g. diverged)."))
    p.add_argument("--strategy", choices=tuple(registry()), default=None, metavar="NAME",
                   help=f"stimulation strategy (default: the --params-file's, else none). {strategies}")
    p.add_argument("--params-file", type=Path, metavar="FILE.yaml",
                   help="a fes-launch params file (e.g. fes-tune's best.yaml): the controller's strategy and "
                        "<strategy>_<option> parameters (section controller or /**), checked as the node checks "
                        "them; any other section or key is refused (exit 2), and a strategy differing from "
                        "--strategy too")
    p.add_argument("--duration", type=positive_float, default=5.0, metavar="S",
                   help="simulated time [s] (default 5); must be a whole number of ticks, at "
                        "least 2")
    p.add_argument("--rate-hz", type=positive_float, default=100.0, metavar="HZ",
                   help="control tick rate [Hz] (default 100); the tick 1000/HZ ms must be a "
                        "whole number of the plant's 1 ms steps (e.g. 50, 100, 200, 250, 500, 1000)")
    p.add_argument("--json", type=Path, metavar="FILE",
                   help='write {"metrics": ..., "config": ...} as JSON to FILE')
    p.add_argument("--plot", type=Path, metavar="FILE",
                   help="write the run's figure to FILE (type from the suffix: png, pdf, svg, ...)")
    p.add_argument("--reference-csv", type=Path, metavar="FILE",
                   help="reference shoulder trajectory for the arm model, CSV with header t_s, "
                        "shoulder_x_m, shoulder_y_m, trunk_inclination_rad (t_s strictly "
                        "increasing, all finite, >= 2 rows); default: the minimum-jerk reference "
                        "started at the plant's seated pose (MODEL.md)")
    p.add_argument("--force-scale", type=nonnegative_float, default=None, metavar="S_F",
                   help="muscle force scale s_F of the plant (default 0.45, the paraplegic "
                        "patient of Appendix II; 1.0 = able-bodied check); chrelms and pdmr's "
                        "inverse model is given the same plant parameters and tick rate")
    p.add_argument("--patient", default="paper", metavar="NAME|FILE",
                   help="the patient: " + "; ".join(f"{n}: {d}" for n, (d, _) in PATIENTS.items()).replace("%", "%%")
                        + "; or a patient file (.toml, every field optional, see fes_plant_node/patients.py); "
                        "the plant, the inverse model and the arm reference use it (default paper)")
    p.add_argument("--chrelms-structure", choices=STRUCTURES, default=None,
                   help="with --strategy chrelms: the reading of Fig. 6(a), 'deficit' (default: M_d = M_est + "
                        "H M_hat, M_est the moments of the controller's own last activations) or 'proportional' "
                        "(M_d = H M_hat, arms and legs share the load); refused with another strategy")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N",
                   help="integer recorded in the JSON configuration (default 0); the run is "
                        "deterministic (no component draws random numbers), so it does not "
                        "change the results")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def json_safe(obj):
    """obj with numpy scalars/arrays made plain and non-finite floats made None (strict JSON)."""
    import numpy as np
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("fes-standing-up", "numpy", "scipy", "numba"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _check_output(path: Path | None, what: str, suffixes: set[str] | None = None) -> None:
    if path is None:
        return
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{what} {path}: directory {parent} does not exist")
    if path.is_dir():
        raise UsageError(f"{what} {path} is a directory")
    if suffixes is not None and path.suffix.lower().lstrip(".") not in suffixes:
        raise UsageError(f"{what} {path}: unsupported file type {path.suffix or '(none)'!r}; "
                         f"use one of {', '.join(sorted(suffixes))}")


def _supported_plot_types() -> set[str]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    return set(FigureCanvasAgg(Figure()).get_supported_filetypes())


class _Progress:
    """Progress on stderr at most once per wall second, only once a run is past 1 s."""

    def __init__(self, rate_hz: float, enabled: bool) -> None:
        self.rate_hz, self.enabled = rate_hz, enabled
        self.start = time.perf_counter()
        self.next = self.start + 1.0
        self.printed = False

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now >= self.next or (self.printed and k == n):
            self.next = now + 1.0
            self.printed = True
            print(f"fes-sim: {k / self.rate_hz:.2f} of {n / self.rate_hz:.2f} s simulated "
                  f"({100 * k / n:.0f} %, {now - self.start:.1f} s wall)", file=sys.stderr, flush=True)


def _prepare(args):
    """Validate everything before the run; returns (config, plant_params, reference, strategy)."""
    from fes_plant_node.patients import resolve_patient
    from fes_sim.runner import RunConfig
    try:
        config = RunConfig(args.duration, args.rate_hz)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    exact = args.duration * args.rate_hz
    if abs(exact - round(exact)) > 1e-6 * max(1.0, exact):
        raise UsageError(f"--duration {args.duration:g} s is not a whole number of "
                         f"{1000.0 / args.rate_hz:g} ms ticks at {args.rate_hz:g} Hz")
    if config.ticks < 2:
        raise UsageError(f"--duration {args.duration:g} s gives {config.ticks} tick(s) at "
                         f"{args.rate_hz:g} Hz; need at least 2")
    _check_output(args.json, "--json")
    _check_output(args.plot, "--plot", _supported_plot_types())
    try:
        patient = resolve_patient(args.patient)
        params = patient.params if args.force_scale is None else patient.params.with_(force_scale=args.force_scale)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    reference = None
    if args.reference_csv is not None:
        from arm_model_node.reference import load_reference_csv
        try:
            reference = load_reference_csv(args.reference_csv)
        except OSError as exc:
            raise UsageError(f"--reference-csv {args.reference_csv}: {exc.strerror or exc}") from None
        except (ValueError, UnicodeDecodeError) as exc:
            raise UsageError(str(exc)) from None
    from fes_controller_node.strategies import make_strategy
    from fes_msgs_py.paramspec import ConfigError
    from fes_sim.params_file import read_controller_params, resolve_strategy
    try:
        file_params = read_controller_params(args.params_file) if args.params_file is not None else None
        args.strategy = resolve_strategy(args.strategy, file_params)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    # the inverse model knows the plant's parameters and the tick (its low-pass, Sec. II-D)
    options = file_params.options(args.strategy) if file_params is not None else {}
    if args.chrelms_structure is not None:
        if args.strategy != "chrelms":
            raise UsageError(f"--chrelms-structure needs --strategy chrelms, got --strategy {args.strategy}")
        if "structure" in options:
            raise UsageError("--chrelms-structure and the params file's chrelms_structure: give one of them")
        options["structure"] = args.chrelms_structure
    try:
        strategy = make_strategy(args.strategy, plant_params=params, rate_hz=config.rate_hz, **options)
    except ImportError as exc:
        raise UsageError(f"strategy {args.strategy!r} is not available in this installation "
                         f"({exc})") from None
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return config, params, reference, strategy


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config, params, reference, strategy = _prepare(args)
    except UsageError as exc:
        print(f"fes-sim: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE

    from fes_plant_node.patients import params_to_dict
    from fes_plant_node.plant import SimulationDiverged
    from fes_sim.metrics import RunArrays, compute_metrics, summary_text
    from fes_sim.runner import run
    try:
        trace = run(strategy, config, plant_params=params, reference=reference,
                    progress=_Progress(config.rate_hz, not args.quiet))
    except (SimulationDiverged, ValueError) as exc:
        print(f"fes-sim: error: the simulation failed: {' '.join(str(exc).split())}",
              file=sys.stderr)
        return EXIT_RUN_FAILED
    arrays = RunArrays.from_trace(trace, params)
    metrics = compute_metrics(arrays, args.strategy)
    print(summary_text(metrics))
    cfg = {
        "strategy": args.strategy, "chrelms_structure": getattr(strategy, "structure", None),
        "params_file": str(args.params_file.resolve()) if args.params_file is not None else None,
        "duration_s": config.duration_s, "rate_hz": config.rate_hz,
        "ticks": config.ticks, "force_scale": params.force_scale, "seed": args.seed,
        "reference": ({"kind": "csv", "path": str(args.reference_csv.resolve())}
                      if args.reference_csv is not None else
                      {"kind": "min_jerk_from_initial_pose"}),
        "patient": {"name": args.patient, "params": params_to_dict(params)},
        "wall_s": trace.wall_s, "versions": _versions(),
        "command": ["fes-sim"] + (list(sys.argv[1:]) if argv is None else list(argv)),
    }
    try:
        if args.json is not None:
            args.json.write_text(json.dumps(json_safe({"metrics": metrics, "config": cfg}),
                                            indent=2, allow_nan=False) + "\n")
        if args.plot is not None:
            from fes_sim.plots import plot_run
            plot_run(arrays, args.plot, title=f"fes-sim --strategy {args.strategy}: "
                     f"{config.duration_s:g} s at {config.rate_hz:g} Hz, "
                     f"force scale {params.force_scale:g}")
    except OSError as exc:
        print(f"fes-sim: error: cannot write output: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return 0


if __name__ == "__main__":
    sys.exit(main())
