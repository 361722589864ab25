"""Benchmarks: rates measured in one run, printed (never asserted in tests).

    fes-bench plant [--json] [--duration 5] [--rate-hz 100]
    fes-bench loop --strategy S [--duration 5] [--rate-hz 100] [--python] [--json]
    fes-bench study --runs N [--workers W | --scheduler tcp://HOST:8786]
    fes-bench graph --mode lockstep|realtime [--rate-hz 100] [--strategy pdmr] [--duration 5]
                    [--executor events|single_threaded] [--rt auto|off|required] [--load N]
                    [--compare-rt [--repeat K]] [--keep-awake off|dma-latency|idle-spinners]
    fes-bench ring [--processes 4] [--laps 2000] [--clock] [--executor events|single_threaded]
                   [--rt auto|off|required]
    fes-bench flood [--mode lockstep] [--rate-hz 50] [--duration 2] [--strategy pdmr] [--rt off|auto]
                    [--repeat K]
    fes-bench convergence [--duration S] [--json]
    fes-bench soak [--lockstep-s 3600] [--realtime-s 600] [--rate-hz 100] [--strategy pdmr]
                   [--sample-s 1] [--target-mb 20]

`plant`: the direct dynamic model alone under a constant stimulation pattern (no arm
support, inputs held over each control tick), with the default integrator ("new", the
convergence study's: docs/INTEGRATOR.md) and the first build's RK4 at 1 ms ("old"), 3 runs each
interleaved (old, new, old, ...), the best of each and their ratio, with the load average.  Per
integrator: simulated seconds per wall second, the mean tick [µs], what one right-hand side
costs at the run's final state, the five channels stimulated (`rhs_us`: the lowest of 5 means
of 4,000 in one compiled loop), the right-hand sides a tick takes (the steps' and one for the
output record), their time (`dynamics_us`), the share of the tick outside them
(`overhead_fraction`) and the real-time factor the right-hand sides alone allow.  Beside the wall
figures the same per CPU second of the benchmark's thread (`cpu_realtime_factor`, `tick_cpu_us`,
`rhs_cpu_us`, `dynamics_cpu_us`, `overhead_fraction_cpu`: time.thread_time, which a busy shared machine's preemption does not
inflate), and the same for the run's ticks in one compiled call (`hold`: Plant.hold, the
oracle-tested equivalent of the per-tick loop).

`loop`: one in-process closed loop (`fes_sim.runner.run`, as `fes-sim`) after a short warm-up
run of each column (compiled kernels loaded or compiled outside the timing), in three columns,
3 interleaved runs each, the best of each and the ratios: "new", the default (the whole run
compiled, fes_sim.loop_kernel, at the default integrator); "python", the Python loop that is its
oracle, at the same integrator; "old", the first build's Python loop at RK4 1 ms.  Reports
simulated seconds per wall second (of the loop; per CPU second of the thread: the whole run()
call) and, in the Python loops, the strategy's time per tick (mean, p50, p99 [µs]).  `--python`
runs CHRELMS and PDMR on their Python implementation (the oracle of the compiled tick): the
kernel does not cover it, so "new" is the Python loop too.

`convergence`: the integrator's convergence study (fes_sim/convergence.py, docs/INTEGRATOR.md):
every candidate scheme and step against the same scheme at 1/8 of the step, every strategy and
both individuals; prints the table and the cheapest candidate passing everywhere (exit 1 if
none does).

`study`: `fes-study robustness --runs N` (N runs per error level and strategy, 6 N runs) into a
temporary folder; prints one JSON line: runs per second, wall seconds (the whole command,
cluster start included), workers.

`graph`: one `fes-launch` run of the node graph; prints one JSON line: real-time factor,
deadline misses, state -> stimulation/applied latency percentiles [ms], graph-up time [s], how
each process was scheduled (`scheduling`: node -> "FIFO <priority>" or "OTHER", `--rt` as
fes-launch's), `load` and the 1-minute load average before and after (`loadavg`).  `--load N`
runs N busy loops (`sh -c 'while :; do :; done'`, normal priority, one process group, bounded by
`timeout`) for the length of the run: the stand-in for a busy laptop; the bench stops them.
`--compare-rt` runs the same case with `--rt off` and `--rt auto` back to back, alternating,
`--repeat K` times (default 5), and prints one JSON line with every run and, per pair, the
ratios auto / off of the real-time factor and off / auto of the p99 latency (`pairs`).

`ring`: the transport alone (`--rt` gives the members the priorities of the nodes they stand
for, `fes_launch.ring`), what a lockstep tick costs with no work in it: N processes
(`fes_graph.ring`, the graph's QoS and executor, an isolated ROS domain) forward one message
around a ring.  One lockstep tick of the graph is one lap of 4 processes (plant -> arm model ->
controller -> stimulator driver -> plant), so laps per second / rate_hz bounds the lockstep
real-time factor on this machine; `--clock` adds what the graph's sim time costs (every member
on `use_sim_time`, member 0 publishing `/clock` every lap, as the plant does).  Prints laps per
second, lap times [ms] (mean, p50, p99, p99.9, max), mean hop [µs] and member 0's CPU per lap
[µs] (all its threads).  A realtime PDMR tick's deadline path is a lap of 3 (plant ->
controller -> stimulator driver -> plant; the arm model answers beside it), without /clock.

`flood`: ``python -m fes_launch.flood compare`` (``--repeat`` times): a ``fes-launch`` run quiet,
then the same run beside a stranger process flooding ``stimulation/command``,
``stimulation/applied`` and ``handle_wrench`` as fast as it can, back to back on one leased
domain; one JSON line per pair: both wall seconds and ``flooded_over_quiet``, the flood's rate,
the flooded run's republished ticks, the driver's and the plant's ``/diagnostics`` per second and
the driver's watchdog trips, the load average before and after (docs/SAFETY.md, "Floods").

`soak`: memory over a long run (fes_sim/soak.py): a lockstep `fes-launch` run of
`--lockstep-s` simulated seconds, then a realtime one of `--realtime-s` wall seconds (0 leaves
a run out); each node's RSS when the graph is up and at its end, the growth per node.  Prints
one JSON line, then a table; exits 1 when a node grew by more than `--target-mb` (default 20)
or a run failed.  The defaults take 1.2-1.5 h of wall time here (lockstep ran at 0.66-1.0x real
time on this shared 2-core machine).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from fes_controller_node.strategies import strategy_names
from fes_sim.argtypes import nonnegative_float, positive_float, positive_int
from fes_sim.soak import TARGET_GROWTH_MB, soak, soak_table

#: The constant pattern of `fes-bench plant`: pulse width [µs] per channel (gluteal, quadriceps,
#: hamstrings, triceps surae, tibialis) at 30 Hz.
BENCH_PULSE_WIDTH_US = (250.0, 300.0, 150.0, 250.0, 150.0)
BENCH_FREQUENCY_HZ = 30.0


#: The scheme the first build decreed (RK4 at 1 ms): the "old" column of `plant` and `loop`.
OLD_SCHEME, OLD_STEP_S = "rk4", 0.001
#: Interleaved repeats of `plant` and `loop` (old, new, old, ...); each reports its best.
BENCH_REPEATS = 3


def _plant_once(duration_s: float, rate_hz: float, scheme: str, dt_s: float) -> dict:
    from fes_msgs_py.shoulder import ShoulderLoad
    from fes_plant_node.integrator import SCHEMES
    from fes_plant_node.plant import Plant

    tick_s = 1.0 / rate_hz
    warm = Plant(dt_s=dt_s, scheme=scheme)           # kernels loaded or compiled outside the timing
    warm.step(np.zeros(5), np.zeros(5), ShoulderLoad(), tick_s)
    warm.hold(np.zeros(5), np.zeros(5), ShoulderLoad(), tick_s, 1)
    plant = Plant(dt_s=dt_s, scheme=scheme)
    pw, fr = np.array(BENCH_PULSE_WIDTH_US), np.full(5, BENCH_FREQUENCY_HZ)
    n_ticks = round(duration_s * rate_hz)
    load = ShoulderLoad()
    start, cpu_start = time.perf_counter(), time.thread_time()
    for _ in range(n_ticks):
        plant.step(pw, fr, load, tick_s)
    wall, cpu = time.perf_counter() - start, time.thread_time() - cpu_start
    held = Plant(dt_s=dt_s, scheme=scheme)           # the same ticks in one compiled call
    h_start, h_cpu_start = time.perf_counter(), time.thread_time()
    held.hold(pw, fr, load, tick_s, n_ticks)
    h_wall, h_cpu = time.perf_counter() - h_start, time.thread_time() - h_cpu_start
    rhs_s = plant.rhs_seconds(4000, repeat=5)
    rhs_cpu_s = plant.rhs_seconds(4000, repeat=5, clock=time.thread_time)
    # per tick: the steps' right-hand sides and one more for the output record
    rhs_per_tick = SCHEMES[scheme][1] * round(tick_s / dt_s) + 1
    tick_us = wall / n_ticks * 1e6
    dynamics_us = rhs_per_tick * rhs_s * 1e6
    dynamics_cpu_us = rhs_per_tick * rhs_cpu_s * 1e6
    return {"scheme": scheme, "internal_step_s": dt_s, "simulated_s": plant.t_s, "wall_s": wall,
            "realtime_factor": plant.t_s / wall, "cpu_s": cpu, "cpu_realtime_factor": plant.t_s / cpu,
            "ticks": n_ticks, "tick_us": tick_us, "tick_cpu_us": cpu / n_ticks * 1e6, "rhs_us": rhs_s * 1e6,
            "rhs_per_tick": rhs_per_tick, "dynamics_us": dynamics_us,
            "overhead_fraction": max(0.0, 1.0 - dynamics_us / tick_us),
            "rhs_cpu_us": rhs_cpu_s * 1e6, "dynamics_cpu_us": dynamics_cpu_us,
            "overhead_fraction_cpu": max(0.0, 1.0 - dynamics_cpu_us / (cpu / n_ticks * 1e6)),
            "rhs_only_realtime_factor": tick_s / (rhs_per_tick * rhs_s),
            "hold": {"realtime_factor": held.t_s / h_wall, "cpu_realtime_factor": held.t_s / h_cpu,
                     "tick_us": h_wall / n_ticks * 1e6, "tick_cpu_us": h_cpu / n_ticks * 1e6,
                     "overhead_fraction_cpu": max(0.0, 1.0 - dynamics_cpu_us / (h_cpu / n_ticks * 1e6))}}


def _best(runs: list[dict]) -> dict:
    return max(runs, key=lambda r: r["realtime_factor"])


def bench_plant(duration_s: float, rate_hz: float) -> dict:
    """The default integrator and the old one (OLD_SCHEME at OLD_STEP_S), BENCH_REPEATS interleaved
    runs each, the best of each and their ratio (measured in this one call)."""
    from fes_plant_node.integrator import default_integrator
    from fes_plant_node.params import PlantParams

    new = default_integrator(1.0 / rate_hz, PlantParams().activation.t_delay_s)
    load_before = loadavg()
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    for _ in range(BENCH_REPEATS):
        runs["old"].append(_plant_once(duration_s, rate_hz, OLD_SCHEME, OLD_STEP_S))
        runs["new"].append(_plant_once(duration_s, rate_hz, new.scheme, new.step_s))
    old_best, new_best = _best(runs["old"]), _best(runs["new"])
    return {"benchmark": "plant", "tick_s": 1.0 / rate_hz, "repeats": BENCH_REPEATS, "new": new_best, "old": old_best,
            "speedup": new_best["realtime_factor"] / old_best["realtime_factor"],
            "loadavg": {"before": load_before, "after": loadavg()}}


def bench_convergence(duration_s: float | None, as_json: bool) -> int:
    """`fes-bench convergence`: the table and the choice; exit 1 when no candidate passes everywhere."""
    from fes_sim import convergence as cv

    start = time.perf_counter()
    rows = cv.study(duration_s=duration_s, progress=lambda m: print(f"fes-bench: {m}", file=sys.stderr, flush=True))
    if as_json:
        for r in rows:
            print(json.dumps(r))
    print(cv.markdown(rows))
    best = cv.cheapest_passing(rows)
    print(f"\ncheapest passing everywhere: {'none' if best is None else f'{best[0]} at {best[1] * 1e3:g} ms'}"
          f" ({time.perf_counter() - start:.0f} s wall, load average {loadavg():.2f})")
    return 0 if best is not None else 1


class _TimedStrategy:
    """A strategy whose command() calls are timed [ns] (same answers, same name and needs)."""

    def __init__(self, strategy) -> None:
        self.strategy = strategy
        self.name = strategy.name
        self.uses_handle_load = strategy.uses_handle_load
        self.tick_ns: list[int] = []

    def command(self, m):
        t0 = time.perf_counter_ns()
        stim = self.strategy.command(m)
        self.tick_ns.append(time.perf_counter_ns() - t0)
        return stim


def _loop_once(strategy: str, duration_s: float, rate_hz: float, options: dict, integrator, compiled: bool) -> dict:
    """One run() of the closed loop; the strategy's time per tick is measured in the Python loop
    only (the compiled run has no Python call per tick to time)."""
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run

    made = make_strategy(strategy, **options)
    timed = None if compiled else _TimedStrategy(made)
    cpu_start = time.thread_time()
    trace = run(timed or made, RunConfig(duration_s, rate_hz), integrator=integrator, compiled=compiled)
    cpu = time.thread_time() - cpu_start             # the whole run() call, its set-up included
    simulated = len(trace.outputs) / rate_hz
    used = _integrator_for(integrator, rate_hz)
    controller = None
    if timed is not None:
        tick_us = np.array(timed.tick_ns) * 1e-3
        controller = {"mean": float(tick_us.mean()), "p50": float(np.percentile(tick_us, 50)),
                      "p99": float(np.percentile(tick_us, 99))}
    return {"scheme": used.scheme, "internal_step_s": used.step_s, "loop": trace.loop,
            "simulated_s": simulated, "wall_s": trace.wall_s, "realtime_factor": simulated / trace.wall_s,
            "cpu_s": cpu, "cpu_realtime_factor": simulated / cpu, "ticks": len(trace.outputs),
            "controller_us": controller}


def _integrator_for(integrator, rate_hz: float):
    """`integrator`, or the runner's default for this tick when None."""
    from fes_plant_node.integrator import default_integrator
    from fes_plant_node.params import PlantParams
    return integrator or default_integrator(1.0 / rate_hz, PlantParams().activation.t_delay_s)


