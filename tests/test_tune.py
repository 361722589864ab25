"""fes-tune (issue 26): the search space from the strategy registry, --space, objectives and
constraints, a study that resumes after a kill, best.yaml in fes-sim and fes-launch."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import signal
import sqlite3
import subprocess
import sys
import time

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from fes_controller_node.strategies import make_strategy
from fes_controller_node.strategy import H_CHOICES, Stimulation
from fes_msgs_py.channels import CHANNELS
from fes_sim.metrics import RunArrays, compute_metrics
from fes_sim.runner import RunConfig, run
from fes_sim.tune import cli
from fes_sim.tune.objectives import CONSTRAINTS, feasible, scenario_values
from fes_sim.tune.scenarios import HELD_OUT, TUNING, drawn_seeds
from fes_sim.tune.space import SpaceError, narrowed, space_of
from lockstep_compare import differences_from_runner
from test_registries import _install_example

#: the smallest study: one scenario a trial, one held-out scenario, one worker
SMALL = ("--scenarios", "1", "--held-out", "1", "--workers", "1", "--quiet")


def test_pdmr_space_is_read_from_its_options():
    space = space_of("pdmr")
    dims = {d.name: d for d in space.dimensions}
    assert set(dims) == {"hold_when_standing", "standing_hip_fraction"}
    assert dims["hold_when_standing"].choices == (False, True)          # the standing switch, categorical
    assert (dims["standing_hip_fraction"].low, dims["standing_hip_fraction"].high) == (0.5, 1.0)
    assert space.fixed == {"compiled": True}                            # tune=False: not searched


def test_chrelms_space_has_the_h_family_and_open_ranges():
    dims = {d.name: d for d in space_of("chrelms").dimensions}
    assert dims["h"].kind == "categorical" and dims["h"].choices == H_CHOICES
    # (0, 10] (lo_open): the search never proposes the excluded 0
    assert dims["loop_gain"].low > 0.0 and dims["loop_gain"].high == 10.0
    assert dims["estimate_lowpass_s"].low == 0.0                       # [0, 10]: 0 allowed


def test_a_plug_in_strategy_is_tuned_with_no_code_here(tmp_path):
    """The docs example from another package: its options are the space, a small study runs on
    Dask workers that import it, and best.yaml gives the controller its options."""
    env = _install_example(tmp_path)
    out = tmp_path / "tune"
    r = subprocess.run([sys.executable, "-m", "fes_sim.tune.cli", "knee_hold", "--trials", "3", "--out", str(out),
                        *SMALL], env=env, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    md = (out / "tune.md").read_text()
    assert "| `pulse_width_us` | [0, 500] |" in md and "| `knee_threshold_rad` | [0, 2] |" in md
    summary = json.loads((out / "tune.json").read_text())
    assert summary["trials"] == 3
    if r.returncode == 0:     # a feasible trial: best.yaml holds the plug-in's options
        text = (out / "best.yaml").read_text()
        assert "strategy: knee_hold" in text and "knee_hold_pulse_width_us:" in text


@pytest.mark.parametrize("doc, match", [
    ({"hold_when_standin": [True]}, "hold_when_standin: not an option of pdmr"),
    ({"standing_hip_fraction": {"low": 0.3, "high": 0.9}}, r"inside the option's own \[0.5, 1\]"),
    ({"standing_hip_fraction": {"low": 0.6, "hi": 0.9}}, "standing_hip_fraction.hi: unknown key"),
    ({"hold_when_standing": {"low": 0, "high": 1}}, "a range needs a numeric option"),
    ({"hold_when_standing": "yes"}, "expected one of|expected bool"),
    ({"standing_hip_fraction": [0.9, 1.2]}, r"standing_hip_fraction\[1\]"),
    (["hold_when_standing"], "expected a mapping"),
])
def test_bad_space_entries_are_named(doc, match):
    with pytest.raises(SpaceError, match=match):
        narrowed(space_of("pdmr"), doc)


def test_a_bad_space_key_is_refused_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "space.yaml"
    bad.write_text("loop_gain: 1.0\nh_choice: [one]\n")
    assert cli.main(["chrelms", "--space", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "h_choice: not an option of chrelms" in err[0]
    assert not (tmp_path / "o" / "study.db").exists()       # refused before any study is made


@settings(max_examples=40, deadline=None)
@given(low=st.floats(0.0, 1.2), width=st.floats(0.0, 0.6))
def test_a_narrowed_range_must_lie_inside_the_options_own(low, width):
    high = low + width
    doc = {"standing_hip_fraction": {"low": low, "high": high}}
    if 0.5 <= low < high <= 1.0:
        dim = {d.name: d for d in narrowed(space_of("pdmr"), doc).dimensions}["standing_hip_fraction"]
        assert (dim.low, dim.high) == (low, high)
    else:
        with pytest.raises(SpaceError):
            narrowed(space_of("pdmr"), doc)


def test_a_fixed_option_leaves_the_space_and_reaches_the_options():
    space = narrowed(space_of("pdmr"), {"hold_when_standing": True, "standing_hip_fraction": [0.9, 0.95]})
    assert [d.name for d in space.dimensions] == ["standing_hip_fraction"]
    assert space.options({"standing_hip_fraction": 0.9}) == {"compiled": True, "hold_when_standing": True,
                                                              "standing_hip_fraction": 0.9}


def test_held_out_scenarios_share_no_draw_with_the_tuning_set():
    assert len(TUNING) == 8 and len(HELD_OUT) == 12
    assert not drawn_seeds(TUNING) & drawn_seeds(HELD_OUT)
    assert all("error_level" in s or "noise" in s for s in HELD_OUT)   # no nominal run repeated
    assert {s["individual"] for s in TUNING} == {s["individual"] for s in HELD_OUT} == {"paper", "other"}


def test_the_standing_switch_option_reaches_pdmr_and_compiled_equals_python():
    """hold_when_standing with a tuned standing_hip_fraction: the compiled and the Python PDMR
    give the same run to the bit, and the switch changes the run (it was not ignored)."""
    options = {"hold_when_standing": True, "standing_hip_fraction": 0.7}
    cfg = RunConfig(3.0, 100.0)      # into standing (the 1.7 s rise ends at 2.9 s; to 2.5 s: 7 us of difference)
    fast, slow = (run(make_strategy("pdmr", compiled=c, **options), cfg) for c in (True, False))
    assert np.array_equal(fast.applied_pw_us, slow.applied_pw_us)
    assert np.array_equal(fast.series(lambda o: o.state), slow.series(lambda o: o.state))
    default = run(make_strategy("pdmr"), cfg)
    assert np.max(np.abs(fast.applied_pw_us - default.applied_pw_us)) > 10.0     # [us]
    assert make_strategy("pdmr", **options).standing_hip_y_m == pytest.approx(0.7 * (0.435 + 0.44), rel=0.2)


class _TooLong:
    """A faulty strategy: quadriceps at 600 us, above the device's ceiling (the gate rejects it)."""
    name, uses_handle_load = "too_long", False

    def command(self, m) -> Stimulation:
        pw = np.zeros(len(CHANNELS))
        pw[CHANNELS.index("quadriceps")] = 600.0
        return Stimulation(pw, np.where(pw > 0, 30.0, 0.0))


