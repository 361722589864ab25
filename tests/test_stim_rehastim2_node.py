"""The stimulator-driver node (``backend:=rehastim2``) as a separate process in an isolated
ROS domain, against the emulated RehaStim 2 on a pseudo-terminal, fed commands over DDS.

Prints (``pytest -s``) commands in / applied / device updates and pulses, values outside the
limits, watchdog and e-stop latency from the probe's publish to the device [ms].
"""
from __future__ import annotations

import signal
import time

from fake_rehastim import FakeRehaStim2
from fes_msgs_py import convert as c
from fes_msgs_py.channels import CHANNELS
from test_stim_node_integration import INSTANT, Probe, start_driver
from test_stim_rehastim2 import CAL, ELECTRODES, cmd, on_device, write_calibration

WATCHDOG_MS = 100.0


def rehastim2_params(port: str, calibration: str, *more: str) -> list[str]:
    return ["backend:=rehastim2", f"rehastim2.port:={port}", f"rehastim2.calibration_file:={calibration}",
            f"rehastim2.electrodes:={ELECTRODES}", f"watchdog_s:={WATCHDOG_MS / 1000}", *INSTANT, *more]


def test_driver_process_drives_the_emulated_device(ros_domain, rclpy_context, tmp_path):
    fake = FakeRehaStim2()
    proc = start_driver(ros_domain, *rehastim2_params(fake.port, write_calibration(tmp_path / "cal.yaml")))
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc, timeout_s=15.0)
        assert "frequency 30 Hz -> main interval 33.5 ms (29.85 Hz" in proc.output()
        assert fake.main_interval_ms == 33.5 and fake.active == (1, 2, 3, 5, 8)
        period_ms = fake.main_interval_ms

        def stream(n: int, k0: int) -> tuple[float, float]:
            """Send n commands; the test's clock just before and just after the last send."""
            before = after = 0.0
            for k in range(k0, k0 + n):
                pw = [0.0 if (k + j) % 4 == 0 else 50.0 + (37 * k + 11 * j) % 450 for j in range(len(CHANNELS))]
                before = time.monotonic()
                probe.send(cmd(pw).with_stamp(k * 10_000_000))
                after = time.monotonic()
                probe.spin_until(lambda: False, 0.04)
            return before, after

        n = 30
        t_sending, t_last = stream(n, 1)
        probe.spin_until(lambda: fake.first_zero_after(t_last) is not None, 1.0, proc)
        watchdog_ms = 1000 * (fake.first_zero_after(t_last) - t_last)
        # the earliest zero the watchdog allows, from the moment the last command was sent (the
        # driver cannot have it before): a busy machine that delays this process after the send
        # moves t_last, not the driver (99.1 ms from t_last once, under load)
        earliest_ms = 1000 * (fake.first_zero_after(t_last) - t_sending)
        sent_stamps = {k * 10_000_000 for k in range(1, n + 1)}
        probe.spin_until(lambda: probe.applied and c.stim_command_from_msg(probe.applied[-1]).is_zero(), 1.0, proc)
        applied = [c.stim_command_from_msg(m) for m in probe.applied]
        answered = {a.stamp_ns for a in applied} & sent_stamps
        expected = [{e: (0, 0) for e in fake.active}]     # the activation zero (may precede discovery)
        for a in applied:
            dev = on_device(a)
            if not expected or expected[-1] != dev:
                expected.append(dev)
        got = [u.channels for u in fake.updates if u.why == "update"]
        it = iter(expected)
        assert all(any(g == e for e in it) for g in got), (got, expected)
        nonzero_in = len({tuple(on_device(a).items()) for a in applied if not a.is_zero()})

        t_stream = stream(10, 100)[1]
        t_estop = time.monotonic()
        probe.estop_pub.publish(c.estop_msg(True))
        probe.spin_until(lambda: fake.first_zero_after(t_estop) is not None, 1.0, proc)
        estop_ms = 1000 * (fake.first_zero_after(t_estop) - t_estop)
        before = [u for u in fake.updates if u.t < t_estop]
        assert t_stream <= t_estop and before and any(pw > 0 and i > 0 for pw, i in before[-1].channels.values()), \
            "stimulation was not on at the device when the e-stop came"
        t_end = time.monotonic()
        pulses = fake.pulses(t_end)
        print(f"\nrehastim2 node process: {n} commands in, {len(answered)} applied, {len(got)} device updates "
              f"({nonzero_in} distinct non-zero outputs), {len(pulses)} pulses, {len(fake.out_of_limits)} outside "
              f"the limits; watchdog {WATCHDOG_MS:g} ms -> device zero {watchdog_ms:.1f} ms after the last "
              f"command (bound {WATCHDOG_MS + period_ms:.1f}); e-stop -> device zero {estop_ms:.1f} ms")
        assert answered == sent_stamps
        assert len(got) >= nonzero_in + 1 and got[-1] == {e: (0, 0) for e in fake.active}
        assert fake.out_of_limits == [] and fake.bad_frames == 0
        assert pulses and all(20 <= pw <= 500 and i in {mx for _, mx in CAL.values()} for _, _, pw, i in pulses)
        assert WATCHDOG_MS <= earliest_ms and watchdog_ms <= WATCHDOG_MS + period_ms
        assert estop_ms <= 20 + period_ms
        proc.send_signal(signal.SIGINT)
        probe.spin_until(lambda: not proc.running(), 5.0)
        assert proc.wait(1) == 0, proc.output()
        assert fake.updates[-1].why == "stop" and "Traceback" not in proc.output()
    finally:
        probe.close()
        fake.close()


