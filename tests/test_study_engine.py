"""fes-study on Dask (fes_sim/engine.py): sweep specs, streamed rows, failed runs, and the same
table whatever the workers (a local cluster of 1 or 2, or a separately started scheduler)."""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
import socket
import subprocess
import sys
import threading
import time

import dask
import distributed  # noqa: F401  (its config defaults loaded before a dask.config.set of a distributed.* key:
#                     leaving that block would drop the whole "distributed" section, and every later LocalCluster fails)
import numpy as np
import pytest

from fes_sim import bench
from fes_sim.engine import run_cases, table_csv
from fes_sim.cases import run_case
from fes_sim.study import main, robustness_cases
from fes_sim.sweep import SpecError, check_spec, sweep_cases


GOOD = {"patients": ["paper", "other"], "strategies": ["chrelms", "pdmr"], "seeds": [0, 1],
        "parameters": {"force_scale": [0.40, 0.45], "reference.lean_deg": {"linspace": [30, 35, 3]}},
        "montecarlo": {"draws": 2, "seed": 1, "uniform": {"error_level": [0.1, 0.3]}}}


@pytest.fixture(autouse=True)
def _scratch_in_tmp(tmp_path):
    """Dask's scratch space (workers' local directories) under tmp_path, not in /tmp."""
    with dask.config.set({"temporary-directory": str(tmp_path / "dask")}):
        yield


def test_example_spec_expands_to_every_combination():
    spec = check_spec(GOOD)
    todo = sweep_cases(spec)
    assert len(todo) == 2 * 2 * (2 * 3) * 2 * 2 == 96
    assert len({c["id"] for c in todo}) == 96
    assert sorted({c["reference"]["lean_deg"] for c in todo}) == [30.0, 32.5, 35.0]
    draws = [d["error_level"] for d in spec["draws"]]
    assert draws == [d["error_level"] for d in check_spec(GOOD)["draws"]]       # seeded
    assert len(set(draws)) == 2 and all(0.1 <= e < 0.3 for e in draws)
    first = todo[0]
    assert first == {"id": "paper_chrelms_g0000_d0000_s0", "strategy": "chrelms", "individual": "paper", "seed": 0,
                     "force_scale": 0.40, "reference": {"lean_deg": 30.0}, "error_level": draws[0]}
    shipped = Path(__file__).parents[1] / "docs" / "examples" / "sweep.yaml"
    import yaml
    assert check_spec(yaml.safe_load(shipped.read_text())) == spec


@pytest.mark.parametrize("change, key", [
    ({"colour": 1}, "spec.colour: unknown key"),
    ({"patients": None}, "patients: expected a list"),
    ({"patients": []}, "patients: empty list"),
    ({"patients": ["paper", "bob"]}, "patients[1]: 'bob' is not one of"),
    ({"strategies": ["pdmr", "pdmr"]}, "strategies: repeated entries"),
    ({"seeds": [0, 1.5]}, "seeds[1]: expected an integer"),
    ({"seeds": [-1]}, "seeds[0]: must be >= 0"),
    ({"parameters": {"force_scael": [0.4]}}, "parameters.force_scael: unknown key"),
    ({"parameters": {"force_scale": []}}, "parameters.force_scale: empty list"),
    ({"parameters": {"force_scale": [0.4, "x"]}}, "parameters.force_scale[1]: expected a number"),
    ({"parameters": {"force_scale": [True]}}, "parameters.force_scale[0]: expected a number"),
    ({"parameters": {"force_scale": {"linspace": [0.4, 0.5, 0]}}}, "parameters.force_scale.linspace[2]: must be >= 1"),
    ({"parameters": {"force_scale": {"linspace": [0.4, 0.5]}}}, "parameters.force_scale.linspace: expected [start"),
    ({"parameters": {"force_scale": {"range": [0.4, 0.5]}}}, "parameters.force_scale.range: unknown key"),
    ({"parameters": {"reference.lean": [30]}}, "parameters.reference.lean: unknown key"),
    ({"montecarlo": {"draws": 0, "uniform": {"error_level": [0.1, 0.3]}}}, "montecarlo.draws: must be >= 1"),
    ({"montecarlo": {"draws": 2, "uniform": {}}}, "montecarlo.uniform: empty mapping"),
    ({"montecarlo": {"draws": 2, "uniform": {"error_level": [0.3, 0.1]}}}, "montecarlo.uniform.error_level: low"),
    ({"montecarlo": {"draws": 2, "uniform": {"force_scale": [0.3, 0.5]}}}, "montecarlo.uniform.force_scale: also"),
    ({"montecarlo": {"draws": 2, "uniform": {"error_level": [0.1, float("inf")]}}},
     "montecarlo.uniform.error_level[1]: must be finite"),
])
def test_bad_spec_names_the_key(change, key):
    with pytest.raises(SpecError) as err:
        check_spec({**GOOD, **change})
    assert str(err.value).startswith(key), str(err.value)