def test_gate_rejections_and_the_stimulation_dose_are_counted():
    cfg = RunConfig(1.0, 100.0)
    bad = compute_metrics(RunArrays.from_trace(run(_TooLong(), cfg)), "too_long")
    assert bad["gate_rejected_commands"] == 100                       # every tick's command refused
    assert bad["stimulation_dose_ms"] == 0.0                          # nothing reached the plant
    none = compute_metrics(RunArrays.from_trace(run(make_strategy("none"), cfg)), "none")
    assert none["gate_rejected_commands"] == 0 and none["stimulation_dose_ms"] == 0.0
    trace = run(make_strategy("pdmr"), RunConfig(2.0, 100.0))
    pdmr = compute_metrics(RunArrays.from_trace(trace), "pdmr")
    # sum of pulse width [us] x frequency [1/s] x 10 ms over channels and ticks, in ms
    expected = float(np.sum(trace.applied_pw_us * trace.applied_f_hz)) * 0.01 / 1000.0
    assert pdmr["gate_rejected_commands"] == 0 and pdmr["stimulation_dose_ms"] == pytest.approx(expected)
    assert pdmr["stimulation_dose_ms"] > 0.0
    assert scenario_values({"metrics": bad})["constraints"]["gate_rejected"] == 100.0


def _metrics(**changes) -> dict:
    m = {"stood_up": True, "final_angles_deg": {"ankle": 1.0, "knee": 2.0, "hip": -2.0}, "arm_impulse_ns": 900.0,
         "arm_force_peak_n": 350.0, "stimulation_dose_ms": 2000.0, "cop_outside_after_seat_off_s": 0.0,
         "com_behind_heel_max_m": 0.0, "gate_rejected_commands": 0}
    return {"metrics": {**m, **changes}}


