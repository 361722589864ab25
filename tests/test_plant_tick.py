"""The plant's compiled tick against its plain evaluations (the oracles of its shortcuts):

* joints a muscle group does not span are skipped (layout.MA_SPANS): bit-identical to the dense
  evaluation of every (group, joint) term;
* the channel drive (A1), (A2), (A4) is recomputed only when the delayed input changes: one
  tick of n internal steps is bit-identical to n ticks of one step (which recompute it every
  step), for every scheme;
* an output record is one read-only copy, unchanged by later steps.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node import layout as L
from fes_plant_node.integrator import DEFAULT_SCHEME, DEFAULT_STEP_S
from fes_plant_node.plant import Plant, PlantOutput

PATTERN_US = np.array((250.0, 300.0, 150.0, 250.0, 150.0))


def _inputs(k: int) -> tuple[np.ndarray, np.ndarray, ShoulderLoad]:
    """A pattern that changes every tick (ramps, channels switching off) and a varying load."""
    pw = PATTERN_US * ((k % 7) / 6.0)
    fr = np.where(pw > 0, 20.0 + k % 3 * 5.0, 0.0)
    return pw, fr, ShoulderLoad(10.0 - 0.1 * k, 250.0 - 1.5 * k, 2.0)


def _record_bytes(out: PlantOutput) -> bytes:
    return (out.state.tobytes() + out.aux.tobytes() + out.applied_pulse_width_us.tobytes()
            + out.applied_frequency_hz.tobytes())


def test_skipping_unspanned_joints_is_bit_identical_to_the_dense_evaluation():
    sparse, dense = Plant(), Plant()
    assert not sparse._ma[:, :, L.MA_SPANS].all()          # the default table does skip terms
    dense._ma[:, :, L.MA_SPANS] = 1.0                       # every term evaluated (its arm may be 0)
    for k in range(150):
        outs = [p.step(*_inputs(k), 0.01) for p in (sparse, dense)]
        assert _record_bytes(outs[0]) == _record_bytes(outs[1]), f"tick {k}"


@pytest.mark.parametrize("scheme, dt_s", [(DEFAULT_SCHEME, DEFAULT_STEP_S), ("rk4", 0.001), ("rk2", 0.00125)])
def test_one_tick_of_n_steps_equals_n_ticks_of_one_step(scheme, dt_s):
    whole, single = Plant(dt_s=dt_s, scheme=scheme), Plant(dt_s=dt_s, scheme=scheme)
    n = round(0.01 / dt_s)
    for k in range(150):
        pw, fr, load = _inputs(k)
        out = whole.step(pw, fr, load, 0.01)
        for _ in range(n):
            ref = single.step(pw, fr, load, dt_s)
        assert _record_bytes(out) == _record_bytes(ref), f"tick {k}"
        assert whole._anchor.tobytes() == single._anchor.tobytes()


def test_output_records_are_read_only_copies():
    plant = Plant()
    first = plant.step(*_inputs(3), 0.01)
    kept = _record_bytes(first)
    plant.step(*_inputs(4), 0.01)
    assert _record_bytes(first) == kept
    for a in (first.state, first.aux, first.applied_pulse_width_us, first.applied_frequency_hz):
        assert not a.flags.writeable
    assert plant.state.flags.writeable and plant.state.tobytes() != first.state.tobytes()


def test_shoulder_state_is_the_chain_point_and_its_velocity():
    plant = Plant()
    for k in range(60):
        out = plant.step(*_inputs(k), 0.01)
    th, om, (l1, l2, l3) = out.theta_rad, out.theta_dot_rad_s, out.chain_m
    s = out.shoulder_state
    assert s.x_m == l1 * math.sin(th[0]) + l2 * math.sin(th[1]) + l3 * math.sin(th[2])
    assert s.y_m == l1 * math.cos(th[0]) + l2 * math.cos(th[1]) + l3 * math.cos(th[2])
    assert s.x_dot_m_s == l1 * math.cos(th[0]) * om[0] + l2 * math.cos(th[1]) * om[1] + l3 * math.cos(th[2]) * om[2]
    assert s.y_dot_m_s == -(l1 * math.sin(th[0]) * om[0] + l2 * math.sin(th[1]) * om[1]
                            + l3 * math.sin(th[2]) * om[2])
    assert (s.trunk_rad, s.trunk_dot_rad_s) == (th[2], om[2])
    assert (out.shoulder_m, out.shoulder_velocity_m_s) == ((s.x_m, s.y_m), (s.x_dot_m_s, s.y_dot_m_s))


@pytest.mark.parametrize("scheme, dt_s", [(DEFAULT_SCHEME, DEFAULT_STEP_S), ("rk4", 0.001)])
def test_hold_is_bit_identical_to_step_ticks(scheme, dt_s):
    """Plant.hold (the ticks in one compiled call) against its oracle, step() per tick."""
    held, stepped = Plant(dt_s=dt_s, scheme=scheme), Plant(dt_s=dt_s, scheme=scheme)
    fr = np.full(5, 30.0)
    load = ShoulderLoad(5.0, 200.0, 1.0)
    for pattern in (PATTERN_US, PATTERN_US * 0.5, np.zeros(5)):   # three holds, the delay line across them
        rows = held.hold(pattern, fr, load, 0.01, 60)
        refs = [stepped.step(pattern, fr, load, 0.01) for _ in range(60)]
        assert rows.shape == (60, refs[0].state.size + refs[0].aux.size + 10) and not rows.flags.writeable
        assert rows.tobytes() == b"".join(_record_bytes(r) for r in refs)
        assert held.t_s == stepped.t_s and held.state.tobytes() == stepped.state.tobytes()
    assert _record_bytes(held.output()) == _record_bytes(stepped.output())


def test_hold_refuses_what_step_refuses():
    plant = Plant()
    with pytest.raises(ValueError, match=r"frequency_hz\[1\] must be finite, >= 0 and < 100"):
        plant.hold(PATTERN_US, np.array([30.0, 100.0, 30.0, 30.0, 30.0]), ShoulderLoad(), 0.01, 5)
    with pytest.raises(ValueError, match="n_ticks must be an int >= 0"):
        plant.hold(PATTERN_US, np.full(5, 30.0), ShoulderLoad(), 0.01, -1)
    assert plant.t_s == 0.0 and plant.hold(PATTERN_US, np.full(5, 30.0), ShoulderLoad(), 0.01, 0).shape[0] == 0