#: bench_loop's columns: (name, the old integrator or the default, the compiled run or the Python loop)
LOOP_COLUMNS = (("old", True, False), ("python", False, False), ("new", False, True))


def bench_loop(strategy: str, duration_s: float, rate_hz: float, python: bool = False,
               warmup_s: float = 0.1) -> dict:
    """Three columns, BENCH_REPEATS interleaved runs each (after a short warm-up run of each:
    kernels compiled or loaded outside the timing), the best of each and the ratios: "new" the
    default run (the compiled run, fes_sim.loop_kernel, at the default integrator), "python" the
    Python loop (its oracle) at the default integrator, "old" the first build's Python loop at
    RK4 1 ms.  With `python` the strategy's Python implementation: no column is compiled."""
    from fes_controller_node.strategies import make_strategy
    from fes_plant_node.integrator import Integrator
    from fes_sim.runner import RunConfig, run

    options = {"rate_hz": rate_hz, "compiled": False} if python and strategy in ("chrelms", "pdmr") else {}
    old = Integrator(OLD_SCHEME, OLD_STEP_S)
    for _, is_old, compiled in LOOP_COLUMNS:
        run(make_strategy(strategy, **options), RunConfig(warmup_s, rate_hz), integrator=old if is_old else None,
            compiled=compiled)
    load_before = loadavg()
    runs: dict[str, list[dict]] = {name: [] for name, _, _ in LOOP_COLUMNS}
    for _ in range(BENCH_REPEATS):
        for name, is_old, compiled in LOOP_COLUMNS:
            runs[name].append(_loop_once(strategy, duration_s, rate_hz, options, old if is_old else None, compiled))
    best = {name: _best(r) for name, r in runs.items()}
    return {"benchmark": "loop", "strategy": strategy, "controller": "python" if options else "compiled",
            "rate_hz": rate_hz, "repeats": BENCH_REPEATS, **best,
            "speedup": best["new"]["realtime_factor"] / best["old"]["realtime_factor"],
            "compiled_over_python": best["new"]["realtime_factor"] / best["python"]["realtime_factor"],
            "loadavg": {"before": load_before, "after": loadavg()}}


