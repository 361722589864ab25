"""``fes-bench soak``: does any node's memory grow with the length of a run?

One ``fes-launch`` run per mode (lockstep: ``lockstep_s`` simulated seconds; realtime:
``realtime_s`` wall seconds); each node's resident set (``VmRSS`` of /proc/<pid>/status, the
pids fes-launch prints as it starts them) is read when the graph is up (fes-launch's "graph up"
line: every node publishing /diagnostics), then every ``sample_s`` while it runs; "end" is the
last reading before the node exits (so the plant's is taken before it writes its log), and
``peak_mb`` the largest VmRSS or VmHWM read (the kernel updates both lazily, so either may lead).
``second_half_growth_mb``: end minus the reading nearest the middle of the run, the growth once
start-up is over (buffers filled, caches warm); its rate is what an hour would add.  Growth = end - start [MB, 10^6 bytes]; the target is
``target_mb`` per node (the issue: 20 MB).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable, TextIO

#: Growth per node the soak bench accepts [MB] (issue 24: <= 20 MB per node over 1 h / 10 min).
TARGET_GROWTH_MB = 20.0

#: fes-launch's lines read here (fes_launch.launch.STARTED_LINE and its "graph up" line; fes_sim
#: sits below fes_launch and does not import it: tests/test_bench_soak.py runs it end to end).
_STARTED = re.compile(r"started (\w+) \(pid (\d+)\)")
_GRAPH_UP = "graph up after"


def proc_memory_mb(pid: int) -> tuple[float, float] | None:
    """(VmRSS, VmHWM) of a process [MB], None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
        return int(fields["VmRSS"].split()[0]) * 1024 / 1e6, int(fields["VmHWM"].split()[0]) * 1024 / 1e6
    except (FileNotFoundError, ProcessLookupError, KeyError):
        return None


class _LaunchOutput:
    """fes-launch's stdout read on a thread: the pids it started, whether the graph is up."""

    def __init__(self, stream: TextIO) -> None:
        self.pids: dict[str, int] = {}
        self.graph_up = threading.Event()
        self.tail: list[str] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: TextIO) -> None:
        for line in stream:
            m = _STARTED.search(line)
            with self._lock:
                if m:
                    self.pids[m.group(1)] = int(m.group(2))
                self.tail = (self.tail + [line.rstrip()])[-8:]
            if _GRAPH_UP in line:
                self.graph_up.set()

    def started(self) -> dict[str, int]:
        with self._lock:
            return dict(self.pids)

    def join(self) -> None:
        self._thread.join()


def soak_run(mode: str, duration_s: float, rate_hz: float, strategy: str, sample_s: float,
             progress: Callable[[str], None] | None = None) -> dict:
    """One fes-launch run sampled as the module docstring says; RuntimeError (with fes-launch's
    last lines) when it fails."""
    with tempfile.TemporaryDirectory(prefix="fes-bench-soak-") as tmp:
        summary_path = os.path.join(tmp, "summary.json")
        argv = [sys.executable, "-m", "fes_launch.launch", "--mode", mode, "--rate-hz", repr(rate_hz),
                "--strategy", strategy, "--duration", repr(duration_s), "--summary-json", summary_path]
        t0 = time.monotonic()
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert proc.stdout is not None
        out = _LaunchOutput(proc.stdout)
        try:
            start: dict[str, tuple[float, float]] = {}
            end: dict[str, tuple[float, float]] = {}
            readings: dict[str, list[tuple[float, float]]] = {}      # key -> [(monotonic s, RSS MB)]
            last_note = time.monotonic()
            while proc.poll() is None:
                if out.graph_up.is_set():
                    for key, pid in out.started().items():
                        mem = proc_memory_mb(pid)
                        if mem is not None:
                            start.setdefault(key, mem)
                            end[key] = (mem[0], max(mem[0], mem[1], end.get(key, mem)[1]))
                            readings.setdefault(key, []).append((time.monotonic(), mem[0]))
                    if progress and time.monotonic() - last_note >= 30.0:
                        last_note = time.monotonic()
                        plant = end.get("plant")
                        progress(f"soak {mode}: {last_note - t0:.0f} s wall"
                                 + (f", plant RSS {plant[0]:.1f} MB" if plant else ""))
                if out.graph_up.is_set():
                    time.sleep(sample_s)
                else:
                    out.graph_up.wait(timeout=sample_s)
            out.join()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if proc.returncode != 0 or not os.path.exists(summary_path):
            raise RuntimeError(f"fes-launch --mode {mode} exited with code {proc.returncode}:\n" + "\n".join(out.tail))
        if not start:
            raise RuntimeError(f"fes-launch --mode {mode}: no node was running after graph up")
        with open(summary_path) as f:
            g = json.load(f)["graph"]
    nodes = {key: {"start_mb": start[key][0], "end_mb": end[key][0], "growth_mb": end[key][0] - start[key][0],
                   "second_half_growth_mb": end[key][0] - _middle_rss_mb(readings[key]),
                   "peak_mb": end[key][1]} for key in sorted(start)}
    return {"mode": mode, "simulated_s": g["t_s"], "wall_s": g["wall_s"], "ticks": g["ticks"],
            "deadline_misses": g["deadline_misses"], "nodes": nodes}


def _middle_rss_mb(readings: list[tuple[float, float]]) -> float:
    """The RSS read nearest the middle of a node's readings (in time) [MB]."""
    middle = (readings[0][0] + readings[-1][0]) / 2
    return min(readings, key=lambda r: abs(r[0] - middle))[1]


def soak(lockstep_s: float, realtime_s: float, rate_hz: float, strategy: str, sample_s: float,
         target_mb: float, progress: Callable[[str], None] | None = None) -> dict:
    """The lockstep run, then the realtime one (a duration of 0 leaves that run out)."""
    runs = [soak_run(mode, d, rate_hz, strategy, sample_s, progress)
            for mode, d in (("lockstep", lockstep_s), ("realtime", realtime_s)) if d > 0]
    worst = max(n["growth_mb"] for r in runs for n in r["nodes"].values())
    return {"benchmark": "soak", "rate_hz": rate_hz, "strategy": strategy, "target_growth_mb": target_mb,
            "max_growth_mb": worst, "within_target": worst <= target_mb, "load_avg": os.getloadavg()[0],
            "runs": runs}


def soak_table(result: dict) -> str:
    """The soak result as a table: one row per run and node."""
    lines = [f"{'run':<10} {'node':<12} {'start MB':>9} {'end MB':>9} {'growth MB':>10} {'2nd half MB':>12} "
             f"{'2nd half MB/h':>14} {'peak MB':>8}"]
    for r in result["runs"]:
        span_h = (r["simulated_s"] if r["mode"] == "lockstep" else r["wall_s"]) / 3600.0
        for key, n in r["nodes"].items():
            rate = n["second_half_growth_mb"] / (span_h / 2) if span_h > 0 else float("nan")
            lines.append(f"{r['mode']:<10} {key:<12} {n['start_mb']:9.1f} {n['end_mb']:9.1f} "
                         f"{n['growth_mb']:10.2f} {n['second_half_growth_mb']:12.2f} {rate:14.1f} {n['peak_mb']:8.1f}")
    verdict = "within" if result["within_target"] else "OVER"
    lines.append(f"largest growth {result['max_growth_mb']:.2f} MB: {verdict} the target of "
                 f"{result['target_growth_mb']:g} MB per node (MB/h: of the second half, per simulated "
                 f"hour in lockstep, per wall hour in realtime)")
    return "\n".join(lines)