def test_missing_required_key_and_cli_exit_2(tmp_path, capsys):
    with pytest.raises(SpecError, match="^strategies: required"):
        check_spec({"patients": ["paper"]})
    spec = tmp_path / "bad.yaml"
    spec.write_text("patients: [paper]\nstrategies: [pdmr]\nparameters:\n  force_scale: {linspace: [0.4, 0.5, 2.5]}\n")
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", str(spec), "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2
    assert "parameters.force_scale.linspace[2]: expected an integer, got 2.5" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()                  # checked before anything runs


def _start(cmd: list[str], procs: list[subprocess.Popen], log: Path) -> None:
    env = dict(os.environ, DASK_TEMPORARY_DIRECTORY=str(log.parent / "dask"))    # scratch space in tmp_path
    procs.append(subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=log.parent, env=env))


def _external_cluster(tmp_path: Path, procs: list[subprocess.Popen]) -> str:
    """A `dask scheduler` on a free port and two single-thread `dask worker` processes."""
    sched_file = tmp_path / "scheduler.json"
    _start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
            "--no-dashboard", "--scheduler-file", str(sched_file)], procs, tmp_path / "scheduler.log")
    deadline = time.monotonic() + 60
    while not sched_file.exists() or not sched_file.read_text():
        assert time.monotonic() < deadline and procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
        time.sleep(0.1)
    address = json.loads(sched_file.read_text())["address"]
    for k in range(2):
        _start([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                "--no-dashboard", "--local-directory", str(tmp_path / f"worker{k}")], procs,
               tmp_path / f"worker{k}.log")
    _wait_for_workers(address, 2)
    return address


def _wait_for_workers(address: str, n: int) -> None:
    from distributed import Client
    with Client(address) as client:
        deadline = time.monotonic() + 60
        while len(client.nthreads()) != n:
            assert time.monotonic() < deadline, f"{len(client.nthreads())} workers, expected {n}"
            time.sleep(0.1)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        p.terminate()
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def external(tmp_path_factory):
    """(address, processes) of a separately started `dask scheduler` on a free port and two
    single-thread `dask worker` processes; each killed by its PID at the end, also on failure."""
    procs: list[subprocess.Popen] = []
    try:
        yield _external_cluster(tmp_path_factory.mktemp("cluster"), procs), procs
    finally:
        _stop(procs)


def _probe(case: dict) -> dict:
    """A run for the engine's own tests: sleeps `sleep_s`, raises if `boom` (a local cluster's
    workers are spawned with this process's sys.path: they import this module)."""
    time.sleep(case.get("sleep_s", 0.0))
    if case.get("boom"):
        raise ValueError(f"bad parameter in {case['id']}")
    return {"case": case, "metrics": {"stood_up": True, "x": case["x"], "realtime_factor": time.perf_counter()}}


def test_rows_stream_and_a_failed_run_is_a_row(tmp_path):
    jsonl = tmp_path / "runs.jsonl"
    todo = [{"id": f"c{k}", "x": float(k), "seed": k} for k in range(5)]
    todo[2]["boom"] = True
    todo[4]["sleep_s"] = 3.0                   # the study lasts >= 3 s; the others finish before it
    seen: list[int] = []
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            seen.append(len(jsonl.read_text().splitlines()) if jsonl.exists() else 0)
            time.sleep(0.02)
    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        results = run_cases(_probe, todo, jsonl, workers=2)
    finally:
        done.set()
        watcher.join()
    assert any(0 < n < 5 for n in seen)        # rows were on disk while the study still ran
    rows = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert sorted(r["id"] for r in rows) == [f"c{k}" for k in range(5)]
    bad = next(r for r in rows if r["id"] == "c2")
    assert bad["error"] == "ValueError: bad parameter in c2" and "raise ValueError" in bad["traceback"]
    assert "metrics" not in bad and bad["seed"] == 2
    assert [r["case"]["id"] for r in results] == [c["id"] for c in todo]     # the order of the cases
    table = list(csv.DictReader(io.StringIO(table_csv(results))))
    assert [t["id"] for t in table] == [f"c{k}" for k in range(5)]
    assert table[2]["error"] == "ValueError: bad parameter in c2" and table[2]["x"] == ""
    assert table[3]["x"] == "3.0" and "realtime_factor" not in table[0]       # wall clock left out


