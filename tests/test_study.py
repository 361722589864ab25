"""The study's variations and its claim logic (fes_sim/study.py)."""
from __future__ import annotations

import math

import copy

import numpy as np
import pytest

from fes_controller_node.strategy import Measurement
from fes_plant_node.params import PlantParams
from fes_msgs_py.shoulder import ShoulderLoad
from fes_sim.claims import claims, count
from fes_plant_node.patients import other_individual
from fes_sim.cases import NoisySensor, perturbed
from fes_sim.study import NOISE_LEVELS, RATE_FILTER_HZ, ROBUSTNESS_LEVELS

BASE = PlantParams()


@pytest.mark.parametrize("level", ROBUSTNESS_LEVELS)
def test_perturbation_is_seeded_and_bounded(level):
    a, b = perturbed(BASE, level, 7), perturbed(BASE, level, 7)
    assert a == b and perturbed(BASE, level, 8) != a
    ratio = np.array(a.segments.mass_kg) / np.array(BASE.segments.mass_kg)
    fmax = np.array([m.f_max_n for m in a.muscles]) / np.array([m.f_max_n for m in BASE.muscles])
    for r in (ratio, fmax):
        assert np.all(np.abs(r - 1) <= level) and np.any(np.abs(r - 1) > level / 10)
    assert a.segments.length_m == BASE.segments.length_m          # kinematics are measured


def test_other_individual_is_different_and_valid():
    o = other_individual()
    assert o.force_scale == 0.40 and o.segments.mass_kg[2] > BASE.segments.mass_kg[2]
    assert o.seat_height_m == pytest.approx(o.segments.length_m[0] * np.cos(np.radians(o.seat.seated_shank_deg)))


def test_noisy_sensor_is_seeded_and_differentiates_noisy_angles():
    m = Measurement(0.0, (0.0, 0.5, -0.5), (1.0, 1.0, 1.0), ShoulderLoad(10.0, 200.0, 5.0))
    a, b = (NoisySensor(*NOISE_LEVELS[-1], seed=3, rate_filter_hz=RATE_FILTER_HZ),
            NoisySensor(*NOISE_LEVELS[-1], seed=3, rate_filter_hz=RATE_FILTER_HZ))
    first = a(m)
    assert first == b(m) and first.joint_angle_rad != m.joint_angle_rad
    assert first.joint_rate_rad_s == (0.0, 0.0, 0.0)          # the true rates are never used
    rng = np.random.default_rng(3)                              # the sensor's draws, in its order
    angle_noise, load_noise = rng.normal(0.0, math.radians(NOISE_LEVELS[-1][0]), 3), rng.normal(0.0, NOISE_LEVELS[-1][1], 3)
    np.testing.assert_array_equal(first.joint_angle_rad, np.add(m.joint_angle_rad, angle_noise))
    assert (first.handle.force_x_n, first.handle.force_y_n, first.handle.moment_nm) == \
        (10.0 * (1 + load_noise[0]), 200.0 * (1 + load_noise[1]), 5.0 * (1 + load_noise[2]))
    assert first.handle.force_y_n != 200.0
    second = a(Measurement(0.01, m.joint_angle_rad, m.joint_rate_rad_s, m.handle))
    raw = (np.array(second.joint_angle_rad) - np.array(first.joint_angle_rad)) / 0.01
    alpha = np.exp(-2 * np.pi * RATE_FILTER_HZ * 0.01)
    np.testing.assert_allclose(second.joint_rate_rad_s, (1 - alpha) * raw, rtol=1e-12)
    plain = NoisySensor(*NOISE_LEVELS[-1], seed=3)
    plain(m)
    again = plain(Measurement(0.01, m.joint_angle_rad, m.joint_rate_rad_s, m.handle))
    np.testing.assert_allclose(again.joint_rate_rad_s, raw, rtol=1e-12)    # plain backward difference


def _metrics(**over):
    m = {"stood_up": True, "final_angles_deg": {"ankle": 0.0, "knee": 2.0, "hip": 0.0},
         "legs_body_weight_fraction_standing": 0.97, "legs_grf_fraction_standing": 0.97,
         "legs_body_weight_fraction_rising": 0.6, "legs_grf_fraction_rising": 0.62,
         "arm_force_mean_standing_n": 10.0, "arm_force_peak_n": 250.0,
         "knee_buckle_rising_deg": 20.0, "knee_buckle_rising_s": 2.4, "standing_sway_deg": 2.0,
         "upright_reached_s": 3.0, "seat_off_s": 1.3, "arm_impulse_ns": 400.0, "joint_accel_rms_deg_s2": 300.0,
         "cop_outside_after_seat_off_s": 0.2, "com_behind_heel_max_m": 0.1}
    m.update(over)
    return m


