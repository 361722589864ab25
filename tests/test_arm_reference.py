"""Reference trajectories of the arm model (MODEL.md "Voluntary arm support")."""
from __future__ import annotations

import math

from hypothesis import given, strategies as st
import numpy as np
import pytest

from arm_model_node.reference import (CSV_COLUMNS, DEFAULT_SAMPLE_CSV, MinJerkReference,
                                      ReferenceParams, TabulatedReference, load_reference_csv,
                                      min_jerk, write_default_sample, write_reference_csv)

P = ReferenceParams()
SEGMENT_ENDS_SHOULDER = (P.lean_start_s, P.lean_end_s, P.rise_start_s, P.rise_end_s)
SEGMENT_ENDS_TRUNK = (P.lean_start_s, P.lean_end_s, P.trunk_return_start_s,
                      P.trunk_return_end_s)


def sample(reference, t):
    return np.array([reference.desired(float(ti)) for ti in t])


# ---- min-jerk ------------------------------------------------------------------------------

def test_min_jerk_ends_and_midpoint():
    assert min_jerk(0.3, 0.3, 1.2) == (0.0, 0.0)
    assert min_jerk(1.2, 0.3, 1.2) == (1.0, 0.0)
    assert min_jerk(-5.0, 0.3, 1.2) == (0.0, 0.0)
    assert min_jerk(9.0, 0.3, 1.2) == (1.0, 0.0)
    s, s_dot = min_jerk(0.75, 0.3, 1.2)
    assert s == pytest.approx(0.5)
    assert s_dot == pytest.approx(1.875 / 0.9)  # peak rate 15/8 / duration


@given(st.floats(0.0, 1.5))
def test_min_jerk_rate_is_derivative(t):
    h = 1e-6
    s_plus, _ = min_jerk(t + h, 0.3, 1.2)
    s_minus, _ = min_jerk(t - h, 0.3, 1.2)
    assert min_jerk(t, 0.3, 1.2)[1] == pytest.approx((s_plus - s_minus) / (2 * h), abs=1e-5)


# ---- default synthetic reference -----------------------------------------------------------

def test_default_starts_seated_at_rest_and_ends_standing():
    ref = MinJerkReference()
    for t in (-1.0, 0.0, P.lean_start_s):
        assert ref.desired(t) == pytest.approx((P.seated_hip_x_m, P.seated_hip_y_m + 0.50, 0.0, 0.0, 0.0, 0.0))
    for t in (P.trunk_return_end_s, 3.5, 100.0):
        assert ref.desired(t) == pytest.approx((0.0, 1.45, 0.0, 0.0, 0.0, 0.0))


def test_seated_hip_is_the_feet_back_pose_and_lean_within_hip_flexion_limit():
    # MODEL.md (revised): shank 20 deg forward (docs/POSE.md), thigh horizontal; the reference's
    # 90 deg + lean stays below the 125 deg the achieved flexion (6-7 deg more) is judged on
    assert (P.seated_hip_x_m, P.seated_hip_y_m) == pytest.approx(
        (0.45 * math.sin(math.radians(20)) - 0.50, 0.45 * math.cos(math.radians(20))))
    assert 90.0 + math.degrees(P.lean_angle_rad) <= 125.0 + 1e-9


def test_lean_pose_is_the_lean_angle_with_hip_fixed():
    d = MinJerkReference().desired(P.lean_end_s)
    lean = P.lean_angle_rad
    assert d.trunk_rad == pytest.approx(lean)
    expected = (P.seated_hip_x_m + 0.5 * math.sin(lean), P.seated_hip_y_m + 0.5 * math.cos(lean))
    assert (d.x_m, d.y_m) == pytest.approx(expected)