def bench_study(runs: int, workers: int | None, scheduler: str | None) -> dict:
    from fes_sim.engine import dask_client
    from fes_sim.study import run_robustness

    if scheduler is None:
        n_workers = workers or os.cpu_count() or 1
    else:
        with dask_client(scheduler, None) as client:
            n_workers = len(client.nthreads())
    with tempfile.TemporaryDirectory(prefix="fes-bench-study-") as tmp:
        start = time.perf_counter()
        result = run_robustness(Path(tmp), runs, scheduler, workers)
        wall = time.perf_counter() - start
    total = sum(r.get("runs", 0) + r["failed"] for r in result["summary"])
    return {"benchmark": "study", "study": "robustness", "runs_per_level_and_strategy": runs, "runs": total,
            "failed": len(result["failed"]), "wall_s": wall, "runs_per_s": total / wall, "workers": n_workers}


GRAPH_MODES = ("lockstep", "realtime")
RT_CHOICES = ("auto", "off", "required")
#: The busy loop of `--load` (one process each, normal priority).
LOAD_COMMAND = ("sh", "-c", "while :; do :; done")
#: A `--load` loop's longest life [s] beyond the run's duration (`timeout -s KILL`): gone even if
#: the bench itself is killed.
LOAD_MARGIN_S = 180.0