EXTRA = {"legs_fraction_paper_window": 0.6, "peak_force_s": 1.3, "arm_force_dip_n": 80.0,
         "saturated_fraction": 0.02, "hyperextension_deg": 0.0, "trunk_error_rms_deg": 3.0,
         "early_window_s": [1.3, 1.6], "early_ankle_range_deg": 2.0, "early_knee_extension_deg": 30.0,
         "early_hip_extension_deg": 25.0, "early_sync": 0.9, "legs_fraction_early": 0.6,
         "legs_grf_fraction_early": 0.6, "knee_deficit_positive_s": None, "knee_flexion_after_deficit_deg": None,
         "ankle_dorsiflexion_after_buckle_deg": 5.0}


def _inputs():
    """Results as the paper describes them: every claim passes."""
    r = {k: _metrics() for k in ("pdmr", "other_pdmr", "pdmr_fmax100", "chrelms_integrator")}
    r["none"] = _metrics(final_angles_deg={"ankle": -15.0, "knee": 35.0, "hip": -24.0},
                         arm_force_mean_standing_n=290.0, arm_force_peak_n=330.0, arm_impulse_ns=1100.0,
                         cop_outside_after_seat_off_s=3.3)
    r["open_loop"] = _metrics(final_angles_deg={"ankle": 15.0, "knee": -3.0, "hip": -22.0}, arm_impulse_ns=900.0,
                              arm_force_mean_standing_n=100.0, cop_outside_after_seat_off_s=3.0,
                              com_behind_heel_max_m=0.2)
    r["chrelms"] = _metrics(arm_force_mean_standing_n=20.0, arm_impulse_ns=500.0, upright_reached_s=1.8,
                            knee_buckle_rising_deg=3.0, arm_force_peak_n=300.0)
    r["other_chrelms"] = dict(r["chrelms"])
    r["pdmr_fmax100"] = _metrics(knee_buckle_rising_deg=1.0)
    rob = {f"{s}_{e}pct": {"success_rate": 1.0, "aligned_rate": 0.9, "arm_force_mean_standing_n": 40.0,
                           "arm_impulse_ns": 600.0 if s == "chrelms" else 500.0}
           for s in ("pdmr", "chrelms") for e in (10, 20, 30)}
    groups = {"robustness": rob,
              "noise": {"pdmr": [{"success_rate": 1.0, "arm_force_mean_standing_n": 80.0, "joint_accel_rms_deg_s2": 320.0}],
                        "chrelms": [{"success_rate": 1.0, "arm_force_mean_standing_n": 15.0,
                                     "joint_accel_rms_deg_s2": 500.0}]}}
    extra = {k: dict(EXTRA) for k in r}
    extra["chrelms"].update(legs_fraction_early=0.3, knee_deficit_positive_s=1.9, knee_flexion_after_deficit_deg=3.0)
    extra["chrelms_integrator"] = dict(EXTRA, saturated_fraction=0.3)
    return r, groups, extra


def test_claims_all_pass_on_paper_like_results():
    out = claims(*_inputs())
    assert all(c["pass"] for c in out), [c["id"] for c in out if not c["pass"]]
    for c in out:
        assert c["paper"] and c["section"] and c["criterion"] and c["kind"] in ("paper", "interpretation")
        assert "reason" not in c and isinstance(c["measured"], dict)
    assert len({c["id"] for c in out}) == len(out)                                 # one claim per finding
    assert {c["id"] for c in out if c["kind"] == "interpretation"} == {"chrelms_peak_arm_force", "pdmr_peak_arm_force"}
    counts = count(out)
    assert counts["paper"][1] >= 20 and counts == {"paper": (counts["paper"][1],) * 2, "interpretation": (2, 2)}


def _alter(r, groups, extra, where: str, key, change: dict) -> None:
    if where == "r":
        r[key].update(change)
        if f"other_{key}" in r:
            r[f"other_{key}"].update(change)              # the other individual moves alike
    elif where == "extra":
        extra[key].update(change)
    else:
        for level in ("10pct", "20pct", "30pct") if key.endswith("*") else (key.split("_", 1)[1],):
            groups["robustness"][f"{key.split('_')[0]}_{level}"].update(change)


