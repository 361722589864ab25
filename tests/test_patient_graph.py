"""The patient through the graph: ``fes-launch --patient other --record x.mcap`` then
``fes-report x.mcap`` gives the metrics of ``fes-sim --patient other`` (lockstep)."""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np

from fes_launch.processes import script_argv
from fes_plant_node.patients import other_individual, params_from_dict

DURATION_S = "1.5"


def test_other_patient_through_launch_bag_and_report_equals_fes_sim(launch, tmp_path):
    from bags.reader import open_bag
    from fes_plant_node.tick_log import read_plant_log
    from fes_sim import cli

    bag, ticks, summary = tmp_path / "x.mcap", tmp_path / "ticks.npz", tmp_path / "summary.json"
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--patient", "other", "--duration", DURATION_S,
                  "--record", str(bag), "--tick-log", str(ticks), "--summary-json", str(summary))
    assert proc.wait(120) == 0, proc.output()[-3000:]

    sim_json = tmp_path / "sim.json"
    assert cli.main(["--strategy", "pdmr", "--patient", "other", "--duration", DURATION_S, "--json", str(sim_json),
                     "--quiet"]) == 0
    sim = json.loads(sim_json.read_text())["metrics"]
    sim.pop("realtime_factor")

    # the bag's run configuration holds the whole parameter set
    rc = open_bag(bag).run_config()
    assert rc["patient"]["name"] == "other" and params_from_dict(rc["patient"]["params"]) == other_individual()

    # the plant ran the other patient: its tick log equals the in-process run bit for bit
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run
    cols, _ = read_plant_log(str(ticks))
    trace = run(make_strategy("pdmr", plant_params=other_individual()), RunConfig(float(DURATION_S)),
                plant_params=other_individual())
    assert np.array_equal(cols["joint_angle_rad"], [o.joint_angle_rad for o in trace.outputs])
    assert np.array_equal(cols["load"], [(x.force_x_n, x.force_y_n, x.moment_nm) for x in trace.loads])
    assert np.array_equal(cols["applied_pw_us"], trace.applied_pw_us)

    # the launch summary's metrics (from the plant log, with the patient) are fes-sim's exactly
    launched = json.loads(summary.read_text())["metrics"]
    launched.pop("realtime_factor")
    assert launched.pop("gate_rejected_commands") is None and sim.pop("gate_rejected_commands") == 0  # no gate count in a plant log
    assert launched == sim

    # fes-report computes them from the bag with the recorded patient, never the defaults
    out = tmp_path / "rep"
    r = subprocess.run(script_argv("fes-report", "bags.report", str(bag), "--out", str(out)),
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    rep = json.loads((out / "metrics.json").read_text())
    assert rep["source"]["patient"] == "other"
    got = rep["metrics"]
    got.pop("realtime_factor")
    assert rep["source"]["reference"]["from"] == "run_config seated_pose"
    # equal; a body point the bag's joint angles are turned back into segment angles for (COM)
    # may differ in the last bit (1e-16 m seen), so floats are compared to 1e-12 relative
    assert {k: (got[k], sim[k]) for k in sim if got[k] != sim[k]
            and not (isinstance(sim[k], float) and math.isclose(got[k], sim[k], rel_tol=1e-12))} == {}
