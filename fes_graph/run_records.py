"""The run directory: JSON records the graph's processes write for whoever launched them.

``$FES_RUN_DIR`` (set by ``fes-launch`` for every child) names the directory; a process writes
``<name>.json`` there atomically (temporary file + rename), so a reader sees a whole record or
none.  Records: ``<prog>.exit`` (every node at exit: pid, exit code, ``stopped_by`` (the name of
the signal that stopped it, or null), publish counts, final state), ``<prog>.scheduling`` (every node and the recorder once
scheduled: ``fes_graph.realtime.Scheduling``), ``fes-record.recording`` / ``fes-record.ready`` (the recorder subscribed / matched the
publishers it was told to wait for) and ``fes-record.exit`` (per-topic counts in the bag).
Without ``$FES_RUN_DIR`` nothing is written.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import tempfile
from typing import Any

RUN_DIR_ENV = "FES_RUN_DIR"


def write_record(name: str, record: dict[str, Any], run_dir: str | os.PathLike | None = None) -> Path | None:
    """Write ``<run_dir>/<name>.json`` (run_dir default ``$FES_RUN_DIR``); None when there is none."""
    directory = run_dir if run_dir is not None else os.environ.get(RUN_DIR_ENV)
    if not directory:
        return None
    path = Path(directory) / f"{name}.json"
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".json", dir=directory)
    with os.fdopen(fd, "w") as fh:
        json.dump(record, fh, indent=1, sort_keys=True)
    os.replace(tmp, path)
    return path


def read_record(run_dir: str | os.PathLike, name: str) -> dict[str, Any] | None:
    """The record ``name`` of the run directory, or None if not (yet) written."""
    path = Path(run_dir) / f"{name}.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def read_scheduling(run_dir: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """prog -> its ``<prog>.scheduling`` record, of every process of the run that wrote one."""
    out = {}
    for path in sorted(Path(run_dir).glob("*.scheduling.json")):
        out[path.name[:-len(".scheduling.json")]] = json.loads(path.read_text())
    return out


def exit_record_name(prog: str) -> str:
    return f"{prog}.exit"


def scheduling_record_name(prog: str) -> str:
    """How the process was scheduled (``fes_graph.realtime.Scheduling``), written when it started."""
    return f"{prog}.scheduling"
