"""Ramps of the SafetyGate: watchdog ramp down, ramp up on start and resume, rate of rise."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from fes_msgs_py.stimulation import StimulationCommand
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.ramps import RampParams, ramped_down, rise_limited
from fes_stimulator.safety import SafetyGate

MS = 1_000_000
F30 = (30.0,) * 5
I60 = (60.0,) * 5


def pw_cmd(pw: float, stamp_ns: int) -> StimulationCommand:
    return StimulationCommand((pw,) * 5, F30, I60, stamp_ns)


def drive(gate: SafetyGate, pw: float, t0_ms: int, t1_ms: int, step_ms: int = 10) -> list[float]:
    """Valid commands of pulse width pw every step_ms from t0 to t1 (stamp = receive time)."""
    return [gate.submit(pw_cmd(pw, t * MS), t * MS).output.pulse_width_us[0] for t in range(t0_ms, t1_ms, step_ms)]


def test_ramp_params_validated():
    for kw in (dict(ramp_down_s=0.0), dict(ramp_up_s=-1.0), dict(rise_rate_max_us_per_s=math.nan)):
        with pytest.raises(ValueError, match=next(iter(kw))):
            RampParams(**kw)


def test_a_clock_run_backwards_never_raises_the_ramp_down():
    """The ramp is timed by the driver's node clock, on sim time the /clock it hears: a clock
    stepped back (a second /clock publisher, a replay) holds the ramp's level; it never rises."""
    gate = SafetyGate(watchdog_s=0.1, ramps=RampParams(ramp_down_s=0.5, ramp_up_s=0.1))
    gate.reset(0)
    drive(gate, 400.0, 0, 200)
    trip_ms = 190 + 100
    clock_ms = [trip_ms, trip_ms + 200, trip_ms + 100, trip_ms - 300, trip_ms + 300, trip_ms + 250, trip_ms + 500]
    out = [gate.tick(t * MS) for t in clock_ms]
    levels = [o.pulse_width_us[0] for o in out if o is not None]
    assert levels == pytest.approx([400.0, 240.0, 240.0, 240.0, 160.0, 160.0, 0.0])   # 400 us x (1 - elapsed / 0.5 s)
    assert gate.output.is_zero()


def test_start_ramps_up_at_pulse_width_max_per_ramp_up_s():
    gate = SafetyGate(ramps=RampParams(ramp_up_s=0.1))
    gate.reset(0)
    out = drive(gate, 500.0, 0, 150)
    # 500 us / 0.1 s = 5000 us/s = 50 us per 10-ms tick, from 0 at the first command
    assert out[:11] == pytest.approx([50.0 * k for k in range(11)])
    assert out[10:] == [500.0] * 5


def test_watchdog_ramps_down_linearly_over_ramp_down_s():
    gate = SafetyGate(watchdog_s=0.1, ramps=RampParams(ramp_down_s=0.5, ramp_up_s=0.1))
    gate.reset(0)
    assert drive(gate, 400.0, 0, 200)[-1] == 400.0            # up and steady
    last_ms = 190
    trip_ms = last_ms + 100
    steps = []
    for t in range(last_ms + 20, trip_ms + 700, 20):          # the driver ticks every 20 ms
        out = gate.tick(t * MS)
        steps.append((t, None if out is None else out.pulse_width_us[0]))
    before = [pw for t, pw in steps if t < trip_ms]
    assert before == [None] * len(before)                       # no output change before the trip
    ramp = [(t, pw) for t, pw in steps if t >= trip_ms and pw is not None]
    for t, pw in ramp:                                          # linear from 400 us to 0 over 0.5 s
        assert pw == pytest.approx(max(0.0, 400.0 * (1 - (t - trip_ms) / 500.0)), abs=1e-9)
    assert ramp[-1] == (trip_ms + 500, 0.0)                     # zero exactly ramp_down_s after the trip
    assert all(pw is None for t, pw in steps if t > trip_ms + 500)
    assert gate.status().watchdog_trips == 1 and gate.output.is_zero()


