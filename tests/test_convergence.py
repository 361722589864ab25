"""The integrator's convergence criterion (docs/INTEGRATOR.md, fes_sim/convergence.py) on short
runs: the default scheme and step against the same scheme at 1/8 of the step, every joint angle
within 0.05 deg and every study metric within 0.1 %; the criterion's arithmetic; the step fitted
to the tick and the delay line; determinism of the default."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fes_plant_node.integrator import DEFAULT_SCHEME, DEFAULT_STEP_S, Integrator, default_integrator, step_for_tick
from fes_sim import convergence as cv
from fes_sim.cases import run_case

#: Long enough for seat-off and most of the rise (the study's runs are 5 s; the table covers those).
SHORT_S = 2.5


@pytest.mark.parametrize("strategy, individual", [("none", "paper"), ("open_loop", "paper"), ("chrelms", "paper"),
                                                  ("pdmr", "paper"), ("pdmr", "other")])
def test_the_default_scheme_is_within_the_bounds_of_its_eighth_step_reference(strategy, individual):
    row = cv.compare(strategy, individual, Integrator(DEFAULT_SCHEME, DEFAULT_STEP_S), SHORT_S)
    assert row["angle_dev_deg"] <= cv.ANGLE_TOL_DEG, row
    assert row["worst_metric_rel"] <= cv.METRIC_RTOL, row
    assert row["passes"]


def test_a_coarse_low_order_scheme_fails_the_same_criterion():
    """The criterion can fail: the midpoint rule at 5 ms misses it (the table: 1 run of 8 passes)."""
    row = cv.compare("pdmr", "paper", Integrator("rk2", 0.005), SHORT_S)
    assert not row["passes"]
    assert row["angle_dev_deg"] > cv.ANGLE_TOL_DEG or row["worst_metric_rel"] > cv.METRIC_RTOL


def _result(metrics: dict, extra: dict | None = None) -> dict:
    return {"metrics": {"strategy": "x", "realtime_factor": 1.0, **metrics}, "extra": extra or {}}


def test_metric_deviation_is_relative_with_the_unit_floor():
    ref = _result({"arm_impulse_ns": 500.0, "seat_off_s": 1.2, "cop_violation_s": 0.0,
                   "final_angles_deg": {"knee": 0.2}, "stood_up": True, "upright_reached_s": None},
                  {"early_window_s": [1.4, 2.0]})
    got = _result({"arm_impulse_ns": 500.4, "seat_off_s": 1.21, "cop_violation_s": 0.0,
                   "final_angles_deg": {"knee": 0.2005}, "stood_up": True, "upright_reached_s": None,
                   "realtime_factor": 99.0}, {"early_window_s": [1.4, 2.0]})
    dev = cv.metric_deviations(got, ref)
    assert "realtime_factor" not in dev and "strategy" not in dev
    assert dev["arm_impulse_ns"] == pytest.approx(0.4 / 500.0)          # relative to |reference|
    assert dev["seat_off_s"] == pytest.approx(0.01 / 1.2)                # one tick later: fails 0.1 %
    assert dev["final_angles_deg.knee"] == pytest.approx(0.0005 / 1.0)   # below the 1 deg floor
    assert dev["cop_violation_s"] == 0.0 and dev["upright_reached_s"] == 0.0
    assert dev["early_window_s.0"] == 0.0
    flipped = cv.metric_deviations(_result({"stood_up": False, "upright_reached_s": 2.0}),
                                   _result({"stood_up": True, "upright_reached_s": None}))
    assert flipped == {"stood_up": math.inf, "upright_reached_s": math.inf}


def test_cheapest_passing_takes_the_fewest_right_hand_sides_that_pass_every_run():
    rows = [{"scheme": "rk4", "step_s": 0.005, "passes": True}, {"scheme": "rk4", "step_s": 0.005, "passes": False},
            {"scheme": "rk3", "step_s": 0.0025, "passes": True}, {"scheme": "rk4", "step_s": 0.001, "passes": True}]
    assert cv.cheapest_passing(rows) == ("rk3", 0.0025)        # 1,200 rhs/s; rk4 5 ms (800) failed once
    assert cv.cheapest_passing([{"scheme": "rk2", "step_s": 0.005, "passes": False}]) is None


@pytest.mark.parametrize("tick_s, want_s", [(0.01, 0.0025), (0.02, 0.0025), (0.004, 0.001), (0.001, 0.001),
                                            (0.005, 0.0025)])
def test_the_step_divides_the_tick_and_the_25_ms_delay(tick_s, want_s):
    step = step_for_tick(tick_s, 0.025)
    assert step == pytest.approx(want_s, abs=1e-12)
    for span in (tick_s, 0.025):
        assert abs(round(span / step) * step - span) < 1e-12
    assert default_integrator(tick_s, 0.025) == Integrator(DEFAULT_SCHEME, step)


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, 1e-7 * 3.3])
def test_a_tick_off_the_microsecond_grid_is_refused(bad):
    with pytest.raises(ValueError, match="tick_s"):
        step_for_tick(bad, 0.025)


def test_the_default_run_is_deterministic():
    a, b = (run_case({"id": "d", "strategy": "pdmr", "duration_s": 1.5, "keep_angles": True}) for _ in range(2))
    assert np.asarray(a["joint_angle_deg"]).tobytes() == np.asarray(b["joint_angle_deg"]).tobytes()
    assert cv.metric_deviations(a, b) == dict.fromkeys(cv.metric_deviations(a, b), 0.0)
