"""The compiled controller tick (fes_controller_node/kernels.py) against its Python oracle
(inverse.py, closed_loop.py with compiled=False): bit-identical answers, tick by tick and over a
closed-loop run."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fes_controller_node.closed_loop import Chrelms, Pdmr
from fes_controller_node.strategies import make_strategy
from fes_controller_node.strategy import Measurement
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.integrator import DEFAULT_SCHEME, DEFAULT_STEP_S
from fes_sim import bench
from fes_sim.metrics import RunArrays, compute_metrics
from fes_sim.runner import RunConfig, run

# a physiological range of states: joint angles [rad] (ankle, knee, hip), rates [rad/s], loads
ANGLES = st.tuples(st.floats(-0.4, 0.4), st.floats(0.0, 1.8), st.floats(-1.8, 0.3))
RATES = st.tuples(*[st.floats(-3.0, 3.0)] * 3)
LOADS = st.builds(ShoulderLoad, st.floats(-150.0, 150.0), st.floats(0.0, 400.0), st.floats(-30.0, 30.0))
TICKS = st.lists(st.tuples(ANGLES, RATES, LOADS), min_size=1, max_size=4)   # calcium history

STRATEGIES = {
    "pdmr": lambda compiled: Pdmr(compiled=compiled),
    "pdmr_hold": lambda compiled: Pdmr(compiled=compiled, hold_when_standing=True, standing_hip_fraction=0.5),
    "chrelms": lambda compiled: Chrelms(compiled=compiled),
    "chrelms_integrator": lambda compiled: Chrelms(compiled=compiled, h="integrator"),
    "chrelms_lowpass": lambda compiled: Chrelms(compiled=compiled, h="lowpass", loop_gain=1.5),
    "chrelms_estimate_unfiltered": lambda compiled: Chrelms(compiled=compiled, estimate_lowpass_s=0.0),
    "chrelms_proportional": lambda compiled: Chrelms(compiled=compiled, structure="proportional"),
}


def as_bytes(value) -> bytes:
    return np.asarray(value, dtype=float).tobytes()


def assert_same_answer(fast, slow) -> None:
    """Pulse widths, frequencies and every debug entry equal to the last bit."""
    assert as_bytes(fast.pulse_width_us) == as_bytes(slow.pulse_width_us)
    assert as_bytes(fast.frequency_hz) == as_bytes(slow.frequency_hz)
    assert list(fast.debug) == list(slow.debug)
    for key, value in slow.debug.items():
        assert as_bytes(fast.debug[key]) == as_bytes(value), key


@pytest.mark.parametrize("name", sorted(STRATEGIES))
@settings(max_examples=40, deadline=None)
@given(ticks=TICKS)
def test_compiled_tick_is_bit_identical_to_the_python_oracle(name, ticks):
    fast, slow = STRATEGIES[name](True), STRATEGIES[name](False)
    for k, (phi, phid, load) in enumerate(ticks):
        m = Measurement(0.01 * k, phi, phid, load)
        assert_same_answer(fast.command(m), slow.command(m))
    assert as_bytes(fast.model.calcium.state) == as_bytes(slow.model.calcium.state)
    if isinstance(fast, Pdmr):
        assert fast.standing == slow.standing
    else:
        assert as_bytes(fast.integral_nm) == as_bytes(slow.integral_nm)
        assert as_bytes(fast.activation_estimate) == as_bytes(slow.activation_estimate)


def test_the_compiled_tick_is_the_default_and_the_oracle_a_flag():
    assert make_strategy("pdmr").compiled is not None
    assert make_strategy("chrelms").compiled is not None
    assert make_strategy("pdmr", compiled=False).compiled is None


@pytest.mark.parametrize("compiled", [True, False])
def test_lp_input_error_is_the_python_lps(compiled):
    """An ankle angle far outside the body's range overflows (A12) to inf: both paths raise the
    LP's ValueError naming the field."""
    m = Measurement(0.0, (-1000.0, 1.0, -0.5), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="required_moment_nm must be finite"):
        Pdmr(compiled=compiled).command(m)


