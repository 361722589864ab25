"""The RehaStim 2 backend against an emulated ScienceMode 2 device on a pseudo-terminal
(tests/fake_rehastim.py decodes the bytes independently of the backend's own protocol code).

Figures measured here are printed (``pytest -s``): commands in / updates and pulses out,
values outside the device limits, watchdog and e-stop latency to the device [ms].
"""
from __future__ import annotations

import random
import threading
import time

import pytest

from fake_rehastim import FakeRehaStim2
from fes_msgs_py.channels import CHANNELS
from fes_stimulator.backend import make_backend
from fes_stimulator.calibration import CalibrationError, load_calibration
from fes_msgs_py.stimulation import StimulationCommand
from fes_stimulator.driver import DeviceFault, StimulatorDriver
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.rehastim2 import DeviceTimeout, Rehastim2Backend, Rehastim2Settings, parse_electrodes
from fes_stimulator.ramps import RampParams
from fes_stimulator.safety import SafetyGate
from fes_stimulator.sciencemode import DeviceError, frequency_policy

CAL = {"gluteal": (20, 60), "quadriceps": (30, 80), "hamstrings": (20, 50), "triceps_surae": (25, 70),
       "tibialis": (15, 40)}
ELECTRODES = "gluteal:1,quadriceps:2,hamstrings:3,triceps_surae:5,tibialis:8"
EMAP = parse_electrodes(ELECTRODES)


def write_calibration(path, **override) -> str:
    lines = ["patient: P-test", "channels:"]
    for ch, (thr, mx) in CAL.items():
        thr, mx = override.get(ch, (thr, mx))
        lines.append(f"  {ch}: {{threshold_ma: {thr}, max_ma: {mx}}}")
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture
def fake():
    dev = FakeRehaStim2()
    yield dev
    dev.close()


@pytest.fixture
def backend_for(tmp_path):
    made: list[Rehastim2Backend] = []

    def make(port: str, **params) -> Rehastim2Backend:
        b = make_backend("rehastim2", settings={"port": port, "electrodes": ELECTRODES,
                                                "calibration_file": write_calibration(tmp_path / "cal.yaml"),
                                                **params})
        made.append(b)
        return b

    yield make
    for b in made:
        b.stop()


def cmd(pw, f=30.0, i=100.0) -> StimulationCommand:
    """A command stamped now (the gate times its ramps by the stamps, as a controller's ticks)."""
    pw = list(pw)
    return StimulationCommand.from_arrays(pw, [f if p > 0 else 0.0 for p in pw], [i if p > 0 else 0.0 for p in pw],
                                          now_ns())


def on_device(out: StimulationCommand) -> dict[int, tuple[int, int]]:
    """What the emulated electrodes must carry for a gate output (independent of the backend)."""
    res = {}
    for ch, pw, f, i in zip(CHANNELS, out.pulse_width_us, out.frequency_hz, out.current_ma):
        on = pw > 0 and f > 0 and i > 0
        res[EMAP[ch]] = (round(pw), CAL[ch][1]) if on else (0, 0)
    return res


def now_ns() -> int:
    return time.monotonic_ns()


