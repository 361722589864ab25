"""The normalised control plane of the arm model (paper Table I, Fig. 3)."""
from __future__ import annotations

import math

from hypothesis import given, strategies as st
import numpy as np
import pytest

from arm_model_node.fuzzy import (DEVIATION_PEAKS, OUTPUT_PEAKS, VELOCITY_PEAKS, ControlPlane,
                                  default_plane, mamdani_centroid, memberships)
from arm_model_node.plots import plot_control_plane

#: Table I written out independently of fuzzy.RULES: rows deviation NB..PB, columns velocity
#: N, Z, P (rules 1..15 in reading order).
TABLE_I = """
PB PB PB
PB PS NS
PS Z  NS
PS NS NB
NB NB NB
"""
OUTPUT_NAMES = ("NB", "NS", "Z", "PS", "PB")

inputs = st.floats(-3.0, 3.0, allow_nan=False)


@pytest.fixture(scope="module")
def plane() -> ControlPlane:
    return default_plane()


@given(st.floats(-2.0, 2.0, allow_nan=False))
def test_memberships_partition_unity_and_peaks(x):
    for peaks in (DEVIATION_PEAKS, VELOCITY_PEAKS):
        degrees = memberships(np.array(x), peaks)
        assert np.all(degrees >= 0.0) and np.all(degrees <= 1.0)
        assert degrees.sum() == pytest.approx(1.0)
        for k, peak in enumerate(peaks):
            assert memberships(np.array(peak), peaks)[k] == 1.0
    assert memberships(np.array(-5.0), DEVIATION_PEAKS)[0] == 1.0  # shoulder saturates
    assert memberships(np.array(5.0), VELOCITY_PEAKS)[-1] == 1.0


def test_rule_peaks_follow_table_i(plane):
    """At crisp inputs one rule fires fully: F = centroid of its output set, scaled."""
    rows = [line.split() for line in TABLE_I.strip().splitlines()]
    for a, e in enumerate(DEVIATION_PEAKS):
        for b, v in enumerate(VELOCITY_PEAKS):
            peak = OUTPUT_PEAKS[OUTPUT_NAMES.index(rows[a][b])]
            expected = math.copysign(1.0, peak) if abs(peak) == 1.0 else peak / plane.raw_peak
            assert plane(e, v) == pytest.approx(expected, abs=1e-12), (rows[a][b], e, v)


def test_raw_peak_and_scaling(plane):
    assert 0.83 < plane.raw_peak < 0.84  # centroid of the outer half-triangle on [-1, 1]
    assert np.max(np.abs(plane.table)) == 1.0


@pytest.mark.parametrize("e, v", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_corners_saturate(plane, e, v):
    assert plane(e, v) == -e
    assert plane(10.0 * e, 1e300 * v) == -e  # beyond the table: clipped to the edge
    assert plane(math.inf * e, -math.inf * v) == -e


def test_zero_at_origin(plane):
    assert plane(0.0, 0.0) == 0.0
    assert abs(plane.direct(0.0, 0.0)) < 1e-12


@given(inputs, inputs)
def test_odd_symmetry(plane, e, v):
    assert plane(-e, -v) == pytest.approx(-plane(e, v), abs=1e-12)


@given(inputs, inputs)
def test_output_within_unit_range(plane, e, v):
    assert -1.0 <= plane(e, v) <= 1.0


def test_lut_equals_direct_mamdani_at_grid_points(plane):
    e, v = np.meshgrid(plane.grid, plane.grid, indexing="ij")
    direct = mamdani_centroid(e, v, plane.output_intervals) / plane.raw_peak
    np.testing.assert_allclose(plane.table, direct, atol=1e-12)
    for i in range(0, plane.grid_intervals + 1, 7):
        for j in range(0, plane.grid_intervals + 1, 3):
            assert plane(plane.grid[i], plane.grid[j]) == pytest.approx(direct[i, j], abs=1e-12)
            assert plane.direct(plane.grid[i], plane.grid[j]) == pytest.approx(direct[i, j],
                                                                               abs=1e-12)


def test_interpolation_close_to_direct_between_grid_points(plane):
    rng = np.random.default_rng(1)
    e, v = rng.uniform(-1, 1, 500), rng.uniform(-1, 1, 500)
    lut = np.array([plane(a, b) for a, b in zip(e, v)])
    direct = mamdani_centroid(e, v, plane.output_intervals) / plane.raw_peak
    error = lut - direct
    assert np.sqrt(np.mean(error ** 2)) < 0.005
    assert np.max(np.abs(error)) < 0.05  # the plane has kinks (max aggregation)


def test_monotone_along_zero_velocity_and_at_rule_peaks(plane):
    zero_v = plane.table[:, plane.grid_intervals // 2]
    assert np.all(np.diff(zero_v) <= 1e-12)
    peak_rows = [round((p + 1) * plane.grid_intervals / 2) for p in DEVIATION_PEAKS]
    assert np.all(np.diff(plane.table[peak_rows, :], axis=0) <= 1e-12)


def test_restoring_sign(plane):
    for e in plane.grid:
        assert np.sign(plane(e, 0.0)) == -np.sign(e)
    quadrant = plane.table[plane.grid >= 0][:, plane.grid >= 0]
    assert np.all(quadrant <= 0.0)


def test_ripple_bounded(plane):
    """Min-max Mamdani is not monotone everywhere: where two rules with the same output set
    overlap (|v| > ~0.1) F rises again with deviation.  Pinned at its known size (0.063)."""
    rise = plane.table - np.minimum.accumulate(plane.table, axis=0)
    assert 0.05 < rise.max() < 0.07


def test_nan_rejected(plane):
    with pytest.raises(ValueError, match="NaN"):
        plane(math.nan, 0.0)
    with pytest.raises(ValueError, match="NaN"):
        plane(0.0, math.nan)


@pytest.mark.parametrize("kwargs", [{"grid_intervals": 3}, {"grid_intervals": 0},
                                    {"output_intervals": 11}, {"output_intervals": 2.0}])
def test_bad_plane_resolution(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        ControlPlane(**kwargs)


def test_plot_control_plane_writes_png(tmp_path, plane):
    path = tmp_path / "plane.png"
    plot_control_plane(path, plane, points=11)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
