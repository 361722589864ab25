"""Bad input gets a clear error naming the field and value; divergence stops with when/where."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.params import ActivationParams, MuscleGroupParams, PlantParams, SegmentParams
from fes_plant_node.plant import Plant, SimulationDiverged

ZERO = np.zeros(5)


@pytest.fixture(scope="module")
def plant():
    return Plant()


@pytest.mark.parametrize("pw, match", [
    ([math.nan, 0, 0, 0, 0], r"pulse_width_us\[0\].*nan"),
    ([0, math.inf, 0, 0, 0], r"pulse_width_us\[1\].*inf"),
    ([0, 0, -5.0, 0, 0], r"pulse_width_us\[2\].*-5.0"),
    ([0, 0, 0, 0], r"pulse_width_us needs 5 channel values"),
])
def test_bad_pulse_widths(plant, pw, match):
    with pytest.raises(ValueError, match=match):
        plant.step(pw, ZERO, ShoulderLoad(), 0.01)


@pytest.mark.parametrize("f, match", [
    ([0, 0, 0, -1.0, 0], r"frequency_hz\[3\].*-1.0"),
    ([0, 0, 0, 0, 120.0], r"frequency_hz\[4\].*< 100"),
    ([0] * 6, r"frequency_hz needs 5"),
])
def test_bad_frequencies(plant, f, match):
    with pytest.raises(ValueError, match=match):
        plant.step(ZERO, f, ShoulderLoad(), 0.01)


def test_bad_shoulder_load_and_duration(plant):
    with pytest.raises(ValueError, match=r"ShoulderLoad.force_y_n must be finite"):
        ShoulderLoad(0.0, math.nan, 0.0)
    with pytest.raises(ValueError, match=r"duration_s = 0.0105"):
        plant.step(ZERO, ZERO, ShoulderLoad(), 0.0105)
    with pytest.raises(ValueError, match=r"dt_s must be in"):
        Plant(dt_s=0.02)
    with pytest.raises(ValueError, match=r"t_delay_s = 0.025 s must be a non-negative multiple of dt_s = 0.002"):
        Plant(dt_s=0.002)                       # the delay line holds T_del / dt whole steps
    with pytest.raises(ValueError, match=r"scheme must be one of"):
        Plant(scheme="euler")


@pytest.mark.parametrize("make, match", [
    (lambda: SegmentParams(mass_kg=(3.5, -10.0, 23.7)), r"SegmentParams.mass_kg must be > 0"),
    (lambda: SegmentParams(length_m=(0.45, 0.0, 0.8)), r"SegmentParams.length_m must be > 0"),
    (lambda: MuscleGroupParams(-0.04, 18, 0, 1850, 0.146, 0.165, 0.4, 0.73), r"t_ca_s must be > 0"),
    (lambda: ActivationParams(t_rec_s=math.nan), r"t_rec_s must be finite"),
    (lambda: ActivationParams(d_thr_us=500.0), r"d_sat_us .* must exceed d_thr_us"),
    (lambda: PlantParams(force_scale=-0.45), r"force_scale"),
])
def test_non_physical_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_divergence_reports_time_and_state():
    plant = Plant()
    plant.step(ZERO, ZERO, ShoulderLoad(), 0.05)
    with pytest.raises(SimulationDiverged, match=r"diverged at t = 0\.0[5-6]\d* s.*theta = \["):
        plant.step(ZERO, ZERO, ShoulderLoad(0.0, 0.0, 1e7), 0.01)
    assert np.all(np.isfinite(plant.state))      # the last good state is kept, never NaN
