"""The study's per-run figures behind the new claims (fes_sim.cases early_rising,
knee_deficit_figures, ankle_after_buckle) and the stance metrics of fes_sim.metrics, on
constructed runs whose answers are known."""
from __future__ import annotations

import numpy as np
import pytest

from fes_sim.buckle_scan import ranges, row
from fes_sim.metrics import RunArrays, compute_metrics
from fes_sim.cases import ankle_after_buckle, early_rising, knee_deficit_figures

T = np.round(np.arange(0.0, 4.0, 0.01), 10)
HBW = 400.0                      # half body weight [N]


def arrays(phi_deg: np.ndarray, seat_off_s: float = 1.0, **extra) -> RunArrays:
    n = T.size
    seated = T < seat_off_s
    return RunArrays(t_s=T, joint_angle_rad=np.radians(phi_deg), hip_y_m=np.where(seated, 0.4, 0.95),
                     upright_hip_y_m=0.95, seat_force_y_n=np.where(seated, 100.0, 0.0),
                     ground_force_y_n=np.where(T < 2.5, 100.0, 400.0), shoulder_force_y_n=np.full(n, 50.0),
                     shoulder_xy_m=np.zeros((n, 2)), desired_xy_m=np.zeros((n, 2)), cop_ok=T < 3.0,
                     half_body_weight_n=HBW, wall_s=1.0, **extra)


def rising_metrics(upright_s: float = 3.0, buckle_s: float | None = None) -> dict:
    return {"seat_off_s": 1.0, "upright_reached_s": upright_s, "knee_buckle_rising_s": buckle_s}


def test_early_rising_sees_a_constant_ankle_and_synchronous_hip_and_knee():
    phi = np.zeros((T.size, 3))
    u = np.clip((T - 1.0) / 2.0, 0.0, 1.0)         # rising from 1 s to 3 s
    s = u * u * (3 - 2 * u)                         # smooth start and stop
    phi[:, 1] = 90.0 * (1 - s)                      # knee extends 90 -> 0
    phi[:, 2] = -90.0 * (1 - s)                     # hip extends with it
    phi[:, 0] = 1.0 * np.sin(7 * T)                 # ankle within +-1 deg
    e = early_rising(arrays(phi), rising_metrics())
    assert e["early_window_s"] == [1.0, 2.0]
    assert e["early_ankle_range_deg"] <= 2.0 + 1e-9
    assert e["early_knee_extension_deg"] == pytest.approx(45.0, abs=0.5)
    assert e["early_hip_extension_deg"] == pytest.approx(45.0, abs=0.5) and e["early_sync"] > 0.99
    assert e["legs_fraction_early"] == pytest.approx(100.0 / HBW)
    assert e["legs_grf_fraction_early"] is None                    # no F_x: no |GRF|
    phi[:, 2] = -90.0 + 20.0 * np.sin(12 * T)                      # the hip swings instead
    assert early_rising(arrays(phi), rising_metrics())["early_sync"] < 0.5
    assert early_rising(arrays(phi), {"seat_off_s": None, "upright_reached_s": None})["early_sync"] is None


def test_knee_deficit_turning_positive_and_the_slight_flexion_after_it():
    phi = np.zeros((T.size, 3))
    phi[:, 1] = np.where(T < 2.0, 10.0, 10.0 + 3.0 * np.sin(np.clip(T - 2.0, 0, 0.25) * 2 * np.pi))  # +3 deg
    deficit = np.zeros((T.size, 3))
    deficit[:, 1] = np.where(T < 2.0, -20.0, 5.0)                  # [N m], + flexion from 2.0 s
    f = knee_deficit_figures(arrays(phi, moment_deficit_nm=deficit), rising_metrics())
    assert f["knee_deficit_positive_s"] == pytest.approx(2.0)
    assert f["knee_flexion_after_deficit_deg"] == pytest.approx(3.0, abs=0.01)
    never = knee_deficit_figures(arrays(phi, moment_deficit_nm=-np.abs(deficit) - 1), rising_metrics())
    assert never["knee_deficit_positive_s"] is None
    assert knee_deficit_figures(arrays(phi), rising_metrics())["knee_deficit_positive_s"] is None   # PDMR


def test_ankle_back_towards_dorsiflexion_around_the_buckle():
    phi = np.zeros((T.size, 3))
    phi[:, 1] = np.interp(T, [1.0, 2.0, 2.3, 3.0], [60.0, 5.0, 25.0, 2.0])     # buckle 20 deg at 2.3 s
    phi[:, 0] = np.interp(T, [1.0, 2.0, 2.4, 3.0], [10.0, 12.0, 8.0, 6.0])      # ankle from 12 deg at the onset
    a = ankle_after_buckle(arrays(phi), rising_metrics(buckle_s=2.3))
    assert a["ankle_dorsiflexion_after_buckle_deg"] == pytest.approx(12.0 - (8.0 - 2.0 / 3.0), abs=0.01)  # to 2.6 s
    assert ankle_after_buckle(arrays(phi), rising_metrics())["ankle_dorsiflexion_after_buckle_deg"] is None


def test_stance_metrics_cop_after_seat_off_grf_magnitude_steps_and_cocontraction():
    n = T.size
    pw = np.zeros((n, 5))
    pw[:, 1] = 300.0                                               # quadriceps
    pw[:, 2] = np.where(np.arange(n) % 2 == 0, 100.0, 250.0)       # hamstrings stepping 150 us per tick
    pw[:, 3] = 200.0                                               # triceps surae, tibialis off
    m = compute_metrics(arrays(np.zeros((n, 3)), ground_force_x_n=np.full(n, 300.0),
                               applied_pulse_width_us=pw), "x")
    assert m["cop_outside_after_seat_off_s"] == pytest.approx(1.0)    # from 3.0 s to 4.0 s
    assert m["legs_grf_fraction_standing"] == pytest.approx(500.0 / HBW)   # |(300, 400)| = 500 N
    assert m["pw_step_max_standing_us"] == pytest.approx(150.0)
    assert m["cocontraction_standing"] == pytest.approx(175.0 / 500.0)     # min(300, 100 | 250), mean 175


def test_buckle_scan_rows_and_ranges():
    p = {"pdmr_buckle": 1}
    m = lambda buckle, up: {"knee_buckle_rising_deg": buckle, "knee_buckle_rising_s": 2.0,  # noqa: E731
                            "upright_reached_s": up, "stood_up": True}
    rows = [row(p, m(3.0, 3.1), m(0.5, 2.5)), row(p, m(12.0, 3.4), m(1.0, 2.6)), row(p, m(7.0, None), m(1.0, 2.6))]
    assert rows[0]["delay_s"] == pytest.approx(0.6) and rows[2]["delay_s"] is None
    r = ranges(rows)
    assert r["buckle_deg"] == [3.0, 12.0] and r["delay_s"] == pytest.approx([0.6, 0.8])
    assert r["points_never_upright"] == 1