@pytest.mark.parametrize("name, options", [("pdmr", {}), ("chrelms", {}), ("chrelms", {"structure": "proportional"})])
def test_closed_loop_with_the_compiled_tick_equals_the_python_one(name, options):
    traces = [run(make_strategy(name, compiled=c, **options), RunConfig(5.0, 100.0)) for c in (True, False)]
    fast, slow = (b"".join(o.state.tobytes() for o in t.outputs) + np.array(t.applied_pw_us).tobytes()
                  for t in traces)
    assert fast == slow
    metrics = [compute_metrics(RunArrays.from_trace(t), name) for t in traces]
    for m in metrics:
        del m["realtime_factor"]                       # wall clock, the one thing that differs
    assert json.dumps(metrics[0], sort_keys=True, default=str) == json.dumps(metrics[1], sort_keys=True, default=str)


def test_bench_loop_reports_rates_and_controller_times(capsys):
    """`fes-bench loop`: the default integrator beside the old one (RK4 at 1 ms), in one call."""
    assert bench.main(["loop", "--strategy", "pdmr", "--duration", "0.1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["benchmark"] == "loop" and result["strategy"] == "pdmr" and result["controller"] == "compiled"
    assert (result["new"]["scheme"], result["new"]["internal_step_s"]) == (DEFAULT_SCHEME, DEFAULT_STEP_S)
    assert (result["python"]["scheme"], result["python"]["internal_step_s"]) == (DEFAULT_SCHEME, DEFAULT_STEP_S)
    assert (result["old"]["scheme"], result["old"]["internal_step_s"]) == ("rk4", 0.001)
    assert [result[k]["loop"] for k in ("new", "python", "old")] == ["compiled", "python", "python"]
    for r in (result["new"], result["python"], result["old"]):
        assert r["ticks"] == 10 and r["simulated_s"] == pytest.approx(0.1)
        assert r["realtime_factor"] > 0
    assert result["new"]["controller_us"] is None            # no Python call per tick to time
    for r in (result["python"], result["old"]):
        c = r["controller_us"]
        assert set(c) == {"mean", "p50", "p99"} and 0 < c["p50"] <= c["p99"]
    assert result["speedup"] == pytest.approx(result["new"]["realtime_factor"] / result["old"]["realtime_factor"])
    assert result["compiled_over_python"] == pytest.approx(result["new"]["realtime_factor"]
                                                           / result["python"]["realtime_factor"])


def test_bench_plant_reports_the_run_and_one_right_hand_side(capsys):
    """`fes-bench plant`: per integrator the run's rate, the tick, what one right-hand side costs
    and how many a tick takes (no speed asserted: the figures must belong together)."""
    assert bench.main(["plant", "--duration", "0.1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key, steps_per_tick, rhs_per_step in (("new", 4, 3), ("old", 10, 4)):
        r = result[key]
        assert r["ticks"] == 10 and r["simulated_s"] == pytest.approx(0.1)
        assert r["realtime_factor"] == pytest.approx(r["simulated_s"] / r["wall_s"])
        assert r["rhs_per_tick"] == steps_per_tick * rhs_per_step + 1      # + the output record's
        assert r["tick_us"] == pytest.approx(r["wall_s"] / 10 * 1e6)
        assert r["dynamics_us"] == pytest.approx(r["rhs_per_tick"] * r["rhs_us"])
        assert r["rhs_only_realtime_factor"] == pytest.approx(0.01 / (r["rhs_per_tick"] * r["rhs_us"] * 1e-6))
        assert r["dynamics_cpu_us"] == pytest.approx(r["rhs_per_tick"] * r["rhs_cpu_us"])
        assert r["tick_cpu_us"] == pytest.approx(r["cpu_s"] / 10 * 1e6)
        assert r["hold"]["cpu_realtime_factor"] > 0 and r["hold"]["tick_cpu_us"] > 0
    assert result["new"]["internal_step_s"] == DEFAULT_STEP_S and result["old"]["internal_step_s"] == 0.001


def test_rhs_seconds_leaves_the_plant_as_it_was():
    from fes_plant_node.plant import Plant

    plant = Plant()
    plant.step(np.full(5, 200.0), np.full(5, 30.0), ShoulderLoad(0.0, 100.0, 0.0), 0.05)
    before, out = plant.state, plant.output()
    assert plant.rhs_seconds(100) > 0 and plant.rhs_seconds(100, repeat=3) > 0
    assert np.array_equal(plant.state, before) and np.array_equal(plant.output().aux, out.aux)
    with pytest.raises(ValueError, match="n and repeat must be >= 1"):
        plant.rhs_seconds(0)
    with pytest.raises(ValueError, match="n and repeat must be >= 1"):
        plant.rhs_seconds(10, repeat=0)