@pytest.mark.parametrize("changes, violated", [
    ({}, None),
    ({"stood_up": False}, "not_stood_up"),
    ({"cop_outside_after_seat_off_s": 1.5}, "cop_outside_s"),
    ({"com_behind_heel_max_m": 0.2}, "com_behind_heel_m"),
    ({"gate_rejected_commands": 1}, "gate_rejected"),
])
def test_a_constraint_violation_marks_the_trial_infeasible(changes, violated):
    """The trial told with a violated constraint: Optuna holds it as infeasible (its constraint
    > 0, outside optuna's feasible trials) and fes-tune never chooses it."""
    import optuna
    from fes_sim.tune.objectives import aggregate
    from fes_sim.tune.optimize import make_sampler, tell
    from fes_sim.tune.report import chosen_trial
    study = optuna.create_study(sampler=make_sampler("weighted", 0))
    per = [{"id": "s", **scenario_values(_metrics(**changes))}]
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0.0, 1.0)})
    tell(study, trial, {"per_scenario": per, **aggregate(per, "mean"), "wall_s": 0.1}, "weighted", {"x": 0.5})
    frozen = study.trials[0]
    stored = frozen.constraints
    assert frozen.state.name == "COMPLETE" and set(stored) == set(CONSTRAINTS)
    if violated is None:
        assert all(v <= 0 for v in stored.values()) and chosen_trial(study).number == 0
    else:
        assert stored[violated] > 0 and not feasible(stored) and chosen_trial(study) is None
        assert all(v <= 0 for k, v in stored.items() if k != violated)


def test_a_failed_run_fails_the_trial_and_counts_as_done():
    import optuna
    from fes_sim.tune.objectives import aggregate
    from fes_sim.tune.optimize import counted, make_sampler, tell
    study = optuna.create_study(sampler=make_sampler("weighted", 0))
    per = [{"id": "s", **scenario_values({"error": "SimulationDiverged: at t = 1.2 s"})}]
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0.0, 1.0)})
    tell(study, trial, {"per_scenario": per, **aggregate(per, "mean"), "wall_s": 0.1}, "weighted", {"x": 0.5})
    assert study.trials[0].state.name == "FAIL" and "Diverged" in study.trials[0].user_attrs["error"]
    assert counted(study) == 1 and all(math.isnan(v) for v in study.trials[0].user_attrs["objectives"].values())


def _count(db: Path, sql: str, *args) -> int:
    """SELECT COUNT(*) over the SQLite study (read with sqlite3: no second Optuna writer)."""
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5.0) as con:
            return con.execute(f"SELECT COUNT(*) FROM {sql}", args).fetchone()[0]
    except sqlite3.OperationalError:      # not made yet / tables not there yet
        return 0


def _complete(db: Path) -> int:
    return _count(db, "trials WHERE state = 'COMPLETE'")