def test_sweep_records_a_bad_parameter_and_carries_on(tmp_path, capsys, external):
    spec = tmp_path / "spec.yaml"
    spec.write_text("patients: [paper]\nstrategies: [none]\nparameters:\n  force_scale: [-1.0, 0.45]\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out"), "--scheduler", external[0]]) == 1
    assert "2 runs, 1 failed" in capsys.readouterr().out
    table = list(csv.DictReader((tmp_path / "out" / "table.csv").open()))
    assert [t["id"] for t in table] == ["paper_none_g0000_d0000_s0", "paper_none_g0001_d0000_s0"]
    assert table[0]["error"].startswith("ValueError: PlantParams.force_scale must be finite and >= 0")
    assert table[1]["error"] == "" and table[1]["stood_up"] == "True"
    assert float(table[1]["final_angles_deg.knee"]) > 10.0     # arm only: the knee stays flexed
    assert len((tmp_path / "out" / "runs.jsonl").read_text().splitlines()) == 2


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    with socket.socket() as s:                     # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(["robustness", "--runs", "1", "--out", str(tmp_path / "out"), "--scheduler", address]) == 1
    assert f"fes-study: --scheduler {address}: " in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["robustness", "--runs", "1", "--out", str(tmp_path / "out"), "--scheduler", address, "--workers", "2"])
    assert exit_.value.code == 2


def test_robustness_table_is_the_same_on_any_workers(tmp_path, capsys, external):
    """A local cluster of 2 workers; the separately started scheduler with its 2 workers, then
    with 1 (the other stopped: its runs cannot be spread); `fes-bench study` on that one.  Last
    of the tests on `external`: it stops one of its workers."""
    address, procs = external
    assert address.startswith("tcp://127.0.0.1:") and not address.endswith(":8786")
    outputs = {"local2": tmp_path / "local2", "ext2": tmp_path / "ext2", "ext1": tmp_path / "ext1"}
    assert main(["robustness", "--runs", "2", "--out", str(outputs["local2"]), "--workers", "2"]) == 0
    assert main(["robustness", "--runs", "2", "--out", str(outputs["ext2"]), "--scheduler", address]) == 0
    _stop(procs[-1:])
    _wait_for_workers(address, 1)
    assert main(["robustness", "--runs", "2", "--out", str(outputs["ext1"]), "--scheduler", address]) == 0
    capsys.readouterr()
    assert bench.main(["study", "--runs", "1", "--scheduler", address]) == 0
    timed = json.loads(capsys.readouterr().out)
    for f in ("table.csv", "robustness.json", "robustness.md"):
        ref = (outputs["local2"] / f).read_bytes()
        assert (outputs["ext2"] / f).read_bytes() == ref and (outputs["ext1"] / f).read_bytes() == ref, f
    table = list(csv.DictReader((outputs["local2"] / "table.csv").open()))
    assert [t["id"] for t in table] == sorted(c["id"] for c in robustness_cases(2)) and len(table) == 12
    streamed = [json.loads(line) for line in (outputs["ext2"] / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["id"] for r in streamed) == [t["id"] for t in table] and all("metrics" in r for r in streamed)
    assert {t["case.seed"] for t in table if t["case.error_level"] == "0.3"} == {"30000", "30001"}
    direct = run_case(robustness_cases(2)[0])["metrics"]                      # robust_pdmr_10_0, in-process
    row = next(t for t in table if t["id"] == "robust_pdmr_10_0")
    assert float(row["arm_force_peak_n"]) == direct["arm_force_peak_n"]
    assert float(row["final_angles_deg.knee"]) == direct["final_angles_deg"]["knee"]
    assert {k: timed[k] for k in ("benchmark", "runs_per_level_and_strategy", "runs", "failed", "workers")} == {
        "benchmark": "study", "runs_per_level_and_strategy": 1, "runs": 6, "failed": 0, "workers": 1}
    assert timed["runs_per_s"] == pytest.approx(6 / timed["wall_s"], rel=1e-12)
    summary = json.loads((outputs["local2"] / "robustness.json").read_text())["summary"]
    pdmr10 = next(s for s in summary if s["strategy"] == "pdmr" and s["error_pct"] == 10)
    knees = [float(t["final_angles_deg.knee"]) for t in table if t["id"].startswith("robust_pdmr_10_")]
    assert pdmr10["runs"] == 2 and pdmr10["failed"] == 0
    assert pdmr10["final_knee_deg"]["mean"] == pytest.approx(np.mean(knees), rel=1e-12)
    assert pdmr10["final_knee_deg"]["sd"] == pytest.approx(np.std(knees, ddof=1), rel=1e-12)