def loadavg() -> float:
    """The 1-minute load average (/proc/loadavg)."""
    with open("/proc/loadavg") as fh:
        return float(fh.read().split()[0])


class BusyLoad:
    """n busy loops at normal priority in one new process group while the ``with`` lasts; each is
    killed by ``timeout`` after ``life_s`` [s] at the latest."""

    def __init__(self, n: int, life_s: float) -> None:
        self.n, self.life_s = n, life_s
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> "BusyLoad":
        for _ in range(self.n):
            pgid = self.procs[0].pid if self.procs else 0
            self.procs.append(subprocess.Popen(["timeout", "--foreground", "-s", "KILL", f"{self.life_s:.0f}", *LOAD_COMMAND],
                                               process_group=pgid, stdin=subprocess.DEVNULL))
        return self

    def __exit__(self, *exc: object) -> None:
        if self.procs:
            try:
                os.killpg(self.procs[0].pid, 9)
            except ProcessLookupError:
                pass
            for p in self.procs:
                p.wait()


def _scheduling_brief(scheduling: dict[str, dict]) -> dict[str, str]:
    return {k: f"FIFO {r['priority']}" if r["policy"] == "SCHED_FIFO" else "OTHER" for k, r in scheduling.items()}


def bench_graph(mode: str, rate_hz: float, strategy: str, duration_s: float, executor: str | None,
                rt: str | None = None, load: int = 0, keep_awake: str = "off") -> dict:
    """One fes-launch run (executor, rt None: fes-launch's default; rt, keep_awake: its --rt,
    --keep-awake) beside `load` busy loops; RuntimeError with its last output lines if it failed."""
    with tempfile.TemporaryDirectory(prefix="fes-bench-graph-") as tmp:
        summary_path = os.path.join(tmp, "summary.json")
        argv = [sys.executable, "-m", "fes_launch.launch", "--mode", mode, "--rate-hz", repr(rate_hz),
                "--strategy", strategy, "--duration", repr(duration_s), "--summary-json", summary_path,
                "--keep-awake", keep_awake, *(["--rt", rt] if rt else []), *(["--executor", executor] if executor else [])]
        load_before = loadavg()
        with BusyLoad(load, duration_s * 20 + LOAD_MARGIN_S):
            start = time.perf_counter()
            proc = subprocess.run(argv, capture_output=True, text=True)
            launch_wall = time.perf_counter() - start
        load_after = loadavg()
        if proc.returncode != 0 or not os.path.exists(summary_path):
            tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-8:])
            raise RuntimeError(f"fes-launch exited with code {proc.returncode}:\n{tail}")
        with open(summary_path) as f:
            summary = json.load(f)
    g = summary["graph"]
    return {"benchmark": "graph", "mode": mode, "rate_hz": rate_hz, "strategy": strategy,
            "executor": summary["executor"], "rt": summary["rt"], "keep_awake": keep_awake, "scheduling": _scheduling_brief(g["scheduling"]),
            "load": load, "loadavg": {"before": load_before, "after": load_after},
            "simulated_s": g["t_s"], "wall_s": g["wall_s"], "realtime_factor": g["realtime_factor"],
            "ticks": g["ticks"], "deadline_misses": g["deadline_misses"],
            "deadline_miss_fraction": g["deadline_miss_fraction"],
            "latency_ms": {"p50": g["latency_p50_ms"], "p99": g["latency_p99_ms"], "max": g["latency_max_ms"]},
            "graph_up_s": summary["graph_up_s"], "launch_wall_s": launch_wall}


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b == 0 else a / b