@pytest.mark.parametrize("where, key, change, failing", [
    ("r", "none", {"final_angles_deg": {"ankle": 0.0, "knee": 3.0, "hip": 0.0}}, {"arm_only_knee_flexed"}),
    ("r", "chrelms", {"final_angles_deg": {"ankle": -3.0, "knee": 8.0, "hip": -5.0}}, {"chrelms_knee_extended"}),
    ("r", "pdmr", {"final_angles_deg": {"ankle": -3.0, "knee": 12.0, "hip": -5.0}}, {"pdmr_aligned"}),
    ("r", "chrelms", {"legs_body_weight_fraction_standing": 0.6}, {"chrelms_legs_carry_standing"}),
    ("r", "pdmr", {"legs_body_weight_fraction_standing": 0.8}, {"pdmr_legs_carry_standing"}),
    ("extra", "chrelms", {"early_ankle_range_deg": 9.0}, {"chrelms_ankle_constant_early"}),
    ("extra", "chrelms", {"early_sync": 0.2}, {"chrelms_ankle_constant_early"}),
    ("extra", "chrelms", {"legs_fraction_early": 0.55}, {"chrelms_legs_little_early"}),
    ("extra", "pdmr", {"legs_fraction_early": 0.2}, {"pdmr_legs_significant_early"}),
    ("extra", "chrelms", {"knee_flexion_after_deficit_deg": 15.0}, {"chrelms_knee_deficit_positive"}),
    ("extra", "chrelms", {"knee_deficit_positive_s": None}, {"chrelms_knee_deficit_positive"}),
    ("r", "chrelms", {"knee_buckle_rising_deg": 25.0}, {"chrelms_reflexion_less"}),
    ("r", "pdmr", {"legs_body_weight_fraction_rising": 0.45}, {"pdmr_legs_carry_rising"}),
    ("r", "chrelms", {"arm_impulse_ns": 850.0}, {"arm_forces_reduced", "closed_loop_beats_open_loop",
                                                 "robustness_less_effective"}),
    ("r", "pdmr", {"arm_impulse_ns": 550.0}, {"pdmr_reduction_higher", "robustness_less_effective"}),
    ("r", "pdmr", {"knee_buckle_rising_deg": 6.0}, {"pdmr_knee_buckles"}),
    ("extra", "pdmr", {"ankle_dorsiflexion_after_buckle_deg": 0.5}, {"pdmr_ankle_dorsiflexion_after_buckle"}),
    ("r", "pdmr", {"upright_reached_s": 2.5}, {"pdmr_longer_transfer"}),
    ("r", "pdmr_fmax100", {"knee_buckle_rising_deg": 17.0}, {"pdmr_fmax100_no_buckling"}),
    ("extra", "chrelms_integrator", {"saturated_fraction": 0.02}, {"chrelms_integrator_windup"}),
    ("rob", "pdmr_30pct", {"aligned_rate": 0.6}, {"robustness_parameter_errors"}),
    ("rob", "chrelms_30pct", {"arm_impulse_ns": 900.0}, {"robustness_less_effective"}),     # not significant
    ("rob", "chrelms_30pct", {"arm_impulse_ns": 450.0}, {"robustness_less_effective"}),     # not less effective
    ("r", "pdmr", {"cop_outside_after_seat_off_s": 3.5}, {"closed_loop_beats_open_loop"}),
    ("r", "chrelms", {"com_behind_heel_max_m": 0.3}, {"closed_loop_beats_open_loop"}),
    ("r", "chrelms", {"arm_force_peak_n": 330.0}, {"chrelms_peak_arm_force"}),
    ("r", "pdmr", {"arm_force_peak_n": 331.0}, {"pdmr_peak_arm_force"}),
])
def test_each_claim_can_fail_with_a_measured_reason(where, key, change, failing):
    r, groups, extra = copy.deepcopy(_inputs())
    _alter(r, groups, extra, where, key, change)
    out = {c["id"]: c for c in claims(r, groups, extra)}
    assert {k for k, c in out.items() if not c["pass"]} == failing
    for cid in failing:
        assert any(ch.isdigit() for ch in out[cid]["reason"]), out[cid]["reason"]   # built from numbers


def test_other_individual_claim_fails_when_the_other_does_not_stand():
    r, groups, extra = _inputs()
    r["other_pdmr"] = _metrics(stood_up=False)
    out = {c["id"]: c for c in claims(r, groups, extra)}
    assert not out["other_individual_similar"]["pass"] and "does not stand" in out["other_individual_similar"]["reason"]


def test_integrator_claim_is_judged_on_wind_up_not_impulse():
    r, groups, extra = _inputs()
    extra["chrelms_integrator"] = dict(EXTRA)                      # no saturation, no hyperextension
    r["chrelms_integrator"]["arm_impulse_ns"] = 5000.0             # impulse alone does not count
    out = {c["id"]: c for c in claims(r, groups, extra)}
    assert not out["chrelms_integrator_windup"]["pass"]
    extra["chrelms_integrator"] = dict(EXTRA, hyperextension_deg=16.0)
    assert {c["id"]: c for c in claims(r, groups, extra)}["chrelms_integrator_windup"]["pass"]


def test_noise_is_judged_per_strategy_on_its_own_measure():
    """CHRELMS's standing arm force falling under noise does not make it pass or fail; its
    joint-acceleration RMS does.  PDMR's standing arm force does; a failed run always counts."""
    r, groups, extra = _inputs()
    groups["noise"]["chrelms"][-1].update(arm_force_mean_standing_n=2.0, joint_accel_rms_deg_s2=310.0)
    out = {c["id"]: c for c in claims(r, groups, extra)}
    assert not out["noise_degrades_quality"]["pass"] and "chrelms" in out["noise_degrades_quality"]["reason"]
    r, groups, extra = _inputs()
    groups["noise"]["pdmr"][-1].update(arm_force_mean_standing_n=15.0, joint_accel_rms_deg_s2=900.0)
    out = {c["id"]: c for c in claims(r, groups, extra)}
    assert not out["noise_degrades_quality"]["pass"] and "pdmr" in out["noise_degrades_quality"]["reason"]
    groups["noise"]["pdmr"][-1].update(success_rate=2 / 3)
    assert {c["id"]: c for c in claims(r, groups, extra)}["noise_degrades_quality"]["pass"]