def test_estop_is_immediate_even_during_a_ramp_down():
    gate = SafetyGate(watchdog_s=0.1, ramps=RampParams(ramp_down_s=0.5, ramp_up_s=0.1))
    gate.reset(0)
    drive(gate, 400.0, 0, 200)
    gate.tick(300 * MS)
    assert gate.tick(400 * MS).pulse_width_us[0] == pytest.approx(312.0)   # ramp from the 290-ms deadline
    z = gate.set_estop(True, 401 * MS)
    assert z is not None and z.is_zero() and gate.tick(420 * MS) is None and gate.output.is_zero()


def test_recovery_during_ramp_down_continues_from_the_ramp_without_a_drop():
    gate = SafetyGate(watchdog_s=0.1, ramps=RampParams(ramp_down_s=0.5, ramp_up_s=0.1))
    gate.reset(0)
    drive(gate, 400.0, 0, 200)
    gate.tick(290 * MS)                                          # trip at 290 ms
    assert gate.tick(390 * MS).pulse_width_us[0] == pytest.approx(320.0)
    out = drive(gate, 400.0, 400, 430)                           # the controller is back
    assert out[0] == pytest.approx(312.0)                        # where the ramp was at 400 ms
    assert out[1:] == pytest.approx([362.0, 400.0])              # then up at 5000 us/s (50 us / 10 ms)
    assert not gate.status().watchdog_tripped


def test_default_rise_limit_passes_a_full_step_per_10_ms_but_limits_it_at_250_hz():
    gate2 = SafetyGate(ramps=RampParams())
    gate2.reset(0)
    drive(gate2, 0.0, 0, 200)
    assert gate2.submit(pw_cmd(500.0, 200 * MS), 200 * MS).output.pulse_width_us[0] == 500.0   # 10 ms: 500 us
    gate3 = SafetyGate(ramps=RampParams())
    gate3.reset(0)
    drive(gate3, 0.0, 0, 200, step_ms=4)
    out = gate3.submit(pw_cmd(500.0, 200 * MS), 200 * MS).output.pulse_width_us[0]
    assert out == pytest.approx(200.0)                           # 4 ms at 50000 us/s
    assert gate3.status().rise_limited == 1


def test_rise_below_the_device_floor_is_zero_not_a_sub_floor_pulse():
    assert rise_limited((100.0,), (0.0,), 0.001, 5000.0, 20.0) == (0.0,)    # 5 us < 20 us floor
    assert rise_limited((100.0,), (0.0,), 0.005, 5000.0, 20.0) == (25.0,)
    assert ramped_down((100.0,), 0.45, 0.5, 20.0) == (0.0,)                 # 10 us < floor
    assert ramped_down((100.0,), 0.25, 0.5, 20.0) == (50.0,)


pulse = st.floats(0.0, 500.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(pulse, st.integers(1, 40)), min_size=1, max_size=60),
       st.sampled_from([DeviceLimits(), DeviceLimits.rehastim2()]))
def test_output_never_above_command_and_never_rises_faster_than_allowed(seq, limits):
    ramps = RampParams(ramp_up_s=0.2, rise_rate_max_us_per_s=20000.0)
    gate = SafetyGate(limits, watchdog_s=0.05, ramps=ramps)
    gate.reset(0)
    t, last_t = 0, 0
    for pw, dt_ms in seq:
        t += dt_ms * MS
        if 0 < pw < limits.pulse_width_min_nonzero_us:
            pw = 0.0
        prev = gate.output.pulse_width_us[0]
        r = gate.submit(pw_cmd(pw, t), t)
        out = r.output.pulse_width_us[0]
        if r.accepted and not r.deferred:
            assert out <= pw + 1e-9
            if out > prev:
                assert out - prev <= ramps.rise_rate_max_us_per_s * (t - last_t) / 1e9 + 1e-6
            last_t = t