def compare_rt(mode: str, rate_hz: float, strategy: str, duration_s: float, executor: str | None,
               load: int, repeat: int, keep_awake: str = "off", progress=None) -> dict:
    """`repeat` pairs of runs, ``--rt off`` then ``--rt auto`` (alternating, back to back); every
    run and per pair the ratios (real-time factor auto / off; p99 latency off / auto)."""
    runs, pairs = [], []
    for k in range(repeat):
        pair = {}
        for rt in ("off", "auto"):
            if progress is not None:
                progress(f"fes-bench: repeat {k + 1}/{repeat}, --rt {rt} (load average {loadavg():.2f})")
            pair[rt] = bench_graph(mode, rate_hz, strategy, duration_s, executor, rt, load,
                                   keep_awake if rt == "auto" else "off")
            runs.append(pair[rt])
        off, auto = pair["off"], pair["auto"]
        pairs.append({"realtime_factor_auto_over_off": _ratio(auto["realtime_factor"], off["realtime_factor"]),
                      "latency_p99_off_over_auto": _ratio(off["latency_ms"]["p99"], auto["latency_ms"]["p99"]),
                      "deadline_miss_fraction": {"off": off["deadline_miss_fraction"],
                                                 "auto": auto["deadline_miss_fraction"]},
                      "latency_p99_ms": {"off": off["latency_ms"]["p99"], "auto": auto["latency_ms"]["p99"]},
                      "realtime_factor": {"off": off["realtime_factor"], "auto": auto["realtime_factor"]}})
    return {"benchmark": "graph-compare-rt", "mode": mode, "rate_hz": rate_hz, "strategy": strategy,
            "duration_s": duration_s, "load": load, "repeat": repeat,
            "keep_awake_with_rt": keep_awake, "pairs": pairs, "runs": runs}


