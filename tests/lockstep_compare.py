"""A lockstep graph run's plant tick log against the in-process runner (what ``fes-sim`` runs).

Used by the graph tests that start the graph from either install route (``test_graph_launch``,
``test_workspace``): every logged quantity must be bit-equal to ``fes_sim.runner.run`` of the same
strategy, duration and rate.
"""
from __future__ import annotations

import numpy as np


def differences_from_runner(tick_log: str, strategy: str, duration_s: float, rate_hz: float = 100.0,
                            options: dict | None = None):
    """(plant log stats, ticks of the runner, {quantity: largest |graph - runner|}, the runner's
    applied pulse widths [us]); raises AssertionError if the tick stamps differ.  options: the
    strategy's options (a params file's, e.g. fes-tune's best.yaml)."""
    from fes_controller_node.strategies import make_strategy
    from fes_plant_node.tick_log import read_plant_log
    from fes_sim.runner import RunConfig, run

    cols, stats = read_plant_log(tick_log)
    trace = run(make_strategy(strategy, rate_hz=rate_hz, **(options or {})), RunConfig(duration_s, rate_hz))
    n = len(trace.outputs)
    expected = {
        "joint_angle_rad": np.array([o.joint_angle_rad for o in trace.outputs]),
        "joint_rate_rad_s": np.array([o.joint_rate_rad_s for o in trace.outputs]),
        "load": np.array([(ld.force_x_n, ld.force_y_n, ld.moment_nm) for ld in trace.loads]),
        "applied_pw_us": np.array(trace.applied_pw_us),
        "applied_f_hz": np.array(trace.applied_f_hz),
    }
    assert np.array_equal(cols["t_ns"], [round(k * 1e9 / rate_hz) for k in range(n)])
    worst = {k: float(np.max(np.abs(cols[k] - v))) for k, v in expected.items()}
    return stats, n, worst, expected["applied_pw_us"]