def wait_for(pred, timeout_s=2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        time.sleep(0.002)
    return pred()


# ------------------------------------------------------------------------------ pure parts

def test_frequency_policy_nearest_main_interval_or_refusal():
    p = frequency_policy(30.0, 0.5)
    assert p.main_interval_ms == 33.5 and round(p.realised_hz, 2) == 29.85
    assert "30 Hz -> main interval 33.5 ms (29.85 Hz, -0.15 Hz" in p.describe()
    assert frequency_policy(50.0, 0.0).main_interval_ms == 20.0      # exact: 20 ms = 1 + 0.5 * 38
    assert frequency_policy(40.0, 0.0).main_interval_ms == 25.0
    assert frequency_policy(33.0, 0.5).main_interval_ms == 30.5      # 30.3 ms -> 30.5 (32.79 Hz)
    with pytest.raises(ValueError, match="refused: frequency 30 Hz -> main interval 33.5 ms"):
        frequency_policy(30.0, 0.1)
    with pytest.raises(ValueError, match="covers only"):
        frequency_policy(200.0, 1.0)


def test_limits_are_the_devices_and_other_frequencies_rejected(tmp_path):
    b = make_backend("rehastim2", settings={"port": "/dev/null", "electrodes": ELECTRODES,
                                            "calibration_file": write_calibration(tmp_path / "c.yaml")})
    lim = b.limits(DeviceLimits(pulse_width_max_us=400.0))
    assert (lim.pulse_width_max_us, lim.pulse_width_min_nonzero_us, lim.current_max_ma) == (400.0, 20.0, 130.0)
    assert (lim.frequency_min_hz, lim.frequency_max_hz, lim.min_update_period_s) == (1.0, 50.0, 0.020)
    assert b.problems(cmd([100] * 5)) == []
    bad = b.problems(cmd([100, 0, 0, 0, 0], f=25.0))
    assert len(bad) == 1 and "frequency_hz[gluteal]" in bad[0] and "configured 30 Hz" in bad[0] and "25" in bad[0]
    assert b.problems(cmd([0] * 5, f=25.0)) == []           # off channels carry no frequency
    assert b.device_channels(cmd([100.4, 0, 20, 499.6, 0])) == (
        (1, 100, 60), (2, 0, 0), (3, 20, 50), (5, 500, 70), (8, 0, 0))


@pytest.mark.parametrize("override, key, value", [
    ({"gluteal": (20, 150)}, "channels.gluteal.max_ma", "150"),
    ({"tibialis": (12.5, 40)}, "channels.tibialis.threshold_ma", "12.5"),
    ({"quadriceps": (80, 80)}, "channels.quadriceps.threshold_ma", "80"),
    ({"hamstrings": (-1, 50)}, "channels.hamstrings.threshold_ma", "-1"),
])
def test_bad_calibration_names_key_and_value(tmp_path, override, key, value):
    path = write_calibration(tmp_path / "bad.yaml", **override)
    with pytest.raises(CalibrationError) as e:
        load_calibration(path)
    assert key in str(e.value) and value in str(e.value) and "bad.yaml" in str(e.value)


def test_bad_settings_are_clear(tmp_path):
    (tmp_path / "missing.yaml").write_text("channels: {gluteal: {threshold_ma: 1, max_ma: 2}}\n")
    with pytest.raises(CalibrationError, match=r"missing \['quadriceps'"):
        load_calibration(tmp_path / "missing.yaml")
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match="entry 'gluteal:9'"):
        parse_electrodes("gluteal:9,quadriceps:2,hamstrings:3,triceps_surae:5,tibialis:8")
    with pytest.raises(ValueError, match="two channels on one electrode"):
        parse_electrodes("gluteal:1,quadriceps:1,hamstrings:3,triceps_surae:5,tibialis:8")
    with pytest.raises(ValueError, match="rehastim2.port"):
        Rehastim2Settings.from_params({"electrodes": ELECTRODES})


# ---------------------------------------------------------------------- against the device

#: Ramps too fast to matter (these tests follow each command to the electrodes).
INSTANT = RampParams(ramp_down_s=1e-9, ramp_up_s=1e-9, rise_rate_max_us_per_s=1e7)


def started_driver(fake, backend_for, watchdog_s=0.1, ramps=INSTANT, **params):
    b = backend_for(fake.port, **params)
    report = b.start()
    delivered: list[StimulationCommand] = []
    drv = StimulatorDriver(SafetyGate(b.limits(DeviceLimits()), watchdog_s, extra_check=b.problems, ramps=ramps), b,
                           on_output=delivered.append)
    drv.activate(now_ns())
    assert wait_for(lambda: b.counts["updates_sent"] == 1)      # the activation zero reached the device
    return b, drv, delivered, report