def _running_params(db: Path) -> int:
    """Parameters stored of RUNNING trials (a trial is made first, its parameters then)."""
    return _count(db, "trial_params JOIN trials USING (trial_id) WHERE trials.state = 'RUNNING'")


def test_a_killed_study_continues_to_its_total(tmp_path):
    """fes-tune killed (SIGKILL, with its Dask workers) after a few trials; the same command
    continues the same study to --trials; the trials in flight at the kill are lost, counted
    failed, and their parameters evaluated again."""
    import optuna
    out = tmp_path / "tune"
    argv = [sys.executable, "-m", "fes_sim.tune.cli", "pdmr", "--trials", "10", "--out", str(out), *SMALL]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 240.0
        # killed with 3 or more trials done and one in flight (both its parameters stored)
        while _complete(out / "study.db") < 3 or _running_params(out / "study.db") < 2:
            assert proc.poll() is None, proc.stdout.read().decode()[-3000:]
            assert time.monotonic() < deadline, "no 3 trials within 240 s"
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
        proc.stdout.close()
    at_kill = _complete(out / "study.db")
    assert 3 <= at_kill < 10
    storage = f"sqlite:///{out / 'study.db'}"
    running = [t for t in optuna.load_study(study_name="pdmr", storage=storage).trials if t.state.name == "RUNNING"]
    assert len(running) == 1                  # one worker: one trial in flight was lost
    r = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"{at_kill} of 10 trials done" in r.stderr
    trials = optuna.load_study(study_name="pdmr", storage=storage).trials
    assert sum(t.state.name == "COMPLETE" for t in trials) == 10
    lost = [t for t in trials if t.state.name == "FAIL"]
    assert [t.number for t in lost] == [running[0].number]
    again = [t for t in trials if t.user_attrs.get("requeued_from") == running[0].number]
    assert len(again) == 1 and again[0].params == running[0].params and again[0].state.name == "COMPLETE"
    assert trials[0].user_attrs.get("baseline") and trials[0].params == {"hold_when_standing": False,
                                                                         "standing_hip_fraction": 0.93}
    # the same command once more: the study has its 10 trials, none is run
    r = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "10 of 10 trials done" in r.stderr and "0 trials in" in r.stderr


def test_a_study_made_with_other_options_is_refused(tmp_path, capsys):
    out = tmp_path / "tune"
    assert cli.main(["pdmr", "--trials", "1", "--out", str(out), *SMALL]) in (0, 1)
    capsys.readouterr()
    assert cli.main(["pdmr", "--trials", "2", "--out", str(out), "--aggregate", "mean", *SMALL]) == 2
    assert "made with another aggregate" in capsys.readouterr().err


def _best_yaml(tmp_path: Path, options: dict) -> Path:
    from fes_sim.tune.report import params_yaml
    path = tmp_path / "best.yaml"
    path.write_text(params_yaml("pdmr", options, ["test"]))
    return path


PDMR_TUNED = {"hold_when_standing": True, "standing_hip_fraction": 0.6, "compiled": True}


