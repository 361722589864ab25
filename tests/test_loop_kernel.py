"""The compiled run (fes_sim.loop_kernel, fes_sim.compiled_run) against its oracle, the Python loop
of fes_sim.runner (run(..., compiled=False)): the same bits in every array of the trace and in
the strategy's state after the run; the pieces (arm model, safety gate) against their Python
classes; and the fall-back to the Python loop whenever the kernel stops."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from arm_model_node import kernels as arm_kernels
from arm_model_node.arm import ArmModel, ArmParams
from arm_model_node.reference import DesiredShoulder
from fes_controller_node.closed_loop import Chrelms, Pdmr
from fes_controller_node.strategies import make_strategy
from fes_controller_node.strategy import Measurement, OpenLoop, OpenLoopParams
from fes_msgs_py.shoulder import ShoulderState
from fes_msgs_py.stimulation import stimulation_command
from fes_plant_node.integrator import Integrator
from fes_plant_node.params import PlantParams
from fes_plant_node.patients import other_individual
from fes_sim import compiled_run, loop_kernel
from fes_sim.cases import perturbed
from fes_sim.runner import TRACE_DEBUG_KEYS, RunConfig, run
from fes_sim import gate_kernel
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.safety import SafetyGate

ARRAYS = ("commanded_pw_us", "applied_pw_us", "applied_f_hz", "desired", "load_array")
RECORD = ("state", "aux", "out_pw_us", "out_f_hz")


def assert_same_run(a, b) -> None:
    """Every array of two traces byte for byte (the plant's records, the tick times, the loads,
    desired shoulder, commands, gate outputs, the strategy's debug entries)."""
    assert a.n == b.n
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.tobytes() == y.tobytes(), name
    for name in RECORD:
        assert a._array(name).tobytes() == b._array(name).tobytes(), name
    assert a._t_s[:a.n].tobytes() == b._t_s[:b.n].tobytes()
    for key in TRACE_DEBUG_KEYS:
        x, y = a.debug_series(key), b.debug_series(key)
        assert (x is None) == (y is None), key
        assert x is None or x.tobytes() == y.tobytes(), key
    assert a.gate_rejected == b.gate_rejected


def strategy_state(s) -> bytes:
    """The state a strategy carries from tick to tick, as bytes."""
    parts = []
    if isinstance(s, (Pdmr, Chrelms)):
        parts.append(s.model.calcium.state.tobytes())
    if isinstance(s, Pdmr):
        parts.append(bytes([s.standing]))
    if isinstance(s, Chrelms):
        parts += [s.integral_nm.tobytes(), s.activation_estimate.tobytes()]
    return b"".join(parts)


CASES = {
    "none": (lambda: make_strategy("none"), {}),
    "open_loop": (lambda: make_strategy("open_loop"), {}),
    "pdmr": (lambda: make_strategy("pdmr"), {}),
    "pdmr_hold": (lambda: make_strategy("pdmr", hold_when_standing=True), {}),
    "chrelms": (lambda: make_strategy("chrelms"), {}),
    "chrelms_integrator": (lambda: make_strategy("chrelms", h="integrator"), {}),
    "chrelms_lowpass_proportional": (lambda: make_strategy("chrelms", h="lowpass", structure="proportional",
                                                           loop_gain=0.8), {}),
    "pdmr_other_individual_50hz": (lambda: make_strategy("pdmr", rate_hz=50.0, plant_params=other_individual()),
                                   {"plant_params": other_individual(), "config": RunConfig(3.0, 50.0)}),
    "chrelms_inverse_errors": (lambda: make_strategy("chrelms", plant_params=perturbed(PlantParams(), 0.3, 4)), {}),
    "pdmr_plain_arm_rk4": (lambda: make_strategy("pdmr"), {"arm_params": ArmParams(velocity_input="plain"),
                                                          "integrator": Integrator("rk4", 0.001)}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_compiled_run_equals_the_python_loop_bit_for_bit(case):
    make, kwargs = CASES[case]
    kwargs = dict(kwargs)
    config = kwargs.pop("config", RunConfig(4.0, 100.0))
    fast, slow = make(), make()
    a = run(fast, config, **kwargs)
    b = run(slow, config, compiled=False, **kwargs)
    assert (a.loop, a.compiled_stop, b.loop) == ("compiled", "", "python")
    assert_same_run(a, b)
    assert strategy_state(fast) == strategy_state(slow)
    assert np.max(np.abs(a.applied_pw_us)) > 0 or case == "none"       # the run stimulated


def test_pdmr_standing_latch_after_the_compiled_run_is_the_python_loops():
    fast, slow = make_strategy("pdmr", hold_when_standing=True), make_strategy("pdmr", hold_when_standing=True)
    run(fast, RunConfig(5.0))
    run(slow, RunConfig(5.0), compiled=False)
    assert fast.standing is slow.standing is True


@settings(max_examples=8, deadline=None)
@given(start=st.floats(0.0, 2.0), ramp=st.sampled_from([0.0, 0.3, 1.1]), freq=st.sampled_from([20.0, 30.0, 50.0]),
       pw=st.tuples(*[st.sampled_from([0.0, 120.0, 333.3, 500.0])] * 5), rate=st.sampled_from([50.0, 100.0, 125.0]))
def test_open_loop_patterns_compiled_equal_python(start, ramp, freq, pw, rate):
    params = OpenLoopParams(start_s=start, ramp_s=ramp, pulse_width_us=pw, frequency_hz=freq)
    config = RunConfig(2.5, rate)
    a, b = run(OpenLoop(params), config), run(OpenLoop(params), config, compiled=False)
    assert a.loop == "compiled"
    assert_same_run(a, b)


def test_a_command_the_gate_rejects_runs_the_python_loop_from_the_start():
    """60 Hz is above the device's 50 Hz: the gate rejects the pattern once it is on; the kernel
    stops there and the Python loop (hold, watchdog, ramp down) makes the whole trace."""
    params = OpenLoopParams(start_s=0.5, ramp_s=0.2, frequency_hz=60.0)
    a = run(OpenLoop(params), RunConfig(2.0))
    b = run(OpenLoop(params), RunConfig(2.0), compiled=False)
    assert a.loop == "python"
    assert a.compiled_stop == "tick 51: the safety gate would reject the command"
    assert a.gate_rejected == b.gate_rejected == 149                # ticks 51..199
    assert not np.any(a.applied_pw_us)                               # nothing reached the plant
    assert_same_run(a, b)


def stop_kernel_at(monkeypatch, tick: int, reason: int) -> None:
    """The kernel runs to `tick`, then answers that it stopped there for `reason` (STOP_*)."""
    real = loop_kernel.run_ticks

    def stopping(k0, k1, *args):
        done = real(k0, min(k1, tick), *args)
        args[-1][0] = reason
        return tick if done < 0 else done

    monkeypatch.setattr(compiled_run.K, "run_ticks", stopping)


def test_a_stopped_kernel_leaves_the_strategy_as_the_python_loop_would(monkeypatch):
    """The kernel stopped half-way (after mutating the strategy's calcium state): the run starts
    again from the strategy's state before it, so trace and state are the Python loop's."""
    stop_kernel_at(monkeypatch, 150, loop_kernel.STOP_PLANT)
    fast, slow = make_strategy("chrelms", h="integrator"), make_strategy("chrelms", h="integrator")
    a = run(fast, RunConfig(3.0))
    b = run(slow, RunConfig(3.0), compiled=False)
    assert a.compiled_stop == "tick 150: the plant refused its input or diverged"
    assert_same_run(a, b)
    assert strategy_state(fast) == strategy_state(slow)


def test_a_sensor_model_or_a_strategy_outside_the_kernel_runs_the_python_loop():
    class Wrapped:
        name, uses_handle_load = "pdmr", False

        def __init__(self) -> None:
            self.inner = make_strategy("pdmr")

        def command(self, m):
            return self.inner.command(m)

    assert run(make_strategy("pdmr"), RunConfig(0.2), sensor=lambda m: m).loop == "python"   # not NoisySensor
    assert run(Wrapped(), RunConfig(0.2)).loop == "python"
    assert run(make_strategy("pdmr", compiled=False), RunConfig(0.2)).loop == "python"


def test_progress_is_reported_every_simulated_second_and_changes_nothing():
    calls = []
    a = run(make_strategy("pdmr"), RunConfig(2.5), progress=lambda k, n: calls.append((k, n)))
    assert calls == [(100, 250), (200, 250), (250, 250)]
    assert_same_run(a, run(make_strategy("pdmr"), RunConfig(2.5)))


STATES = st.tuples(st.floats(-1.0, 1.0), st.floats(0.2, 1.6), st.floats(-1.0, 1.5),
                   *[st.floats(-5.0, 5.0)] * 3)
DESIRED = st.tuples(st.floats(-1.0, 1.0), st.floats(0.2, 1.6), st.floats(-1.0, 1.5), *[st.floats(-3.0, 3.0)] * 3)


@settings(max_examples=200, deadline=None)
@given(state=STATES, desired=DESIRED, plain=st.booleans())
def test_the_arm_kernel_gives_the_arm_models_load(state, desired, plain):
    arm = ArmModel(ArmParams(velocity_input="plain" if plain else "deviation_rate"))
    ctl, is_plain, table, half, n = arm_kernels.packed(arm)
    load = np.empty(3)
    assert arm_kernels.arm_load(np.array(state), np.array(desired), ctl, is_plain, table, half, n, load)

    class Fixed:
        def desired(self, t_s):
            return DesiredShoulder(*desired)

    arm.reference = Fixed()
    want = arm.load(0.0, ShoulderState(*state))
    assert load.tobytes() == np.array([want.force_x_n, want.force_y_n, want.moment_nm]).tobytes()


def test_the_arm_kernel_refuses_a_nan_input_as_the_arm_model_does():
    arm = ArmModel()
    args = arm_kernels.packed(arm)
    assert not arm_kernels.arm_load(np.array([math.nan, 1.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(6), *args, np.empty(3))
    assert not arm_kernels.shoulder_state(np.array([math.inf, 0, 0, 0, 0, 0.0]), np.ones(3), np.empty(6))


PULSE = st.sampled_from([0.0, 10.0, 20.0, 150.0, 499.0, 500.0])       # 10 us: refused with the 20-us floor
FREQ = st.sampled_from([0.0, 1.0, 30.0, 50.0])
BAD_PULSE, BAD_FREQ = (500.5, -1.0, math.nan), (0.5, 60.0, math.inf)
# (pw, f, stamp gap [ns], corruption: index < 5 a bad pulse width there, < 10 a bad frequency, else none)
COMMANDS = st.lists(st.tuples(st.tuples(*[PULSE] * 5), st.tuples(*[FREQ] * 5), st.integers(0, 40_000_000),
                              st.integers(0, 59), st.integers(0, 2)), min_size=1, max_size=16)


@settings(max_examples=300, deadline=None)
@given(commands=COMMANDS, floor=st.sampled_from([0.0, 20.0]))
def test_the_gate_kernel_passes_what_the_safety_gate_passes_and_nothing_it_rejects(commands, floor):
    """Commands at rising stamps: until the first one the gate rejects, the kernel's output is
    the gate's, bit for bit (ramp up, rate of rise, floor); at that one the kernel answers False
    and changes nothing."""
    gate = SafetyGate(DeviceLimits(pulse_width_min_nonzero_us=floor))
    lim, st_ = gate_kernel.packed(gate), np.zeros(gate_kernel.N_ST, dtype=np.int64)
    out_pw, out_f = np.zeros(5), np.zeros(5)
    stamp = 0
    for pw, f, gap, bad, which in commands:
        pw, f = list(pw), list(f)
        if bad < 5:
            pw[bad] = BAD_PULSE[which]
        elif bad < 10:
            f[bad - 5] = BAD_FREQ[which]
        stamp += gap
        before = (out_pw.copy(), out_f.copy(), st_.copy())
        passed = gate_kernel.gate_pass(np.array(pw), np.array(f), stamp, lim, st_, out_pw, out_f)
        verdict = gate.submit(stimulation_command(pw, f, stamp), stamp)
        assert passed == verdict.accepted
        if not passed:
            for x, y in zip(before, (out_pw, out_f, st_)):
                assert x.tobytes() == y.tobytes()
            return
        assert out_pw.tobytes() == np.array(verdict.output.pulse_width_us).tobytes()
        assert out_f.tobytes() == np.array(verdict.output.frequency_hz).tobytes()


def test_the_gate_kernel_limits_the_rise_as_the_gate_does():
    """A step to 500 us: 5,000 us/s during the 0.1-s ramp up (50 us per 10 ms), then the 50,000-us/s
    rate of rise; the outputs are the gate's."""
    gate = SafetyGate()
    lim, st_ = gate_kernel.packed(gate), np.zeros(gate_kernel.N_ST, dtype=np.int64)
    out_pw, out_f, got = np.zeros(5), np.zeros(5), []
    for k in range(14):
        stamp = k * 10_000_000
        assert gate_kernel.gate_pass(np.full(5, 500.0), np.full(5, 30.0), stamp, lim, st_, out_pw, out_f)
        assert out_pw.tolist() == list(gate.submit(stimulation_command([500.0] * 5, [30.0] * 5, stamp),
                                                   stamp).output.pulse_width_us)
        got.append(out_pw[0])
    assert got == pytest.approx([0, 50, 100, 150, 200, 250, 300, 350, 400, 450, 500, 500, 500, 500])


def test_the_gate_kernel_refuses_a_gate_it_does_not_cover():
    with pytest.raises(ValueError, match="update period"):
        gate_kernel.packed(SafetyGate(DeviceLimits.rehastim2()))
    assert compiled_run.covered(make_strategy("pdmr"), ArmModel(), SafetyGate(DeviceLimits.rehastim2())) is None


def test_the_measurement_the_kernel_builds_is_the_plants_joint_convention():
    """A run's first command answers the seated measurement (joint angles from the segment state,
    fes_msgs_py/joints.py): PDMR asked directly with it gives the trace's first command."""
    trace = run(make_strategy("pdmr"), RunConfig(0.05))
    out = trace.outputs[0]
    m = Measurement(0.0, out.joint_angle_tuple_rad, out.joint_rate_tuple_rad_s, trace.loads[0])
    first = make_strategy("pdmr").command(m)
    assert trace.commanded_pw_us[0].tobytes() == np.asarray(first.pulse_width_us, float).tobytes()


def test_the_compiled_runs_trace_holds_what_the_python_loops_holds():
    """The kernel writes the trace's own arrays (no record copies kept beside them): the same
    arrays, shapes and bytes as the Python loop's Trace (1.1 kB per tick, memory sized by the run)."""
    def held(trace) -> dict[str, tuple]:
        arrays = {**trace._arrays, "t_s": trace._t_s, "load": trace._load, "desired": trace._desired,
                  **{f"debug {k}": v for k, v in trace._debug.items()}}
        return {k: (v.shape, v.dtype) for k, v in arrays.items()}

    a = run(make_strategy("pdmr"), RunConfig(1.0))
    b = run(make_strategy("pdmr"), RunConfig(1.0), compiled=False)
    assert held(a) == held(b)
    assert sum(v.nbytes for v in a._arrays.values()) == sum(v.nbytes for v in b._arrays.values())


@pytest.mark.parametrize("name, filter_hz", [("pdmr", None), ("chrelms", 8.0), ("open_loop", None)])
def test_the_studys_sensor_noise_runs_compiled_with_the_python_loops_bits(name, filter_hz):
    """NoisySensor (1 deg, 10 % handle loads, seeded): the kernel draws the same numbers in the same
    order and measures what the per-tick calls measure; the sensor ends in the same state."""
    from fes_sim.sensor_noise import NoisySensor

    fast, slow = (NoisySensor(1.0, 0.1, seed=7, rate_filter_hz=filter_hz) for _ in range(2))
    a = run(make_strategy(name), RunConfig(3.0), sensor=fast)
    b = run(make_strategy(name), RunConfig(3.0), sensor=slow, compiled=False)
    assert (a.loop, b.loop) == ("compiled", "python")
    assert_same_run(a, b)
    assert fast.previous.tobytes() == slow.previous.tobytes() and fast.rate.tobytes() == slow.rate.tobytes()
    assert fast.rng.bit_generator.state == slow.rng.bit_generator.state
    quiet = run(make_strategy(name), RunConfig(3.0))
    assert name == "open_loop" or a.commanded_pw_us.tobytes() != quiet.commanded_pw_us.tobytes()   # it measured noise


def test_a_stopped_kernel_leaves_the_sensor_as_the_python_loop_would(monkeypatch):
    """The kernel stops after drawing a whole run's noise: the sensor's generator and state are put
    back, so the Python loop draws from the start again."""
    from fes_sim.sensor_noise import NoisySensor

    stop_kernel_at(monkeypatch, 80, loop_kernel.STOP_GATE)
    fast, slow = NoisySensor(1.0, 0.1, seed=2), NoisySensor(1.0, 0.1, seed=2)
    a = run(make_strategy("pdmr"), RunConfig(2.0), sensor=fast)
    b = run(make_strategy("pdmr"), RunConfig(2.0), sensor=slow, compiled=False)
    assert a.loop == "python" and a.compiled_stop.startswith("tick 80")
    assert_same_run(a, b)
    assert fast.rng.bit_generator.state == slow.rng.bit_generator.state