def test_driver_process_without_device_exits_2_clearly(ros_domain, tmp_path):
    silent = FakeRehaStim2(answer=False)
    try:
        t0 = time.monotonic()
        proc = start_driver(ros_domain, *rehastim2_params(silent.port, write_calibration(tmp_path / "cal.yaml"),
                                                          "rehastim2.startup_timeout_s:=0.5"))
        rc = proc.wait(20)
        out = proc.output()
        assert rc == 2, out
        assert f"no RehaStim 2 answered on {silent.port} within 0.5 s" in out
        bad = start_driver(ros_domain, *rehastim2_params(silent.port, write_calibration(
            tmp_path / "bad.yaml", gluteal=(20, 131))))
        assert bad.wait(20) == 2 and "channels.gluteal.max_ma" in bad.output() and "131" in bad.output()
        print(f"\nno device: exit 2 after {time.monotonic() - t0:.1f} s (both processes)")
    finally:
        silent.close()



def test_the_documented_fake_device_command_serves_a_driver(ros_domain, rclpy_context, tmp_path):
    """docs/HARDWARE.md: `python tests/fake_rehastim.py` prints its port; a driver started on it
    connects and takes signed commands, and Ctrl-C prints what reached the electrodes."""
    import re
    import sys
    from pathlib import Path
    from fes_launch.processes import wait_for_output
    fake = ros_domain.start([sys.executable, str(Path(__file__).with_name("fake_rehastim.py"))], name="fake")
    assert wait_for_output(fake, "fake RehaStim 2 on ", 30), fake.output()
    port = re.search(r"fake RehaStim 2 on (\S+)", fake.output()).group(1)
    proc = start_driver(ros_domain, *rehastim2_params(port, write_calibration(tmp_path / "cal.yaml")))
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc, timeout_s=15.0)
        for k in range(1, 11):                               # 10 signed commands, 40 ms apart
            probe.send(cmd([200.0, 0.0, 0.0, 0.0, 0.0]).with_stamp(k * 10_000_000))
            probe.spin_until(lambda: False, 0.04)
        probe.spin_until(lambda: any(c.stim_command_from_msg(m).pulse_width_us[0] > 0 for m in probe.applied), 5.0, proc)
    finally:
        probe.close()
    assert proc.stop() == 0, proc.output()
    fake.send_signal(signal.SIGINT)
    assert fake.wait(15) == 0, fake.output()
    summary = re.search(r"fake RehaStim 2: (\d+) outputs, \d+ keep-alives, (\d+) bad frames, (\d+) outside",
                        fake.output())
    assert summary, fake.output()
    outputs, bad, outside = map(int, summary.groups())
    assert outputs >= 2 and bad == 0 and outside == 0, fake.output()


def test_a_device_that_vanishes_mid_run_is_a_fault_that_fails_closed(ros_domain, rclpy_context, tmp_path):
    """The RehaStim 2 disappears while stimulating (its port closes): the driver reports ERROR
    naming the device, its last stimulation/applied is zero, and it exits 1 with one error line
    (under fes-launch: 'stimulator (pid N) died with exit code 1', graph stopped)."""
    fake = FakeRehaStim2()
    proc = start_driver(ros_domain, *rehastim2_params(fake.port, write_calibration(tmp_path / "cal.yaml"),
                                                      "watchdog_s:=5.0"))
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc, timeout_s=15.0)
        k = 0
        while not any(pw > 0 for u in fake.updates for pw, _ in u.channels.values()) and k < 100:
            k += 1
            probe.send(cmd([200.0] * len(CHANNELS)).with_stamp(k * 10_000_000))
            probe.spin_until(lambda: False, 0.04)
        assert any(pw > 0 for u in fake.updates for pw, _ in u.channels.values()), "the device never stimulated"
        t_gone = time.monotonic()
        fake.close()                                   # unplugged
        j = k
        while proc.running() and time.monotonic() - t_gone < 10.0:
            j += 1
            probe.send(cmd([200.0] * len(CHANNELS)).with_stamp(j * 10_000_000))
            probe.spin_until(lambda: False, 0.04)
        code = proc.wait(10)
        detect_s = time.monotonic() - t_gone
        probe.spin_until(lambda: False, 0.2)
        out = proc.output()
        errors = [ln for ln in out.splitlines() if ln.startswith("fes-stimulator-driver: error:")]
        faults = [d for d in probe.diags if d.level == c.DIAG_ERROR and "device fault" in d.message]
        print(f"\nrehastim2 vanished: driver exit {code} {detect_s:.2f} s after (commands kept coming: {j - k}); "
              f"{errors[:1]}; last applied zero: {c.stim_command_from_msg(probe.applied[-1]).is_zero()}")
        assert code == 1, out[-2000:]
        assert len(errors) == 1 and "device fault: rehastim2 on" in errors[0], out[-2000:]
        assert faults and faults[-1].values["device_fault"].startswith("rehastim2 on"), [d.message for d in probe.diags[-3:]]
        assert c.stim_command_from_msg(probe.applied[-1]).is_zero()
        assert "Traceback" not in out
    finally:
        probe.close()
        fake.close()