def test_from_initial_pose_starts_exactly_there():
    hip_x, hip_y, trunk = -0.497, 0.4352, 0.021
    ref = MinJerkReference.from_initial_pose(hip_x, hip_y, trunk)
    expected = (hip_x + 0.5 * math.sin(trunk), hip_y + 0.5 * math.cos(trunk), trunk, 0, 0, 0)
    assert ref.desired(0.0) == pytest.approx(expected, abs=1e-15)
    assert ref.desired(P.lean_start_s) == pytest.approx(expected, abs=1e-15)
    assert ref.desired(10.0) == pytest.approx((0.0, 1.45, 0.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("lean_path", ["arc", "line"])
def test_continuous_with_rates_the_derivative_of_positions(lean_path):
    ref = MinJerkReference(ReferenceParams(lean_path=lean_path))
    dt = 1e-4
    t = np.arange(0.0, 3.5, dt)
    d = sample(ref, t)
    pose, rates = d[:, :3], d[:, 3:]
    assert np.max(np.abs(np.diff(pose, axis=0))) < 2.0 * dt  # no jumps (rates < 2 m/s, rad/s)
    assert np.max(np.abs(np.diff(rates, axis=0))) < 0.01  # rates continuous too
    numeric = (pose[2:] - pose[:-2]) / (2 * dt)
    np.testing.assert_allclose(rates[1:-1], numeric, atol=1e-6)


def test_zero_rates_at_segment_ends():
    ref = MinJerkReference()
    for t in SEGMENT_ENDS_SHOULDER:
        d = ref.desired(t)
        assert (d.x_dot_m_s, d.y_dot_m_s) == (0.0, 0.0), t
    for t in SEGMENT_ENDS_TRUNK:
        assert ref.desired(t).trunk_dot_rad_s == 0.0, t


def test_lean_arc_keeps_shoulder_at_l_sh_from_hip_and_line_is_straight():
    t = np.linspace(P.lean_start_s, P.lean_end_s, 50)
    arc = sample(MinJerkReference(), t)
    np.testing.assert_allclose(np.hypot(arc[:, 0] - P.seated_hip_x_m, arc[:, 1] - P.seated_hip_y_m), 0.50,
                               atol=1e-12)
    line = sample(MinJerkReference(ReferenceParams(lean_path="line")), t)
    start, end = line[0, :2], line[-1, :2]
    chord = end - start
    cross = (line[:, 0] - start[0]) * chord[1] - (line[:, 1] - start[1]) * chord[0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-12)


@pytest.mark.parametrize("kwargs, field", [
    ({"lean_end_s": 0.3}, "lean_end_s"),
    ({"rise_start_s": 1.0}, "rise_start_s"),
    ({"rise_end_s": 1.2}, "rise_end_s"),
    ({"trunk_return_start_s": 1.1}, "trunk_return_start_s"),
    ({"trunk_return_end_s": 1.4}, "trunk_return_end_s"),
    ({"l_sh_m": 0.0}, "l_sh_m"),
    ({"lean_angle_rad": math.nan}, "lean_angle_rad"),
    ({"seated_hip_x_m": math.inf}, "seated_hip_x_m"),
    ({"lean_path": "spline"}, "lean_path"),
])
def test_reference_params_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ReferenceParams(**kwargs)


# ---- tabulated / CSV -----------------------------------------------------------------------

def test_csv_round_trip(tmp_path):
    ref = MinJerkReference()
    path = tmp_path / "ref.csv"
    write_reference_csv(ref, path, end_s=3.5, step_s=0.01)
    loaded = load_reference_csv(path)
    assert len(loaded.t_s) == 351
    t = np.array(loaded.t_s)
    np.testing.assert_allclose(sample(loaded, t)[:, :3], sample(ref, t)[:, :3], atol=1e-9)
    mid = t[:-1] + 0.005  # between samples: linear interpolation of a smooth curve
    np.testing.assert_allclose(sample(loaded, mid)[:, :3], sample(ref, mid)[:, :3], atol=1e-4)
    np.testing.assert_allclose(sample(loaded, mid)[:, 3:], sample(ref, mid)[:, 3:], atol=0.02)


def test_tabulated_holds_ends_with_zero_rates():
    ref = TabulatedReference([0.0, 1.0, 3.0], [0.0, 1.0, 2.0], [1.0, 1.0, 1.0], [0.0, 0.5, 0.0])
    assert ref.desired(-1.0) == (0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    assert ref.desired(5.0) == (2.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    d = ref.desired(0.5)
    assert (d.x_m, d.y_m, d.trunk_rad) == pytest.approx((0.5, 1.0, 0.25))
    # numpy.gradient: one-sided 1 at t=0; second-order non-uniform (1*2 + 3*1) / (1*2*3) at t=1
    assert d.x_dot_m_s == pytest.approx(0.5 * (1.0 + 5.0 / 6.0))


def test_column_order_free_and_extra_columns_ignored(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("trunk_inclination_rad, note ,t_s,shoulder_y_m,shoulder_x_m\n"
                    "0.1,a,0,0.9,-0.5\n\n0.2,b,1,1.0,-0.4\n")
    d = load_reference_csv(path).desired(0.5)
    assert (d.x_m, d.y_m, d.trunk_rad) == pytest.approx((-0.45, 0.95, 0.15))


def test_sample_csv_is_the_default_reference(tmp_path):
    path = tmp_path / "sample.csv"
    write_default_sample(path)
    assert path.read_text() == DEFAULT_SAMPLE_CSV.read_text()


HEADER = ",".join(CSV_COLUMNS) + "\n"


@pytest.mark.parametrize("text, match", [
    ("", "empty"),
    ("t_s,shoulder_x_m,shoulder_y_m\n0,0,0\n1,0,0\n",
     r"missing column\(s\) \['trunk_inclination_rad'\]"),
    (HEADER.replace("\n", ",t_s\n") + "0,0,0,0,0\n1,0,0,0,1\n", "duplicated column"),
    (HEADER + "0,0,0,0\n", "at least 2 samples"),
    (HEADER, "at least 2 samples"),
    (HEADER + "0,0,0,0\n1,0,0\n", "line 3: 3 fields"),
    (HEADER + "0,0,0,0\n1,abc,0,0\n", "line 3: shoulder_x_m = 'abc' is not a number"),
    (HEADER + "0,0,0,0\n1,0,nan,0\n", "line 3: shoulder_y_m must be finite"),
    (HEADER + "0,0,0,inf\n1,0,0,0\n", "line 2: trunk_inclination_rad must be finite"),
    (HEADER + "0,0,0,0\n1,0,0,0\n0.5,0,0,0\n", "strictly increasing: .*line 4 has t_s=0.5"),
    (HEADER + "0,0,0,0\n0,0,0,0\n", "strictly increasing: .*line 3 has t_s=0.0"),
])
def test_bad_csv(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_reference_csv(path)


def test_tabulated_rejects_unequal_lengths():
    with pytest.raises(ValueError, match="equal lengths"):
        TabulatedReference([0.0, 1.0], [0.0, 1.0], [0.0], [0.0, 1.0])
