"""Closed-loop behaviour of the in-process runner (paper Figs. 4, 5, 7, 8)."""
from __future__ import annotations

import numpy as np
import pytest

from fes_controller_node.strategies import make_strategy
from fes_sim.metrics import RunArrays, compute_metrics
from fes_sim.runner import RunConfig, run


def metrics_of(name: str, **kw) -> dict:
    trace = run(make_strategy(name, **kw), RunConfig(5.0, 100.0))
    return compute_metrics(RunArrays.from_trace(trace), name)


@pytest.fixture(scope="module")
def arm_only():
    return metrics_of("none")


def test_arm_only_stands_with_flexed_knee_and_tracks_the_reference(arm_only):
    assert arm_only["stood_up"]
    assert arm_only["final_angles_deg"]["knee"] > 20.0          # Fig. 5: knee clearly flexed
    assert arm_only["shoulder_tracking_rms_m"] < 0.08            # Fig. 4: follows the reference
    assert arm_only["legs_body_weight_fraction_standing"] < 0.5  # the arms carry most of it


def test_pdmr_stands_aligned_with_little_arm_force(arm_only):
    m = metrics_of("pdmr")
    f = m["final_angles_deg"]
    assert m["stood_up"] and f["knee"] < 10.0 and abs(f["hip"]) < 15.0 and abs(f["ankle"]) < 15.0
    assert m["legs_body_weight_fraction_standing"] > 0.9
    assert m["arm_force_mean_standing_n"] < 0.3 * arm_only["arm_force_mean_standing_n"]


def test_chrelms_deficit_stands_extended_on_its_legs_with_smooth_stimulation(arm_only):
    """Issue 21's "what it must show" for the default (deficit) CHRELMS: knee <= 5 deg, legs
    >= 90 %, standing arm force <= 30 % of arm-only's, no channel stepping more than 100 us
    per tick over the last second, co-contraction not above PDMR's."""
    m, pdmr = metrics_of("chrelms"), metrics_of("pdmr")
    assert m["stood_up"] and m["final_angles_deg"]["knee"] <= 5.0
    assert m["legs_body_weight_fraction_standing"] >= 0.9
    assert m["arm_force_mean_standing_n"] <= 0.3 * arm_only["arm_force_mean_standing_n"]
    assert m["pw_step_max_standing_us"] <= 100.0
    assert m["cocontraction_standing"] <= pdmr["cocontraction_standing"]


def test_chrelms_smoothing_is_what_keeps_standing_stimulation_smooth():
    """Without the low-pass on the fed-back activations the LP jumps between vertices."""
    assert metrics_of("chrelms", estimate_lowpass_s=0.0)["pw_step_max_standing_us"] > 100.0


def test_chrelms_proportional_shares_the_load_with_the_arms(arm_only):
    m = metrics_of("chrelms", structure="proportional")
    assert m["stood_up"]
    assert m["arm_force_mean_standing_n"] < arm_only["arm_force_mean_standing_n"]
    assert m["final_angles_deg"]["knee"] < arm_only["final_angles_deg"]["knee"]
    assert 0.4 < m["legs_body_weight_fraction_standing"] < 0.8         # shared, not carried


def test_run_is_deterministic():
    def record():
        trace = run(make_strategy("pdmr"), RunConfig(1.5, 100.0))
        return b"".join(o.state.tobytes() for o in trace.outputs) + np.array(trace.applied_pw_us).tobytes()
    assert record() == record()


@pytest.mark.parametrize("kw, match", [
    (dict(duration_s=0.0), "duration_s must be > 0"),
    (dict(rate_hz=-5.0), "rate_hz must be > 0"),
    (dict(rate_hz=300.0), "whole number"),
])
def test_bad_run_config(kw, match):
    with pytest.raises(ValueError, match=match):
        RunConfig(**kw)


def test_unknown_strategy():
    with pytest.raises(ValueError, match="unknown strategy 'foo'"):
        make_strategy("foo")