def test_best_yaml_runs_in_fes_sim_as_in_process(tmp_path):
    best = _best_yaml(tmp_path, PDMR_TUNED)
    out = tmp_path / "run.json"
    r = subprocess.run([sys.executable, "-m", "fes_sim.cli", "--params-file", str(best), "--duration", "2.5",
                        "--json", str(out), "--quiet"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = json.loads(out.read_text())
    assert got["config"]["strategy"] == "pdmr"
    expected = compute_metrics(RunArrays.from_trace(run(make_strategy("pdmr", **PDMR_TUNED), RunConfig(2.5))), "pdmr")
    default = compute_metrics(RunArrays.from_trace(run(make_strategy("pdmr"), RunConfig(2.5))), "pdmr")
    for m in (got["metrics"], expected, default):
        m.pop("realtime_factor")
    from fes_sim.cli import json_safe
    assert got["metrics"] == json_safe(expected)
    assert expected != default            # the switch (latched at tick 218) changed the run


@pytest.mark.parametrize("text, match", [
    ("controller:\n  ros__parameters:\n    pdmr_hold: true\n", "unknown parameter 'pdmr_hold'"),
    ("controller:\n  ros__parameters:\n    diagnostics_period_s: 1.0\n", "fes-sim applies strategy and"),
    ("plant:\n  ros__parameters:\n    rate_hz: 100.0\n", "section 'plant': fes-sim runs no nodes"),
    ("controller:\n  ros__parameters:\n    pdmr_standing_hip_fraction: 1.5\n", "pdmr_standing_hip_fraction: expected"),
    ("controller:\n  ros__parameters:\n    strategy: chrelms\n", "--strategy pdmr but the params file gives"),
])
def test_fes_sim_refuses_what_it_cannot_apply(tmp_path, text, match):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "fes_sim.cli", "--strategy", "pdmr", "--params-file", str(path),
                        "--duration", "0.5", "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert __import__("re").search(match, r.stderr), r.stderr


def test_best_yaml_lockstep_graph_equals_fes_sim(launch, tmp_path):
    """fes-launch --params-file best.yaml (no --strategy: the file's): the lockstep graph applies
    tick for tick what the in-process runner (fes-sim) applies with the same options."""
    best = _best_yaml(tmp_path, PDMR_TUNED)
    ticks = tmp_path / "ticks.npz"
    proc = launch("--mode", "lockstep", "--duration", "3.0", "--params-file", str(best), "--tick-log", str(ticks))
    try:
        code = proc.wait(120.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish; output:\n{proc.output()[-3000:]}")
    assert code == 0, proc.output()[-3000:]
    assert "strategy pdmr" in proc.output()
    options = dict(PDMR_TUNED)
    stats, n, worst, applied = differences_from_runner(str(ticks), "pdmr", 3.0, options=options)
    assert n == 300 and all(d == 0.0 for d in worst.values()), worst
    default = np.array(run(make_strategy("pdmr"), RunConfig(3.0)).applied_pw_us)
    assert np.max(np.abs(applied - default)) > 10.0       # [us]: the file's options were applied


def test_fes_launch_refuses_a_strategy_differing_from_the_files(launch, tmp_path):
    best = _best_yaml(tmp_path, PDMR_TUNED)
    proc = launch("--mode", "lockstep", "--strategy", "chrelms", "--duration", "1.0", "--params-file", str(best))
    assert proc.wait(60.0) == 2
    assert "--strategy chrelms but the params file gives the controller strategy: pdmr" in proc.output()


def test_a_pareto_study_writes_its_front(tmp_path):
    """--objective pareto: four objectives (NSGA-II), the trials' values are the objectives, the
    Pareto front drawn, and the chosen trial is one of the front's feasible trials."""
    import optuna
    out = tmp_path / "tune"
    code = cli.main(["pdmr", "--trials", "4", "--out", str(out), "--objective", "pareto", *SMALL])
    assert code in (0, 1)
    study = optuna.load_study(study_name="pdmr", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.directions) == 4
    done = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert len(done) == 4
    t = done[0]
    assert t.values == [t.user_attrs["objectives"][k] for k in
                        ("arm_impulse_ns", "arm_force_peak_n", "alignment_deg", "stimulation_dose_ms")]
    assert (out / "pareto.png").stat().st_size > 0 and (out / "history.png").stat().st_size > 0
    if code == 0:
        chosen = json.loads((out / "tune.json").read_text())["chosen"]["number"]
        assert chosen in {b.number for b in study.best_trials}


@pytest.mark.parametrize("text, match", [(None, "No such file"), ("h: [one\n", "not YAML")])
def test_an_unreadable_space_file_is_refused_with_exit_2(tmp_path, capsys, text, match):
    path = tmp_path / "space.yaml"
    if text is not None:
        path.write_text(text)
    assert cli.main(["chrelms", "--space", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--space {path}: " in err[0] and match in err[0]