def _ring_processes(text: str) -> int:
    n = positive_int(text)
    if n < 2:
        raise argparse.ArgumentTypeError(f"a ring needs at least 2 processes, got {n}")
    return n


def bench_ring(processes: int, laps: int, executor: str | None, clock: bool = False, rt: str = "off") -> int:
    """`python -m fes_launch.ring` (executor None: $FES_EXECUTOR, else events; rt: its --rt), its
    JSON line or error on this process's stdout / stderr; returns its exit code."""
    argv = [sys.executable, "-m", "fes_launch.ring", "--processes", str(processes), "--laps", str(laps),
            "--rt", rt, *(["--executor", executor] if executor else []), *(["--clock"] if clock else [])]
    return subprocess.run(argv).returncode


def bench_flood(mode: str, rate_hz: float, strategy: str, duration_s: float, rt: str, repeat: int) -> int:
    """`python -m fes_launch.flood compare` `repeat` times (each: a quiet run, then a flooded one, back
    to back, on one leased domain); its JSON lines on stdout; the first non-zero exit code or 0."""
    argv = [sys.executable, "-m", "fes_launch.flood", "compare", "--mode", mode, "--rate-hz", repr(rate_hz),
            "--strategy", strategy, "--duration", repr(duration_s), "--rt", rt]
    for _ in range(repeat):
        code = subprocess.run(argv).returncode
        if code:
            return code
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fes-bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="which", required=True)
    p = sub.add_parser("plant", help="the plant model alone, constant stimulation")
    p.add_argument("--duration", type=positive_float, default=5.0, help="simulated seconds (default 5)")
    p.add_argument("--rate-hz", type=positive_float, default=100.0, help="control tick rate (default 100)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a sentence")
    q = sub.add_parser("loop", help="one in-process closed loop (plant, arm model, strategy, safety gate)")
    q.add_argument("--strategy", choices=strategy_names(), required=True)
    q.add_argument("--duration", type=positive_float, default=5.0, help="simulated seconds (default 5)")
    q.add_argument("--rate-hz", type=positive_float, default=100.0, help="control tick rate (default 100)")
    q.add_argument("--python", action="store_true", help="chrelms, pdmr: the Python controller (oracle)")
    q.add_argument("--json", action="store_true", help="print one JSON line instead of a sentence")
    s = sub.add_parser("study", help="fes-study robustness --runs N on Dask: runs per second")
    s.add_argument("--runs", type=positive_int, required=True, help="runs per error level and strategy")
    s.add_argument("--workers", type=positive_int, default=None, help="local cluster's workers (default: one per core)")
    s.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None, help="an existing Dask scheduler instead")
    g = sub.add_parser("graph", help="the node graph as separate processes (one fes-launch run)")
    g.add_argument("--mode", choices=GRAPH_MODES, required=True)
    g.add_argument("--rate-hz", type=positive_float, default=100.0, help="control tick rate (default 100)")
    g.add_argument("--strategy", choices=strategy_names(), default="pdmr", help="(default pdmr)")
    g.add_argument("--duration", type=positive_float, default=5.0, help="simulated seconds (default 5)")
    g.add_argument("--executor", metavar="{events,single_threaded}",
                   help="the nodes' rclpy executor, passed to fes-launch --executor (default: fes-launch's)")
    g.add_argument("--rt", choices=RT_CHOICES, default=None,
                   help="fes-launch --rt: real-time scheduling of the graph (default as fes-launch: $FES_RT, "
                        "else auto)")
    g.add_argument("--load", type=int, default=0, metavar="N",
                   help="N busy-loop processes at normal priority for the length of each run (default 0)")
    g.add_argument("--keep-awake", choices=("off", "dma-latency", "idle-spinners"), default="off",
                   help="fes-launch --keep-awake (with --compare-rt: of the --rt auto runs only)")
    g.add_argument("--compare-rt", action="store_true",
                   help="the same case with --rt off and --rt auto back to back, alternating, --repeat times")
    g.add_argument("--repeat", type=positive_int, default=None, metavar="K",
                   help="pairs of runs of --compare-rt (default 5)")
    r = sub.add_parser("ring", help="the transport alone: N processes forwarding one message in a ring")
    r.add_argument("--processes", type=_ring_processes, default=4, help="processes in the ring (>= 2; default 4)")
    r.add_argument("--laps", type=positive_int, default=2000, help="laps timed (default 2000)")
    r.add_argument("--clock", action="store_true",
                   help="members on sim time, /clock published every lap (as the graph in lockstep)")
    r.add_argument("--executor", choices=("events", "single_threaded"), default=None,
                   help="the members' rclpy executor (default: $FES_EXECUTOR, else events)")
    r.add_argument("--rt", choices=RT_CHOICES, default="off",
                   help="the members' real-time scheduling, as fes-launch --rt (default off: the floors as "
                        "first measured)")
    f = sub.add_parser("flood", help="a lockstep run quiet, then under a stranger's flood: wall seconds, ratio")
    f.add_argument("--mode", choices=GRAPH_MODES, default="lockstep", help="(default lockstep)")
    f.add_argument("--rate-hz", type=positive_float, default=50.0, help="control tick rate (default 50)")
    f.add_argument("--strategy", choices=strategy_names(), default="pdmr", help="(default pdmr)")
    f.add_argument("--duration", type=positive_float, default=2.0, help="simulated seconds (default 2)")
    f.add_argument("--rt", choices=("off", "auto"), default="off",
                   help="fes-launch --rt (default off: under auto the FIFO graph starves the normal-priority flood)")
    f.add_argument("--repeat", type=positive_int, default=1, metavar="K", help="pairs of runs (default 1)")
    k = sub.add_parser("soak", help="each node's RSS growth over a long lockstep and a long realtime run",
                       description="A lockstep fes-launch run, then a realtime one; each node's RSS when the graph "
                       "is up, at its end, the growth (and over the run's second half). Prints one JSON line, then "
                       "a table; exit 1 when a node grew by more than --target-mb or a run failed.")
    k.add_argument("--lockstep-s", type=nonnegative_float, default=3600.0,
                   help="simulated seconds of the lockstep run (default 3600; 0: no lockstep run)")
    k.add_argument("--realtime-s", type=nonnegative_float, default=600.0,
                   help="wall seconds of the realtime run (default 600; 0: no realtime run)")
    k.add_argument("--rate-hz", type=positive_float, default=100.0, help="control tick rate (default 100)")
    k.add_argument("--strategy", choices=strategy_names(), default="pdmr", help="(default pdmr)")
    k.add_argument("--sample-s", type=positive_float, default=1.0, help="RSS read every S wall seconds (default 1)")
    k.add_argument("--target-mb", type=positive_float, default=TARGET_GROWTH_MB,
                   help=f"accepted growth per node [MB] (default {TARGET_GROWTH_MB:g})")
    c = sub.add_parser("convergence", help="the integrator's convergence study (docs/INTEGRATOR.md)",
                       description="Each candidate scheme and step (integrator.SCHEMES; steps dividing the 10 ms "
                       "tick and the 25 ms delay) against the same scheme at 1/8 of the step, for every strategy "
                       "and both individuals, on the study's 5 s runs: every joint angle within 0.05 deg, every "
                       "study metric within 0.1 % (fes_sim/convergence.py). Progress on stderr; prints the markdown "
                       "table, the cheapest candidate passing everywhere, and with --json one JSON line per run.")
    c.add_argument("--duration", type=positive_float, default=None, help="simulated seconds (default: the study's 5)")
    c.add_argument("--json", action="store_true", help="also one JSON line per candidate run")
    args = ap.parse_args(argv)
    if args.which == "convergence":
        return bench_convergence(args.duration, args.json)
    if args.which == "soak":
        if args.lockstep_s == 0 and args.realtime_s == 0:
            k.error("--lockstep-s and --realtime-s are both 0: nothing to run")
        try:
            result = soak(args.lockstep_s, args.realtime_s, args.rate_hz, args.strategy, args.sample_s,
                          args.target_mb, progress=lambda msg: print(f"fes-bench: {msg}", file=sys.stderr, flush=True))
        except RuntimeError as exc:
            print(f"fes-bench: error: {exc}", file=sys.stderr)
            return 1
        print(json.dumps(result))
        print(soak_table(result))
        return 0 if result["within_target"] else 1
    if args.which == "flood":
        return bench_flood(args.mode, args.rate_hz, args.strategy, args.duration, args.rt, args.repeat)
    if args.which == "ring":
        return bench_ring(args.processes, args.laps, args.executor, args.clock, args.rt)
    if args.which == "study":
        if args.scheduler is not None and args.workers is not None:
            ap.error("--workers sizes the local cluster; an existing --scheduler brings its own workers")
        print(json.dumps(bench_study(args.runs, args.workers, args.scheduler)))
        return 0
    if args.which == "graph":
        if args.load < 0:
            ap.error(f"--load must be >= 0, got {args.load}")
        if args.compare_rt and args.rt is not None:
            ap.error("--compare-rt runs --rt off and --rt auto itself; --rt is not for it")
        if args.repeat is not None and not args.compare_rt:
            ap.error("--repeat is the number of pairs of --compare-rt")
        try:
            if args.compare_rt:
                result = compare_rt(args.mode, args.rate_hz, args.strategy, args.duration, args.executor,
                                    args.load, args.repeat or 5, args.keep_awake,
                                    lambda m: print(m, file=sys.stderr, flush=True))
            else:
                result = bench_graph(args.mode, args.rate_hz, args.strategy, args.duration, args.executor,
                                     args.rt, args.load, args.keep_awake)
        except RuntimeError as exc:
            print(f"fes-bench: error: {exc}", file=sys.stderr)
            return 1
        print(json.dumps(result))
        return 0
    if args.which == "plant":
        result = bench_plant(args.duration, args.rate_hz)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            for k in ("new", "old"):
                r = result[k]
                print(f"plant {k} ({r['scheme']} at {r['internal_step_s'] * 1e3:g} ms): real-time factor "
                      f"{r['realtime_factor']:.0f} (per CPU second {r['cpu_realtime_factor']:.0f}); tick "
                      f"{r['tick_us']:.1f} us (CPU {r['tick_cpu_us']:.1f}), of which {r['rhs_per_tick']} right-hand "
                      f"sides of {r['rhs_us']:.2f} us (CPU {r['rhs_cpu_us']:.2f}) = {r['dynamics_us']:.1f} us "
                      f"(CPU {r['dynamics_cpu_us']:.1f}) (outside the dynamics "
                      f"{100 * r['overhead_fraction']:.0f} %, of the CPU time {100 * r['overhead_fraction_cpu']:.0f} %; "
                      f"the right-hand sides alone: {r['rhs_only_realtime_factor']:.0f}x)")
                h = r["hold"]
                print(f"  the same ticks in one compiled call (Plant.hold): real-time factor {h['realtime_factor']:.0f}"
                      f" (per CPU second {h['cpu_realtime_factor']:.0f}); tick CPU {h['tick_cpu_us']:.1f} us, outside"
                      f" the dynamics {100 * h['overhead_fraction_cpu']:.0f} %")
            print(f"new / old: {result['speedup']:.2f}x (best of {result['repeats']} interleaved runs each; load "
                  f"average {result['loadavg']['before']:.2f} -> {result['loadavg']['after']:.2f})")
        return 0
    result = bench_loop(args.strategy, args.duration, args.rate_hz, args.python)
    if args.json:
        print(json.dumps(result))
    else:
        for k, _, _ in LOOP_COLUMNS:
            r = result[k]
            c = r["controller_us"]
            per_tick = "" if c is None else (f"; controller {c['mean']:.0f} us per tick (p50 {c['p50']:.0f}, "
                                             f"p99 {c['p99']:.0f})")
            print(f"loop {result['strategy']} ({result['controller']} controller) {k}: the {r['loop']} loop, "
                  f"{r['scheme']} at {r['internal_step_s'] * 1e3:g} ms: {r['simulated_s']:.2f} s simulated in "
                  f"{r['wall_s']:.3f} s wall -> real-time factor {r['realtime_factor']:.0f} (per CPU second "
                  f"{r['cpu_realtime_factor']:.0f}){per_tick}")
        print(f"new / old: {result['speedup']:.2f}x, new / python: {result['compiled_over_python']:.2f}x (best of "
              f"{result['repeats']} interleaved runs each; load average {result['loadavg']['before']:.2f} -> "
              f"{result['loadavg']['after']:.2f})")
    return 0

if __name__ == "__main__":
    sys.exit(main())