def test_n_commands_in_same_pulses_out(fake, backend_for):
    b, drv, delivered, report = started_driver(fake, backend_for)
    assert "main interval 33.5 ms (29.85 Hz" in report and fake.main_interval_ms == 33.5
    assert fake.active == (1, 2, 3, 5, 8)
    rng = random.Random(12)
    n, invalid = 60, 0
    for k in range(n):
        pw = [rng.choice([0.0, rng.uniform(20, 500)]) for _ in CHANNELS]
        c = cmd(pw)
        if k % 10 == 7:                          # nonsense the gate must stop: never reaches the device
            c, invalid = cmd([600.0, *pw[1:]]) if k % 20 == 7 else cmd([10.0, *pw[1:]]), invalid + 1
        drv.on_command(c, now_ns())
        time.sleep(0.04)
    assert wait_for(lambda: b.counts["applied"] == n + 1 and b._pending is None)
    time.sleep(0.05)
    t_end = time.monotonic()
    drv.deactivate(now_ns())
    status = drv.gate.status()
    expected = []
    for out in delivered:                         # consecutive duplicates are not re-sent
        dev = on_device(out)
        if not expected or expected[-1] != dev:
            expected.append(dev)
    got = [u.channels for u in fake.updates if u.why == "update"]
    pulses = fake.pulses(t_end)
    print(f"\nrehastim2 in-process: {n} commands in ({status.accepted} accepted, {status.rejected} rejected), "
          f"{len(got)} device updates (expected {len(expected)}), {len(pulses)} pulses, "
          f"{len(fake.out_of_limits)} outside the limits; backend {b.counts}")
    assert status.rejected == invalid == 6 and status.accepted == n - invalid
    # latest wins: under load a command may be superseded by a newer one before it is sent
    # (counted); every update that reaches the device is one of the gate's outputs, in order
    it = iter(expected)
    assert all(any(g == e for e in it) for g in got), "device updates are not the gate's outputs in order"
    assert len(expected) - b.counts["superseded"] <= len(got) <= len(expected) and got[-1] == expected[-1]
    assert fake.out_of_limits == [] and fake.bad_frames == 0 and b.error == ""
    assert pulses and all(20 <= pw <= 500 and i == CAL[[c for c, e in EMAP.items() if e == el][0]][1]
                          for _, el, pw, i in pulses)
    assert fake.updates[-1].why == "stop"           # deactivate: zero update, then StopChannelListMode


def test_watchdog_and_estop_reach_the_device(fake, backend_for):
    ramp_down_s = 0.3
    b, drv, delivered, _ = started_driver(fake, backend_for, watchdog_s=0.1,
                                          ramps=RampParams(ramp_down_s=ramp_down_s, ramp_up_s=1e-9,
                                                           rise_rate_max_us_per_s=1e7))
    period_ms = fake.main_interval_ms

    def stream(seconds):
        """Commands of 100-140 us every 20 ms; (time [s] the last was given on the driver's clock,
        its pulse width [us])."""
        t_last = pw = None
        end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < end:
            pw, t = 100 + 10 * (k % 5), now_ns()
            drv.on_command(cmd([pw] * 5), t)
            t_last = t / 1e9
            k += 1
            time.sleep(0.02)
        return t_last, pw

    t_last, pw_last = stream(0.3)
    zero_at = None
    while time.monotonic() - t_last < 0.7:       # the node's timer: ticks every watchdog_s / 5
        drv.on_tick(now_ns())
        zero_at = zero_at or fake.first_zero_after(t_last)
        time.sleep(0.02)
    watchdog_ms = 1000 * (fake.first_zero_after(t_last) - t_last)
    ramp = [u for u in fake.updates if u.why == "update" and t_last < u.t <= t_last + 0.1 + ramp_down_s + 0.1]
    stream(0.2)
    t_estop = time.monotonic()
    drv.on_estop(True, now_ns())
    assert wait_for(lambda: fake.first_zero_after(t_estop) is not None, 1.0)
    estop_ms = 1000 * (fake.first_zero_after(t_estop) - t_estop)
    stream(0.1)                                   # latched: nothing but zero reaches the device
    time.sleep(0.05)
    print(f"\nrehastim2 in-process: watchdog 100 ms + ramp {1000 * ramp_down_s:.0f} ms -> device zero "
          f"{watchdog_ms:.1f} ms after the last command in {len(ramp)} updates "
          f"(bound {100 + 1000 * ramp_down_s + 20 + period_ms:.1f}); e-stop -> device zero {estop_ms:.1f} ms")
    # the ramp starts at the watchdog's deadline (100 ms after the last command, on the driver's clock)
    # and its pulses fall below the device's 20-us floor (then 0) at (1 - 20 / pw_last) of it: no
    # zero can reach the device earlier (the bound was 1 - 20 / 150: 1.7 ms too late for a last
    # command of 140 us, which a busy run met at 358.3 ms)
    assert 100 + 1000 * ramp_down_s * (1 - 20 / pw_last) <= watchdog_ms <= 100 + 1000 * ramp_down_s + 20 + period_ms
    assert len(ramp) >= 5                         # a ramp of updates, not one step
    assert estop_ms <= 20 + period_ms
    assert fake.output_at(-1) == {e: (0, 0) for e in fake.active}
    assert fake.out_of_limits == []


