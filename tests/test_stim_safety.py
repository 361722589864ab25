"""SafetyGate / DeviceLimits / StimulatorDriver: nothing unsafe is ever output."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from fes_msgs_py.channels import CHANNELS
from fes_stimulator.backend import SimBackend, StimulatorBackend, make_backend
from fes_msgs_py.stimulation import StimulationCommand, structural_problems, zero_command
from fes_stimulator.driver import ERROR, OK, WARN, StimulatorDriver
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.ramps import RampParams
from fes_stimulator.safety import SafetyGate, command_problems

MS = 1_000_000
GOOD = StimulationCommand.from_arrays([200, 300, 0, 100, 50], [30, 30, 0, 20, 50], [60, 80, 0, 40, 130], 0)
#: Ramps too fast to matter: the tests of limits, watchdog and e-stop see each decision at once.
INSTANT = RampParams(ramp_down_s=1e-9, ramp_up_s=1e-9, rise_rate_max_us_per_s=1e7)


def started(gate: SafetyGate, now_ns: int = 0) -> SafetyGate:
    """The gate reset at now_ns and its start ramp consumed by a zero command (one accepted)."""
    gate.reset(now_ns)
    assert gate.submit(zero_command(now_ns), now_ns).accepted
    return gate


def cmd(pw=None, f=None, i=None, stamp=0, channels=CHANNELS):
    return StimulationCommand(tuple(pw if pw is not None else GOOD.pulse_width_us),
                              tuple(f if f is not None else GOOD.frequency_hz),
                              tuple(i if i is not None else GOOD.current_ma), stamp, tuple(channels))


def assert_safe(out: StimulationCommand, limits: DeviceLimits = DeviceLimits()):
    assert out.channels == CHANNELS
    assert not command_problems(out, limits), command_problems(out, limits)


# ------------------------------------------------------------------------------ limits

def test_limits_defaults_and_rehastim2():
    d = DeviceLimits()
    assert (d.pulse_width_max_us, d.current_max_ma, d.frequency_min_hz, d.frequency_max_hz) == (500, 130, 1, 50)
    r = DeviceLimits.rehastim2()
    assert r.pulse_width_min_nonzero_us == 20 and r.min_update_period_s == 0.02
    for kw, match in [(dict(current_max_ma=131.0), "current_max_ma"), (dict(pulse_width_max_us=-1.0), "pulse_width"),
                      (dict(frequency_min_hz=0.0), "frequency_min_hz"), (dict(frequency_max_hz=math.nan), "frequency_max"),
                      (dict(channels=("a",)), "channels")]:
        with pytest.raises(ValueError, match=match):
            DeviceLimits(**kw)


def test_zero_command_is_valid():
    assert not command_problems(zero_command(5), DeviceLimits())
    assert zero_command().is_zero() and not GOOD.is_zero()


# ------------------------------------------------------------------------- rejections

@pytest.mark.parametrize("bad, match", [
    (cmd(pw=[math.nan, 0, 0, 0, 0]), r"pulse_width_us\[gluteal\]: must be finite"),
    (cmd(i=[0, 0, math.inf, 0, 0]), r"current_ma\[hamstrings\]: must be finite"),
    (cmd(pw=[0, -1, 0, 0, 0]), r"pulse_width_us\[quadriceps\]: must be in \[0, 500\]"),
    (cmd(pw=[0, 0, 0, 0, 501]), r"pulse_width_us\[tibialis\].*501"),
    (cmd(i=[0, 0, 0, 130.5, 0]), r"current_ma\[triceps_surae\].*130.5"),
    (cmd(i=[-0.1, 0, 0, 0, 0]), r"current_ma\[gluteal\]"),
    (cmd(f=[0.5, 0, 0, 0, 0]), r"frequency_hz\[gluteal\]: must be 0 \(off\) or in \[1, 50\]"),
    (cmd(f=[0, 51, 0, 0, 0]), r"frequency_hz\[quadriceps\]"),
    (cmd(f=[0, -20, 0, 0, 0]), r"frequency_hz\[quadriceps\]"),
    (cmd(channels=("gluteal", "quadriceps", "hamstrings", "triceps_surae", "deltoid")), r"unknown channel\(s\) \['deltoid'\]"),
    (cmd(channels=CHANNELS[::-1]), r"channels: order must be"),
    (cmd(channels=CHANNELS[:4]), r"missing channel\(s\) \['tibialis'\]"),
    (cmd(pw=[0, 0, 0]), r"pulse_width_us: length must be 5"),
    (cmd(i=[0] * 6), r"current_ma: length must be 5"),
    (cmd(stamp=-1), r"stamp_ns"),
])
def test_gate_rejects_whole_command(bad, match):
    gate = started(SafetyGate(ramps=INSTANT))
    assert not gate.check(bad).accepted
    assert any(__import__("re").search(match, r) for r in gate.check(bad).reasons), gate.check(bad).reasons
    first = gate.submit(GOOD.with_stamp(10 * MS), 10 * MS)
    assert first.accepted
    out = gate.submit(bad, 20 * MS)
    assert not out.accepted and out.reasons
    # hold (default): the last valid command, never a mixture with the bad one
    assert out.output.pulse_width_us == GOOD.pulse_width_us and out.output.current_ma == GOOD.current_ma
    assert_safe(out.output)
    s = gate.status()
    assert (s.accepted, s.rejected) == (2, 1) and s.last_rejection


def test_min_nonzero_pulse_width_rejected_not_raised():
    gate = SafetyGate(DeviceLimits.rehastim2())
    v = gate.check(cmd(pw=[10, 0, 0, 0, 0]))
    assert not v.accepted and "device floor" in v.reasons[0]
    assert gate.check(cmd(pw=[20, 0, 0, 0, 0])).accepted


def test_on_reject_zero():
    gate = started(SafetyGate(on_reject="zero", ramps=INSTANT))
    assert not gate.submit(GOOD.with_stamp(10 * MS), 1).output.is_zero()
    out = gate.submit(cmd(pw=[600] * 5, stamp=5), 1 * MS)
    assert out.output.is_zero() and out.output.stamp_ns == 5


def test_output_stamp_is_command_stamp():
    gate = SafetyGate()
    gate.reset(0)
    assert gate.submit(GOOD.with_stamp(123), 0).output.stamp_ns == 123
    assert gate.submit(cmd(pw=[math.nan] * 5, stamp=456), 1).output.stamp_ns == 456
    assert gate.submit(cmd(stamp=-3), 2).output.stamp_ns == 2  # unusable stamp -> receive time


def test_gate_constructor_validation():
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyGate(watchdog_s=0.0)
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyGate(watchdog_s=math.nan)
    with pytest.raises(ValueError, match="on_reject"):
        SafetyGate(on_reject="clamp")


# ---------------------------------------------------------------------------- watchdog

def test_watchdog_zeroes_after_timeout_and_recovers():
    gate = started(SafetyGate(watchdog_s=0.1, ramps=INSTANT))
    gate.submit(GOOD.with_stamp(10 * MS), 0)    # stamped 10 ms ahead of the clock: feeds to 10 ms
    assert gate.tick(109 * MS) is None and not gate.output.is_zero()
    assert gate.tick(110 * MS) is not None      # trips: the ramp down starts from the output
    z = gate.tick(111 * MS)                     # (INSTANT: over after 1 ns)
    assert z is not None and z.is_zero() and gate.output.is_zero()
    assert gate.tick(150 * MS) is None          # trips once
    s = gate.status()
    assert s.watchdog_tripped and s.watchdog_trips == 1
    # invalid commands do not feed the watchdog, and after expiry 'hold' gives zero
    gate2 = started(SafetyGate(watchdog_s=0.1, ramps=INSTANT))
    gate2.submit(GOOD.with_stamp(10 * MS), 0)
    for k in range(1, 20):
        out = gate2.submit(cmd(pw=[math.nan] * 5, stamp=k * 10 * MS), k * 10 * MS)
        assert out.output.is_zero() == (k * 10 > 110)   # trips at 110 ms, INSTANT ramp over after
    assert gate2.status().watchdog_tripped
    # a valid command clears it; the output ramps up from zero (the next command is through)
    out = gate.submit(GOOD.with_stamp(200 * MS), 200 * MS)
    assert out.accepted and not gate.status().watchdog_tripped and out.output.is_zero()
    assert gate.submit(GOOD.with_stamp(210 * MS), 210 * MS).output.pulse_width_us == GOOD.pulse_width_us


def test_watchdog_fed_up_to_the_stamp_of_a_command_ahead_of_a_lagging_clock():
    """Lockstep under a flood: the driver's sim clock stuck at 480 ms (its /clock samples lost)
    while the commands of ticks 490..580 ms are taken; the next /clock jumps it to 600 ms before
    the 600-ms command: no trip (the commands proved the controller alive up to 580 ms)."""
    gate = started(SafetyGate(watchdog_s=0.1, ramps=INSTANT), 480 * MS)
    for t in range(490, 590, 10):
        assert gate.submit(GOOD.with_stamp(t * MS), 480 * MS).accepted
    assert gate.tick(600 * MS) is None and not gate.status().watchdog_tripped
    assert gate.tick(679 * MS) is None
    assert gate.tick(680 * MS) is not None and gate.status().watchdog_trips == 1   # 580 + 100 ms
    # the credit is one watchdog period at most: a command stamped 500 ms ahead feeds to now + 100 ms
    gate = started(SafetyGate(watchdog_s=0.1, ramps=INSTANT), 0)
    gate.submit(GOOD.with_stamp(500 * MS), 0)
    assert gate.tick(199 * MS) is None
    assert gate.tick(200 * MS) is not None
    # a stamp behind the clock feeds from the clock, as before
    gate = started(SafetyGate(watchdog_s=0.1, ramps=INSTANT), 0)
    gate.submit(GOOD.with_stamp(0), 50 * MS)
    assert gate.tick(149 * MS) is None and gate.tick(150 * MS) is not None


def test_watchdog_counts_from_reset_and_survives_clock_jump_back():
    gate = SafetyGate(watchdog_s=0.1)
    gate.reset(1_000 * MS)
    assert gate.tick(1_050 * MS) is None
    assert gate.tick(1_100 * MS) is not None
    gate.submit(GOOD, 2_000 * MS)
    assert gate.tick(10 * MS) is None  # sim clock restarted: reference restarts
    assert gate.tick(110 * MS) is not None


# ------------------------------------------------------------------------------ estop

def test_estop_latches_until_reset_after_release():
    gate = started(SafetyGate(ramps=INSTANT))
    gate.submit(GOOD.with_stamp(10 * MS), 0)
    z = gate.set_estop(True, 1 * MS)
    assert z is not None and z.is_zero()
    out = gate.submit(GOOD.with_stamp(2 * MS), 2 * MS)
    assert out.blocked and out.output.is_zero() and not out.accepted
    ok, why = gate.reset_estop()
    assert not ok and "still asserted" in why
    gate.set_estop(False, 3 * MS)                   # releasing the input does not resume
    assert gate.submit(GOOD.with_stamp(4 * MS), 4 * MS).output.is_zero()
    assert gate.status().estop_latched
    ok, _ = gate.reset_estop()
    assert ok and not gate.status().estop_latched
    out = gate.submit(GOOD.with_stamp(5 * MS), 5 * MS)          # resume: ramps up from zero
    assert out.accepted and out.output.is_zero()
    assert gate.submit(GOOD.with_stamp(6 * MS), 6 * MS).output.pulse_width_us == GOOD.pulse_width_us
    assert gate.status().blocked == 2


# ----------------------------------------------------------------------- update period

def test_min_update_period_defers_not_rejects():
    gate = SafetyGate(DeviceLimits(min_update_period_s=0.02), watchdog_s=0.1, ramps=INSTANT)
    gate.reset(0)
    assert gate.submit(zero_command(0), 0).output.is_zero()      # the start ramp
    a = gate.submit(GOOD.with_stamp(20 * MS), 20 * MS)
    b = gate.submit(cmd(pw=[100] * 5, stamp=30 * MS), 30 * MS)
    assert a.accepted and b.accepted and b.deferred
    assert b.output.pulse_width_us == GOOD.pulse_width_us and b.output.stamp_ns == 30 * MS
    c = gate.submit(cmd(pw=[100] * 5, stamp=40 * MS), 40 * MS)
    assert not c.deferred and c.output.pulse_width_us == (100.0,) * 5
    assert gate.status().deferred == 1


# -------------------------------------------------------------------------- hypothesis

anyfloat = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 600), st.sampled_from([0.0, 1.0, 50.0, 130.0, 500.0]))
arrays = st.lists(anyfloat, min_size=3, max_size=7)
names = st.one_of(st.just(CHANNELS), st.lists(st.sampled_from(CHANNELS + ("biceps",)), min_size=4, max_size=6).map(tuple))
commands = st.builds(StimulationCommand, arrays, arrays, arrays, st.integers(-5, 10**12), names)
events = st.lists(st.tuples(st.sampled_from(["cmd", "cmd", "cmd", "tick", "estop", "release", "reset"]),
                            commands, st.integers(0, 60 * MS)), max_size=40)


@settings(max_examples=150, deadline=None)
@given(events, st.sampled_from(["hold", "zero"]), st.sampled_from([DeviceLimits(), DeviceLimits.rehastim2(),
                                                                   DeviceLimits(pulse_width_max_us=250, current_max_ma=40)]))
def test_no_output_ever_violates_limits(evts, on_reject, limits):
    applied = []
    backend = SimBackend(applied.append)
    drv = StimulatorDriver(SafetyGate(limits, watchdog_s=0.05, on_reject=on_reject), backend)
    now = 0
    drv.activate(now)
    for kind, c, dt in evts:
        now += dt
        if kind == "cmd":
            r = drv.on_command(c, now)
            assert r.accepted == (not command_problems(c, limits))
            if drv.gate.status().estop_latched:
                assert r.output.is_zero()
        elif kind == "tick":
            drv.on_tick(now)
        elif kind == "estop":
            drv.on_estop(True, now)
        elif kind == "release":
            drv.on_estop(False, now)
        else:
            drv.gate.reset_estop()
    drv.deactivate(now + 1)
    assert applied and applied[-1].is_zero() and backend.stopped
    for out in applied:
        assert_safe(out, limits)


@given(commands)
def test_structural_problems_never_raise(c):
    structural_problems(c)
    command_problems(c, DeviceLimits())


# ------------------------------------------------------------------------------ driver

def test_driver_inactive_outputs_nothing_and_health():
    applied = []
    drv = StimulatorDriver(SafetyGate(), make_backend("sim", applied.append))
    assert isinstance(drv.backend, StimulatorBackend)
    assert drv.on_command(GOOD, 0) is None and applied == []
    assert drv.health().level == WARN
    drv.activate(0)
    assert applied[-1].is_zero()
    drv.on_command(GOOD, 1)
    assert drv.health().level == OK
    drv.on_command(cmd(pw=[900] * 5), 2)
    h = drv.health()
    assert h.level == WARN and h.values["rejected"] == "1" and "900" in h.values["last_rejection"]
    assert h.values["rejected[pulse_width_us]"] == "1"  # commands, not values
    drv.on_tick(200 * MS)
    assert drv.health().level == ERROR and drv.health().values["watchdog_tripped"] == "true"
    drv.on_estop(True, 201 * MS)
    assert "emergency stop" in drv.health().message
    with pytest.raises(ValueError, match="backend"):
        make_backend("rehastim3")


def test_core_imports_no_ros():
    import subprocess
    import sys
    code = ("import sys; import fes_stimulator, fes_stimulator.safety, fes_stimulator.driver, "
            "fes_stimulator.backend, fes_msgs_py.topics, fes_launch.processes; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'sensor_msgs', 'std_msgs', 'rcl_interfaces')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=str(__import__("pathlib").Path(__file__).resolve().parent.parent))
    assert r.returncode == 0, r.stdout + r.stderr


def test_driver_warns_of_unauthorised_commands_for_a_while_then_is_ok_again():
    from fes_stimulator.driver import UNAUTHORISED_WARN_S, Authority

    key = b"\x07" * 32
    drv = StimulatorDriver(SafetyGate(), make_backend("sim", lambda _c: None), authority=Authority(key))
    drv.activate(0)
    assert drv.health(0).level == OK
    assert drv.on_command(GOOD.with_stamp(1 * MS), 1 * MS, tag="") is None          # unsigned: ignored
    t_warn = 1 * MS + round(UNAUTHORISED_WARN_S * 1e9)
    h = drv.health(2 * MS)
    assert h.level == WARN and h.message.startswith("unauthorised commands ignored: 1, last 0.0 s ago: unsigned")
    assert drv.health(t_warn - 1).level == WARN
    after = drv.health(t_warn)
    assert after.level == OK and after.values["auth_rejected"] == "1"               # the count stays
    assert drv.health().level == WARN                                                # no clock: as of the event
