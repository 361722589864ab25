"""The engine of `fes-study`: its cases run on Dask (`distributed`), one task per run.

By default a `LocalCluster` on this machine (one worker process per core, one thread each, no
dashboard, quiet logs); `scheduler="tcp://HOST:8786"` uses an existing cluster instead (its
workers must import this project).  Every finished run is appended to a JSONL file at once
(one row: `id`, `seed`, `case`, and `metrics` + `extra` or, when the run raised, `error` and
`traceback`: a failed run never stops the study) and reported on stderr.  The rows come back
in the order of the cases, so what is built from them does not depend on the number of workers
or on the order in which the runs finished.
"""
from __future__ import annotations

from contextlib import contextmanager
import csv
import io
import json
import logging
import os
from pathlib import Path
import sys
import time
import traceback
from typing import Callable, Iterator

#: Metric fields that measure the machine, not the run (left out of the deterministic table).
WALL_CLOCK_FIELDS = ("realtime_factor",)
#: Frames of a failed run's traceback kept in its row (the innermost ones).
TRACEBACK_FRAMES = 4


def attempt(fn: Callable[[dict], dict], case: dict) -> dict:
    """`fn(case)`, or the row of its failure (`error`: type and message, `traceback`: the last
    TRACEBACK_FRAMES frames)."""
    try:
        return fn(case)
    except Exception as exc:   # a failed run is a result of the study, not its end
        frames = traceback.format_tb(exc.__traceback__)[-TRACEBACK_FRAMES:]
        return {"case": case, "error": f"{type(exc).__name__}: {exc}", "traceback": "".join(frames)}


def row(result: dict) -> dict:
    """The JSONL row of one result (plot arrays left out)."""
    case = result["case"]
    out = {"id": case["id"], "seed": case.get("seed"), "case": case}
    for key in ("metrics", "extra", "error", "traceback"):
        if key in result:
            out[key] = result[key]
    return out


@contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator:
    """A Client of `scheduler`, or of a new LocalCluster of `workers` processes (default: one
    per core), one thread each, no dashboard, logs below ERROR silenced; closed on exit."""
    from distributed import Client, LocalCluster
    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def run_cases(fn: Callable[[dict], dict], cases: list[dict], jsonl: Path, scheduler: str | None = None,
              workers: int | None = None) -> list[dict]:
    """Every case through `fn` on Dask (dask_client); rows streamed to `jsonl` (replaced),
    results returned in the order of `cases`.  Case ids must be unique."""
    from distributed import as_completed
    ids = [c["id"] for c in cases]
    if len(set(ids)) != len(ids):
        raise ValueError("case ids must be unique")
    results: list[dict | None] = [None] * len(cases)
    with dask_client(scheduler, workers) as client:
        print(f"{len(cases)} runs on {len(client.nthreads())} Dask workers ({scheduler or 'local cluster'})",
              file=sys.stderr, flush=True)
        start = time.perf_counter()
        futures = client.map(attempt, [fn] * len(cases), cases, key=[f"run-{i}-{c}" for i, c in enumerate(ids)],
                             pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        with jsonl.open("w") as f:
            for k, future in enumerate(as_completed(futures), 1):
                i = index[future.key]
                try:
                    res = future.result()
                except Exception as exc:   # the worker itself died (KilledWorker) or was lost
                    res = {"case": cases[i], "error": f"{type(exc).__name__}: {exc}", "traceback": ""}
                results[i] = res
                f.write(json.dumps(row(res), default=float) + "\n")
                f.flush()
                status = (f"FAILED {res['error']}" if "error" in res
                          else "stood up" if res["metrics"]["stood_up"] else "did not stand")
                print(f"[{k}/{len(cases)}] {res['case']['id']}: {status} ({time.perf_counter() - start:.0f} s)",
                      file=sys.stderr, flush=True)
    return [r for r in results if r is not None]


def failed(results: list[dict]) -> list[dict]:
    return [r for r in results if "error" in r]


def _flat(prefix: str, value, out: dict) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list):
        out[prefix] = json.dumps(value)
    else:
        out[prefix] = value


def table_csv(results: list[dict]) -> str:
    """One line per run sorted by case id: `id`, the case's fields (`case.*`), the metrics
    (without WALL_CLOCK_FIELDS) and `error`; the same runs give the same bytes."""
    lines = []
    for r in sorted(results, key=lambda r: r["case"]["id"]):
        flat: dict = {}
        _flat("case", {k: v for k, v in r["case"].items() if k != "id"}, flat)
        flat["id"] = r["case"]["id"]
        _flat("", {k: v for k, v in r.get("metrics", {}).items() if k not in WALL_CLOCK_FIELDS}, flat)
        flat["error"] = r.get("error", "")
        lines.append(flat)
    columns = sorted({k for line in lines for k in line} - {"id", "error"})
    buf = io.StringIO()
    writer = csv.DictWriter(buf, ["id", *columns, "error"], restval="", lineterminator="\n")
    writer.writeheader()
    for line in lines:
        writer.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in line.items()})
    return buf.getvalue()