def test_keepalive_only_while_fresh_commands_arrive(fake, backend_for):
    b = backend_for(fake.port, keepalive_s=0.2)
    b.start()
    hold = cmd([200] * 5)
    end = time.monotonic() + 1.3                   # longer than the device's 1 s host timeout
    while time.monotonic() < end:
        b.apply(hold)                              # the same output: one update, then keep-alives
        t_last = time.monotonic()
        time.sleep(0.05)
    assert wait_for(lambda: b.counts["keepalives_sent"] >= 3, 1.0)
    assert b.counts["updates_sent"] == 1 and b.counts["unchanged"] >= 20
    assert not [u for u in fake.updates if u.why == "host silent"]
    # the host goes silent (no apply): no keep-alive, so the device stops by itself
    assert wait_for(lambda: any(u.why == "host silent" for u in fake.updates), 2.5)
    silent = next(u for u in fake.updates if u.why == "host silent")
    after_ms = 1000 * (silent.t - t_last)
    # the device's own timeout, on its own clock: 1 s after the last frame it received
    last_rx = max(t for t, _, _ in fake.packets if t <= silent.t)
    timeout_ms = 1000 * (silent.t - last_rx)
    print(f"\nrehastim2: host silent -> device stopped itself {after_ms:.0f} ms after the last command, "
          f"{timeout_ms:.0f} ms after the last frame")
    assert 1000 <= timeout_ms <= 1000 + 150
    # the safety requirement: keep-alives end within keepalive_s (0.2 s) of the last command, so the
    # device stops by itself within its timeout after that. It may stop earlier: a keep-alive the
    # starved backend did not send within the freshness window is not sent at all (953 ms after the
    # last command beside two busy loops, the last keep-alive 47 ms before it)
    assert after_ms <= 1000 + 200 + 150


@pytest.mark.parametrize("mute", ["no answer at all", "answers Init, then no acknowledgement"])
def test_no_device_times_out_clearly_and_leaves_no_threads(backend_for, mute):
    silent = FakeRehaStim2(answer=mute != "no answer at all", mute_after_init=True)
    try:
        before = set(threading.enumerate())
        b = backend_for(silent.port, startup_timeout_s=0.5)
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout, match=f"no RehaStim 2 answered on {silent.port} within 0.5 s"):
            b.start()
        assert time.monotonic() - t0 < 2.0
        assert wait_for(lambda: set(threading.enumerate()) <= before, 2.0), threading.enumerate()
        assert silent.connected == (mute != "no answer at all")
    finally:
        silent.close()


def test_missing_port_is_a_clear_error(backend_for):
    with pytest.raises(DeviceError, match="/dev/no-such-tty"):
        backend_for("/dev/no-such-tty").start()


def test_stop_is_idempotent_and_joins_every_thread(fake, backend_for):
    before = set(threading.enumerate())
    b = backend_for(fake.port)
    b.start()
    assert len(set(threading.enumerate()) - before) == 2     # our worker + pysciencemode's ack thread
    b.apply(cmd([150] * 5))
    assert wait_for(lambda: b.counts["updates_sent"] == 1)
    t0 = time.monotonic()
    b.stop()
    b.stop()
    stop_ms = 1000 * (time.monotonic() - t0)
    assert set(threading.enumerate()) <= before
    assert [u.why for u in fake.updates][-1] == "stop" and fake.output_at(-1) == {e: (0, 0) for e in fake.active}
    assert stop_ms < 500


def test_example_calibration_loads_and_core_imports_no_ros_nor_pysciencemode():
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parent.parent
    cal = load_calibration(root / "docs" / "rehastim2_calibration.example.yaml")
    assert cal.channels["quadriceps"].max_ma == 80.0 and set(cal.channels) == set(CHANNELS)
    code = ("import sys; import fes_stimulator.backend, fes_stimulator.rehastim2, fes_stimulator.sciencemode, "
            "fes_stimulator.calibration; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'pysciencemode', 'serial')]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=str(root))
    assert r.returncode == 0, r.stdout + r.stderr


def test_refused_update_latches_and_the_output_goes_to_zero(fake, backend_for):
    b, drv, delivered, _ = started_driver(fake, backend_for, watchdog_s=0.1)
    drv.on_command(cmd([0] * 5), now_ns())                     # the start ramp (INSTANT)
    time.sleep(0.03)                                           # (the rise is timed by the stamps)
    drv.on_command(cmd([120] * 5), now_ns())
    assert wait_for(lambda: b.counts["updates_sent"] == 2)
    fake.refuse_updates = True
    time.sleep(0.03)
    drv.on_command(cmd([240] * 5), now_ns())
    assert wait_for(lambda: b.error != "")
    assert "parameter error" in b.error and b.counts["device_errors"] == 1
    assert drv.health().values["rehastim2_error"] == b.error
    fake.refuse_updates = False
    r = drv.on_command(cmd([240] * 5), now_ns())
    assert not r.accepted and any(x.startswith("device: DeviceError") for x in r.reasons)
    # the driver's next check takes the latched error as a device fault: zero, reported, the node stops
    with pytest.raises(DeviceFault, match=r"device fault: rehastim2 on .*parameter error; output zero"):
        drv.on_tick(now_ns())
    assert delivered[-1].is_zero() and drv.health().values["device_fault"].startswith("rehastim2 on")
    assert drv.on_command(cmd([120] * 5), now_ns()) is None               # nothing taken any more
    assert wait_for(lambda: fake.output_at(-1) == {e: (0, 0) for e in fake.active})   # the zero went out
    assert all(u.channels[1][0] in (0, 120) for u in fake.updates)      # 240 never reached an electrode


def _host_writes(fake: FakeRehaStim2, *frames: bytes) -> None:
    """The host side of the emulated device's port: raw frames written at once."""
    import os
    fd = os.open(fake.port, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"".join(frames))
    finally:
        os.close(fd)


def test_the_emulated_device_judges_update_spacing_by_when_the_host_wrote():
    """Two updates written 40 ms apart are no spacing breach, however late the device's reader
    takes them: each keeps when the port was last known empty before it, a bound of the host's
    write time that a starved reader only widens."""
    from fake_rehastim import frame
    init = frame(0, 30, bytes([0, 0b1, 0, 0, 0, 65, 0]))         # electrode 1, main interval 33.5 ms
    update = [frame(k, 32, bytes([0, 0, 100, 20])) for k in (1, 2)]    # 100 us, 20 mA
    fake = FakeRehaStim2()
    try:
        _host_writes(fake, frame(0, 2))                          # InitAck: connected
        _host_writes(fake, init)
        _host_writes(fake, update[0])
        time.sleep(0.04)                                         # the host's own 40-ms spacing
        _host_writes(fake, update[1])
        deadline = time.monotonic() + 10.0
        while len([u for u in fake.updates if u.why == "update"]) < 2 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert fake.main_interval_ms == 33.5 and fake.out_of_limits == [], fake.out_of_limits
        first, second = [u for u in fake.updates if u.why == "update"]
        assert first.sent_after <= first.t and second.t - first.sent_after >= 0.04     # the host's 40 ms, bounded
    finally:
        fake.close()


def test_a_spacing_breach_is_judged_on_the_bound_of_the_host_write_times():
    from fake_rehastim import Update, spacing_breach
    prev = Update(t=10.030, channels={}, sent_after=10.000)      # read 30 ms after the port was empty
    assert spacing_breach(prev, 10.031) is None     # arrived 1 ms after it, but may have been written 31 ms apart
    assert spacing_breach(prev, 10.0185) == "update at most 18.5 ms after the last"
    assert spacing_breach(None, 10.0) is None
