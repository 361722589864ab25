"""The stimulator-driver node as a separate process: only valid, authorised pulses reach
stimulation/applied, rejections show in /diagnostics, the watchdog runs on sim time,
the emergency stop latches and survives a restart, only the key holder resets it, rogue
publishers change nothing, bad parameters fail at start.

Every test uses conftest's ``ros_domain`` (own ROS_DOMAIN_ID, localhost discovery) and its
processes are stopped by PID at teardown, also on failure.
"""
from __future__ import annotations

import contextlib
import json
import math
import re
import signal
import sys
import time

import pytest

from fes_msgs_py import auth
from fes_msgs_py import convert as c
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for
from fes_msgs_py.channels import CHANNELS
from fes_launch.processes import python_module_argv
from fes_msgs_py.stimulation import StimulationCommand
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.safety import command_problems

MS = 1_000_000


#: Ramps too fast to matter, for the tests of limits, watchdog and e-stop (ramps: test_stim_ramps).
INSTANT = ("ramp_down_s:=0.000001", "ramp_up_s:=0.000001", "rise_rate_max_us_per_s:=10000000.0")


def start_driver(ros_domain, *params: str, name: str = "stim", program: list[str] | None = None, extra_env=None):
    """The driver (``python -m fes_stimulator.node`` unless ``program``) on the test's key and e-stop file."""
    args = ["--ros-args", "-p", "diagnostics_period_s:=0.1", "-p", f"auth_key_file:={ros_domain.key_file}",
            "-p", f"estop_state_file:={ros_domain.log_dir / 'driver.estop'}"]
    for p in params:
        args += ["-p", p]
    argv = [*program, *args] if program is not None else python_module_argv("fes_stimulator.node", *args)
    return ros_domain.start(argv, name=name, extra_env=extra_env)


class Probe:
    """Test-side rclpy node: publishes commands/clock/estop, records applied and diagnostics."""

    def __init__(self, ctx, key: bytes | None = None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.signer = auth.Signer(key, auth.COMMAND) if key is not None else None
        self.sim_ns: int | None = None
        self.control_signer = auth.Signer(key, auth.CONTROL) if key is not None else None
        self.node = rclpy.create_node("probe", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.cmd_pub = self.node.create_publisher(c.JointState, T.STIM_COMMAND, qos_for(T.STIM_COMMAND))
        self.clock_pub = self.node.create_publisher(c.Clock, T.CLOCK, qos_for(T.CLOCK))
        self.estop_pub = self.node.create_publisher(c.Bool, T.ESTOP, qos_for(T.ESTOP))
        self.applied: list = []
        self.diags: list = []
        self.node.create_subscription(c.JointState, T.STIM_APPLIED, self.applied.append, qos_for(T.STIM_APPLIED))
        self.node.create_subscription(c.DiagnosticArray, T.DIAGNOSTICS, self._on_diag, qos_for(T.DIAGNOSTICS))
        self.control_pub = self.node.create_publisher(c.String, T.STIM_CONTROL, qos_for(T.STIM_CONTROL))

    def _on_diag(self, msg):
        for d in c.diagnostics_from_msg(msg):
            if d.name.startswith("stimulator_driver"):
                self.diags.append(d)

    def spin_until(self, pred, timeout_s=5.0, proc=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred():
                return True
            if proc is not None and not proc.running():
                break
            self.ex.spin_once(timeout_sec=0.02)
        return pred()

    def wait_connected(self, proc, timeout_s=8.0):
        ok = self.spin_until(lambda: self.cmd_pub.get_subscription_count() > 0
                             and self.node.count_publishers(T.STIM_APPLIED) > 0
                             and any(d.values.get("active") == "true" for d in self.diags),
                             timeout_s, proc)
        assert ok, f"driver not connected/active; output:\n{proc.output()}"

    def now_ns(self) -> int:
        """The time the probe signs with: its wall clock, or the sim time it set (sim_ns)."""
        return self.sim_ns if self.sim_ns is not None else self.node.get_clock().now().nanoseconds

    def signed(self, msg):
        """msg with the controller's tag (as fes-controller-node signs: the node clock's time)."""
        cmd = c.stim_command_from_msg(msg, check=False)
        msg.header.frame_id = auth.sign_stimulation(self.signer, cmd, self.now_ns())
        return msg

    def send(self, cmd: StimulationCommand | None = None, msg=None, sign: bool = True):
        m = msg if msg is not None else c.stim_command_msg(cmd)
        self.cmd_pub.publish(self.signed(m) if sign and self.signer is not None else m)

    def applied_with_stamp(self, t_ns):
        return [m for m in self.applied if c.time_to_ns(m.header.stamp) == t_ns]

    def nonce(self) -> str:
        """The running driver instance's nonce (its latest /diagnostics)."""
        assert self.spin_until(lambda: any(d.values.get("control_nonce") for d in self.diags), 3.0)
        return [d.values["control_nonce"] for d in self.diags if d.values.get("control_nonce")][-1]

    def control(self, op: str, signer=None, text: str | None = None):
        """Publish an operation on fes/stimulator_control (signed for the driver's nonce, or `text`
        as it is); returns the driver's report of it."""
        assert self.spin_until(lambda: self.control_pub.get_subscription_count() > 0, 3.0)
        if text is None:
            text = auth.control_text(signer or self.control_signer, op, self.nonce(), time.time_ns())
        n = len(self.diags)
        self.last_control_text = text
        ref = f"{op} #{auth.parse_tag(auth.parse_control(text)[2])[0]}:"     # this message's answer
        mine = lambda: [d for d in self.diags[n:] if d.values.get("last_control", "").startswith(ref)]  # noqa: E731
        # sent again (the same text) every 2 s without an answer, at most 5 times: after a driver
        # restart the match count can still hold the killed driver's reader, and the new one is
        # matched later (CI: the one message went to the dead reader, no answer within 3 s)
        for _ in range(5):
            self.control_pub.publish(c.control_msg(text))
            if self.spin_until(lambda: bool(mine()), 2.0):
                return mine()[0].values["last_control"]
        raise AssertionError(f"no answer to {ref} from the driver within 10 s")

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def good(k: int, pw: float = 200.0) -> StimulationCommand:
    return StimulationCommand.from_arrays([pw, pw / 2, 0, 100, 50], [30, 30, 0, 20, 50], [60, 80, 0, 40, 130], k * 10 * MS)


def raw(k: int, name=CHANNELS, pw=None, f=None, i=None):
    base = good(k)
    msg = c.JointState()
    msg.header.stamp = c.ns_to_time(k * 10 * MS)
    msg.name = list(name)
    msg.position = list(base.pulse_width_us if pw is None else pw)
    msg.velocity = list(base.frequency_hz if f is None else f)
    msg.effort = list(base.current_ma if i is None else i)
    return msg


def test_driver_passes_only_valid_pulses(ros_domain, rclpy_context):
    t0 = time.monotonic()
    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        t_ready = time.monotonic() - t0
        marks = {}
        probe.send(good(0, pw=0.0))              # consumes the start ramp
        sent = [
            ("valid", good(1)),
            ("nan", raw(2, pw=[math.nan, 0, 0, 0, 0])),
            ("negative", raw(3, i=[0, -5, 0, 0, 0])),
            ("too long", raw(4, pw=[0, 0, 0, 0, 800])),
            ("unknown channel", raw(5, name=("gluteal", "quadriceps", "hamstrings", "triceps_surae", "biceps"))),
            ("wrong length", raw(6, f=[30, 30, 30])),
            ("too much current", raw(7, i=[0, 0, 131, 0, 0])),
            ("bad frequency", raw(8, f=[0.5, 0, 0, 0, 0])),
            ("valid 2", good(9, pw=400.0)),
        ]
        for _, m in sent:
            probe.send(m if isinstance(m, StimulationCommand) else None, None if isinstance(m, StimulationCommand) else m)
        stamps = [k * 10 * MS for k in range(1, 10)]
        assert probe.spin_until(lambda: all(probe.applied_with_stamp(t) for t in stamps), 5.0, proc), \
            f"missing applied stamps; got {[c.time_to_ns(m.header.stamp) for m in probe.applied]}\n{proc.output()}"
        # everything ever applied is valid under the device limits
        plant_side = auth.Verifier(ros_domain.key, auth.APPLIED, 10.0, 10.0)
        for m in probe.applied:
            cmd = c.stim_command_from_msg(m)
            assert not command_problems(cmd, DeviceLimits()), (cmd, command_problems(cmd, DeviceLimits()))
            assert auth.stimulation_problem(plant_side, cmd, c.auth_tag(m), probe.now_ns()) is None  # signed
        by = {c.time_to_ns(m.header.stamp): c.stim_command_from_msg(m) for m in probe.applied}
        assert by[stamps[0]].pulse_width_us == good(1).pulse_width_us
        for t in stamps[1:8]:  # rejected: held the last valid command
            assert by[t].pulse_width_us == good(1).pulse_width_us and by[t].current_ma == good(1).current_ma
        assert by[stamps[8]].pulse_width_us == good(9, 400.0).pulse_width_us
        # /diagnostics reports 7 rejections with a reason
        seven = lambda: [d for d in probe.diags if (d.values.get("rejected"), d.values.get("accepted")) == ("7", "3")]  # noqa: E731
        assert probe.spin_until(seven, 3.0, proc)
        d = seven()[-1]
        assert "frequency_hz[gluteal]" in d.values["last_rejection"]
        assert d.values["rejected[frequency_hz]"] == "2" and d.values["rejected[channels]"] == "1"
        assert d.level == c.DIAG_OK  # the last command was valid again
        assert any(x.level == c.DIAG_WARN and "rejected" in x.message for x in probe.diags)

        marks["checked"] = time.monotonic() - t0
        # emergency stop: latched zero, reset only after release
        probe.estop_pub.publish(c.estop_msg(True))
        assert probe.spin_until(lambda: any(x.values.get("estop_latched") == "true" for x in probe.diags), 3.0, proc)
        probe.send(good(10))
        assert probe.spin_until(lambda: probe.applied_with_stamp(100 * MS), 3.0, proc)
        assert c.stim_command_from_msg(probe.applied_with_stamp(100 * MS)[0]).is_zero()
        assert "refused" in probe.control("reset_estop")            # input still asserted
        probe.estop_pub.publish(c.estop_msg(False))
        assert probe.spin_until(lambda: any(x.values.get("estop_input") == "false" and x.values.get("estop_latched") == "true"
                                            for x in probe.diags[-3:]), 3.0, proc), \
            ([(x.values.get("estop_input"), x.values.get("estop_latched")) for x in probe.diags[-5:]], len(probe.diags), proc.running(), proc.output())
        assert "done" in probe.control("reset_estop")
        probe.send(good(11))                                           # resume: ramps up from zero
        probe.send(good(12))
        assert probe.spin_until(lambda: probe.applied_with_stamp(120 * MS), 3.0, proc)
        assert not c.stim_command_from_msg(probe.applied_with_stamp(120 * MS)[0]).is_zero()

        marks["estop"] = time.monotonic() - t0
        # SIGINT: clean exit 0 with a final all-zero output
        n = len(probe.applied)
        proc.send_signal(signal.SIGINT)
        probe.spin_until(lambda: not proc.running(), 5.0)
        probe.spin_until(lambda: False, 0.2)
        assert proc.wait(1) == 0, proc.output()
        assert len(probe.applied) > n and c.stim_command_from_msg(probe.applied[-1]).is_zero()
        assert "Traceback" not in proc.output()
        print(f"driver ready after {t_ready:.2f} s, {marks}, total {time.monotonic() - t0:.2f} s")
    finally:
        probe.close()


def test_watchdog_runs_on_sim_time(ros_domain, rclpy_context):
    proc = start_driver(ros_domain, "use_sim_time:=true", "clock_publisher:=probe", "watchdog_s:=0.1", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        assert probe.spin_until(lambda: probe.node.count_subscribers(T.CLOCK) > 0, 3.0, proc)
        probe.clock_pub.publish(c.clock_msg(1_000 * MS))
        probe.sim_ns = 1_000 * MS                     # the probe signs on sim time, as the controller would
        probe.spin_until(lambda: False, 0.1)
        probe.send(good(99))             # stamp 0.99 s: consumes the start ramp
        cmd = good(100)  # stamp 1.0 s
        probe.send(cmd)
        # (the jump of sim time from 0 to 1 s may trip the watchdog first: a zero stamped 1 s)
        assert probe.spin_until(lambda: any(not c.stim_command_from_msg(m).is_zero()
                                            for m in probe.applied_with_stamp(1_000 * MS)), 3.0, proc), proc.output()
        assert probe.spin_until(lambda: probe.diags and probe.diags[-1].values["accepted"] == "2", 3.0, proc)
        n_applied, n_diag = len(probe.applied), len(probe.diags)
        # wall time passes, sim time does not: no watchdog
        probe.spin_until(lambda: False, 0.4)
        assert len(probe.applied) == n_applied
        assert len(probe.diags) > n_diag  # diagnostics run on the steady clock
        assert all(d.values["watchdog_tripped"] == "false" for d in probe.diags[n_diag:])
        probe.clock_pub.publish(c.clock_msg(1_050 * MS))
        probe.spin_until(lambda: False, 0.2)
        assert not any(c.time_to_ns(m.header.stamp) > 1_000 * MS for m in probe.applied)
        # sim time passes the watchdog: all zero, stamped with the sim time, reported
        probe.clock_pub.publish(c.clock_msg(1_200 * MS))
        assert probe.spin_until(lambda: any(c.time_to_ns(m.header.stamp) > 1_000 * MS for m in probe.applied), 3.0, proc), \
            proc.output()
        late = [m for m in probe.applied if c.time_to_ns(m.header.stamp) > 1_000 * MS]
        assert c.time_to_ns(late[-1].header.stamp) == 1_200 * MS
        assert c.stim_command_from_msg(late[-1]).is_zero()
        assert probe.spin_until(lambda: any(d.values.get("watchdog_tripped") == "true" and d.level == c.DIAG_ERROR
                                            for d in probe.diags), 3.0, proc)
    finally:
        probe.close()


@contextlib.contextmanager
def _driver_on_the_probes_clock(ros_domain, rclpy_context, ramp_down_s: float):
    """A driver on sim time whose clock_publisher is the probe (connected, hearing /clock), the
    probe, and a node `rogue` of the test's own (no publisher yet); both nodes closed at the end."""
    import rclpy

    proc = start_driver(ros_domain, "use_sim_time:=true", "clock_publisher:=probe", "watchdog_s:=0.1",
                        f"ramp_down_s:={ramp_down_s!r}", "ramp_up_s:=0.01", "rise_rate_max_us_per_s:=10000000.0")
    probe = Probe(rclpy_context, ros_domain.key)
    rogue = rclpy.create_node("rogue", context=rclpy_context)
    try:
        probe.wait_connected(proc)
        assert probe.spin_until(lambda: probe.node.count_subscribers(T.CLOCK) > 0, 3.0, proc)
        yield proc, probe, rogue
    finally:
        rogue.destroy_node()
        probe.close()


def _commanded_tick(probe, sim_ns: int, k: int, rogue_clock=None, rogue_ns: int = 0) -> None:
    """One tick of the probe: its /clock at sim_ns (and a rogue's /clock at rogue_ns), about 10 ms
    of wall spun, then command k (300 us on channel 0) signed at sim_ns."""
    probe.sim_ns = sim_ns
    probe.clock_pub.publish(c.clock_msg(sim_ns))
    if rogue_clock is not None:
        rogue_clock.publish(c.clock_msg(rogue_ns))
    probe.spin_until(lambda: False, 0.01)
    probe.send(good(k, 300.0))


def test_a_second_clock_publisher_stops_the_driver_taking_commands(ros_domain, rclpy_context):
    """On sim time the watchdog and the commands' age follow /clock, which cannot be signed: the
    driver takes commands only while its one publisher is clock_publisher (the probe here).  A
    second /clock publisher (node rogue) is latched as an intrusion: /diagnostics ERROR naming
    /clock and the node, every later valid command refused (counted), and the watchdog ramps the
    output down to zero, never rising, while the rogue's /clock jumps the driver's time about."""
    with _driver_on_the_probes_clock(ros_domain, rclpy_context, 0.2) as (proc, probe, rogue):
        for k in range(1, 30):                 # 10-ms ticks on the probe's /clock, each commanded
            _commanded_tick(probe, k * 10 * MS, k)
        assert probe.spin_until(lambda: any(c.stim_command_from_msg(m).pulse_width_us[0] == 300.0
                                            for m in probe.applied), 3.0, proc), proc.output()
        rogue_clock = rogue.create_publisher(c.Clock, T.CLOCK, qos_for(T.CLOCK))
        ex = probe.ex
        ex.add_node(rogue)
        named = lambda: [d for d in probe.diags if d.values.get("intrusion_topic") == T.CLOCK]  # noqa: E731
        n_applied = len(probe.applied)
        k = 30
        while not named() and k < 3000:        # the graph goes on, and the rogue's /clock 0.4 s ahead
            _commanded_tick(probe, k * 10 * MS, k, rogue_clock, k * 10 * MS + 400 * MS)
            k += 1
        assert named(), f"no intrusion reported in {k - 30} ticks:\n{proc.output()[-2000:]}"
        d = named()[-1]
        assert d.level == c.DIAG_ERROR and d.values["intrusion_node"] == "/rogue", d.values
        refused_then = int(d.values["clock_refused"])
        for j in range(k, k + 60):             # commands go on: refused; the output ramps down
            _commanded_tick(probe, j * 10 * MS, j, rogue_clock, j * 10 * MS + (-300 * MS if j % 2 else 400 * MS))
        assert probe.spin_until(lambda: int(probe.diags[-1].values["clock_refused"]) >= refused_then + 50, 3.0, proc)
        after = [c.stim_command_from_msg(m).pulse_width_us[0] for m in probe.applied[n_applied:]]
        first_low = next((i for i, pw in enumerate(after) if pw < 300.0), None)
        assert first_low is not None and after[-1] == 0.0, after
        falling = after[first_low:]
        sys.stderr.write(f"\n[second /clock at the driver] named after {k - 30} ticks; {len(after)} applied after it "
                         f"came, from {after[0]:.0f} us, ramp {falling[:6]}...; clock_refused "
                         f"{probe.diags[-1].values['clock_refused']}\n")
        assert all(b <= a for a, b in zip(falling, falling[1:])), falling      # never rising


def test_a_clock_intrusion_ramps_down_on_the_steady_clock_while_sim_time_stands_still(ros_domain, rclpy_context):
    """Once a second /clock publisher is named, the driver's ramp no longer follows sim time (the
    stranger's to move): its controlled stop ramps on the steady clock.  Sim time runs at a tenth
    of the wall clock until the intrusion is reported, then stands still: the output still falls
    to zero in >= 20 steps (ramp_down_s 0.5 s, 20-ms steps), never rising."""
    with _driver_on_the_probes_clock(ros_domain, rclpy_context, 0.5) as (proc, probe, rogue):
        k = 1
        while not any(c.stim_command_from_msg(m).pulse_width_us[0] == 300.0 for m in probe.applied) and k < 300:
            _commanded_tick(probe, k * 10 * MS, k)   # 10-ms ticks, each commanded, until the output is up
            k += 1
        assert k < 300, proc.output()[-2000:]
        rogue_clock = rogue.create_publisher(c.Clock, T.CLOCK, qos_for(T.CLOCK))
        probe.ex.add_node(rogue)
        named = lambda: [d for d in probe.diags if d.values.get("intrusion_topic") == T.CLOCK]  # noqa: E731
        n_applied, t0 = len(probe.applied), probe.sim_ns
        for j in range(3000):                  # sim time at a tenth of the wall clock, the rogue's equal
            if named():
                break
            _commanded_tick(probe, t0 + j * MS, k + j, rogue_clock, t0 + j * MS)
        assert named(), proc.output()[-2000:]
        sim_at_named = probe.sim_ns
        assert probe.spin_until(lambda: c.stim_command_from_msg(probe.applied[-1]).is_zero(), 5.0, proc), \
            "sim time stood still and the output did not ramp to zero"
        after = [float(sum(c.stim_command_from_msg(m).pulse_width_us)) for m in probe.applied[n_applied:]]
        start = max(i for i, v in enumerate(after) if i == 0 or after[i - 1] < v) if after else 0
        fall = after[start:]
        steps = sum(1 for a, b in zip(fall, fall[1:]) if b < a)
        sys.stderr.write(f"\n[/clock intrusion, sim time standing still] {fall[0]:.0f} us -> 0 in {steps} steps; "
                         f"sim time {(sim_at_named - t0) / 1e6:.0f} ms after the rogue came\n")
        assert all(b <= a for a, b in zip(fall, fall[1:])), fall
        assert steps >= 20, f"a step to zero, not a ramp: {fall}"
        assert "/clock intrusion: ramping to zero" in proc.output()


def test_watchdog_trips_on_its_deadline_not_a_timer_period_later(ros_domain, rclpy_context):
    """The driver's 20-ms watchdog timer restarts with every accepted command, so it trips at
    the command + watchdog_s of the driver's clock.  On sim time, stepped by 1 ms from a command
    at 1.005 s (off the timer's 20-ms grid from its start): the trip's output (the ramp's start,
    at the deadline) is stamped 1.105 s, not 1.120 s as when the timer kept its own phase, and
    the (instant) ramp's zero follows one timer period later."""
    proc = start_driver(ros_domain, "use_sim_time:=true", "clock_publisher:=probe", "watchdog_s:=0.1", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    t_cmd = 1_005 * MS
    try:
        probe.wait_connected(proc)
        assert probe.spin_until(lambda: probe.node.count_subscribers(T.CLOCK) > 0, 3.0, proc)
        for t in (995 * MS, t_cmd):                   # the first command consumes the start ramp
            probe.clock_pub.publish(c.clock_msg(t))
            probe.sim_ns = t
            probe.spin_until(lambda: False, 0.1)
            probe.send(good(0).with_stamp(t))
            assert probe.spin_until(lambda: probe.applied_with_stamp(t), 3.0, proc), proc.output()
        assert not c.stim_command_from_msg(probe.applied_with_stamp(t_cmd)[-1]).is_zero()
        late = lambda: [c.stim_command_from_msg(m) for m in probe.applied  # noqa: E731
                        if c.time_to_ns(m.header.stamp) > t_cmd]
        for ms in range(1, 150):
            probe.clock_pub.publish(c.clock_msg(t_cmd + ms * MS))
            probe.spin_until(lambda: any(o.is_zero() for o in late()), 0.02)
            if any(o.is_zero() for o in late()):
                break
        out = late()
        assert out and out[-1].is_zero(), proc.output()
        assert t_cmd + 100 * MS <= out[0].stamp_ns <= t_cmd + 102 * MS, [o.stamp_ns for o in out]
        assert out[-1].stamp_ns <= out[0].stamp_ns + 22 * MS
    finally:
        probe.close()


@pytest.mark.parametrize("param, needle", [
    ("watchdog_s:=-1.0", "watchdog_s"),
    ("current_max_ma:=200.0", "current_max_ma"),
    ("backend:=rehastim9", "backend"),
    ("watchdog_s:=fast", "watchdog_s: expected float"),   # an int (1) is accepted as 1.0 s
])
def test_bad_parameters_fail_at_start(ros_domain, param, needle):
    proc = ros_domain.start(python_module_argv("fes_stimulator.node", "--ros-args", "-p", param, "-p",
                                               f"auth_key_file:={ros_domain.key_file}"), name="stim-bad")
    rc = proc.wait(10)
    out = proc.output()
    assert rc == 2, out
    assert "Traceback" not in out
    lines = [ln for ln in out.splitlines() if ln.startswith("fes-stimulator-driver: error:")]
    assert len(lines) == 1 and needle in lines[0], out


def test_estop_latch_survives_a_driver_restart_and_only_the_key_resets_it(ros_domain, rclpy_context):
    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        probe.estop_pub.publish(c.estop_msg(True))
        assert probe.spin_until(lambda: any(x.values.get("estop_latched") == "true" for x in probe.diags), 3.0, proc)
        probe.estop_pub.publish(c.estop_msg(False))          # released, not reset
        assert probe.spin_until(lambda: any(x.values.get("estop_input") == "false" for x in probe.diags[-2:]), 3.0, proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
        assert (ros_domain.log_dir / "driver.estop").exists()
        probe.diags.clear()
        proc2 = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT, name="stim2")
        probe.wait_connected(proc2)
        assert probe.diags[-1].values["estop_latched"] == "true" and probe.diags[-1].level == c.DIAG_ERROR
        probe.applied.clear()
        k = 0
        while len(probe.applied) < 3 and k < 100:      # until the new driver's reader has matched
            k += 1
            probe.send(good(k))
            probe.spin_until(lambda: False, 0.1)
        assert len(probe.applied) >= 3, proc2.output()
        assert all(c.stim_command_from_msg(m).is_zero() for m in probe.applied)   # still stopped
        wrong = auth.Signer(b"\x02" * 32, auth.CONTROL)
        assert "refused: bad_mac" in probe.control("reset_estop", signer=wrong)
        assert "done" in probe.control("reset_estop")
        state = json.loads((ros_domain.log_dir / "driver.estop").read_text())     # the replay state stays
        assert state["latched"] is False and state["control_last_seq"] > 0, state
        for j in range(k + 1, k + 4):
            probe.send(good(j))
        last = (k + 3) * 10 * MS
        assert probe.spin_until(lambda: len(probe.applied_with_stamp(last)) > 0, 3.0, proc2)
        assert not c.stim_command_from_msg(probe.applied_with_stamp(last)[0]).is_zero()
    finally:
        probe.close()


@pytest.mark.parametrize("kind", ["unsigned", "wrong_key", "replayed", "stale", "future"])
def test_unauthorised_commands_never_reach_applied(ros_domain, rclpy_context, kind):
    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        probe.send(good(0, pw=0.0))
        probe.send(good(1))
        assert probe.spin_until(lambda: probe.applied_with_stamp(10 * MS), 3.0, proc)
        n = 20
        wrong = auth.Signer(b"\x03" * 32, auth.COMMAND)
        recorded = probe.signed(c.stim_command_msg(good(2, pw=500.0)))
        for k in range(n):
            msg = c.stim_command_msg(good(100 + k, pw=500.0))
            cmd = c.stim_command_from_msg(msg)
            if kind == "unsigned":
                probe.send(msg=msg, sign=False)
            elif kind == "wrong_key":
                msg.header.frame_id = auth.sign_stimulation(wrong, cmd, probe.now_ns())
                probe.send(msg=msg, sign=False)
            elif kind == "replayed":
                probe.send(msg=recorded, sign=False)       # the same signed message again
            else:
                probe.sim_ns = probe.node.get_clock().now().nanoseconds + (-1 if kind == "stale" else 1) * 2_000_000_000
                probe.send(msg=msg)
            probe.spin_until(lambda: False, 0.02)           # paced: the driver's queue (depth 10) keeps every one
        if kind == "replayed":
            n -= 1                                          # its first copy is authorised
        key = {"wrong_key": "bad_mac"}.get(kind, kind)
        assert probe.spin_until(lambda: probe.diags and probe.diags[-1].values.get(f"auth_rejected[{key}]") == str(n),
                                5.0, proc), {k: v for k, v in probe.diags[-1].values.items() if "auth" in k}
        probe.spin_until(lambda: False, 0.2)
        pw500 = [m for m in probe.applied if max(m.position) >= 500.0]
        assert len(pw500) == (1 if kind == "replayed" else 0), [list(m.position) for m in pw500]
        assert probe.diags[-1].level == c.DIAG_WARN and "unauthorised" in probe.diags[-1].message
    finally:
        probe.close()


def test_fuzzed_signed_commands_to_a_live_driver_never_leave_the_limits(ros_domain, rclpy_context):
    """300 random signed commands (NaN, inf, huge, negative, wrong names and lengths, in range):
    every stimulation/applied the driver publishes is within the device limits."""
    import random
    rng = random.Random(7)
    values = [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e9, 20.0, 130.0, 131.0, 500.0, 501.0, 50.0, 0.5]

    def field(n):
        return [rng.choice(values) if rng.random() < 0.3 else rng.uniform(-10, 600) for _ in range(n)]

    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        n = 300
        for k in range(n):
            names = CHANNELS if rng.random() < 0.8 else tuple(rng.sample(CHANNELS + ("biceps",), rng.randint(3, 6)))
            if k % 3 == 0:                          # in range: pulse widths 0..500 us on good()'s f, i
                msg = c.stim_command_msg(good(k + 1, pw=rng.uniform(0.0, 500.0)))
            else:
                msg = raw(k + 1, name=names, pw=field(rng.choice([5, 5, 5, 4, 6])), f=field(5), i=field(5))
            probe.send(msg=msg)
            probe.spin_until(lambda: False, 0.005)
        assert probe.spin_until(lambda: probe.diags and int(probe.diags[-1].values["accepted"])
                                + int(probe.diags[-1].values["rejected"]) == n, 10.0, proc), probe.diags[-1].values
        probe.spin_until(lambda: False, 0.2)
        bad = [m for m in probe.applied if command_problems(c.stim_command_from_msg(m, check=False), DeviceLimits())]
        d = probe.diags[-1].values
        print(f"\nfuzzed {n} signed commands: {d['accepted']} accepted, {d['rejected']} rejected, "
              f"{len(probe.applied)} applied, {len(bad)} outside the limits")
        assert int(d["accepted"]) > 10 and int(d["rejected"]) > 100 and len(probe.applied) >= n
        assert bad == [] and proc.running()
    finally:
        probe.close()


def test_driver_without_autostart_is_activated_only_by_the_key_holder(ros_domain, rclpy_context, tmp_path):
    """autostart:=false: the driver waits inactive (no output) until an authorised `activate`
    (fes-stim-control); a wrong key is refused; the lifecycle's own services are not offered."""
    from fes_launch.processes import script_argv
    from fes_msgs_py.auth import new_key_file

    proc = start_driver(ros_domain, "autostart:=false", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        assert probe.spin_until(lambda: any(d.values.get("active") == "false" for d in probe.diags), 15.0, proc)
        services = {n for n, _ in probe.node.get_service_names_and_types()}
        assert not any(n.startswith("/stimulator_driver/") and "state" in n for n in services), services
        probe.send(good(1))
        probe.spin_until(lambda: False, 0.3)
        assert probe.applied == []                                   # inactive: nothing out
        wrong = new_key_file(tmp_path / "wrong.key")

        def ctl(key_file, op="activate"):
            r = ros_domain.start(script_argv("fes-stim-control", "fes_launch.stim_control", op, "--key-file",
                                             str(key_file), "--domain-id", str(ros_domain.domain_id)), name="ctl")
            code = r.wait(30)
            return code, r.output()

        code, out = ctl(wrong)
        assert code == 1 and re.search(r"activate #\d+: refused: bad_mac", out), out
        assert probe.spin_until(lambda: probe.diags and probe.diags[-1].values["active"] == "false", 3.0, proc)
        code, out = ctl(ros_domain.key_file)
        assert code == 0 and re.search(r"activate #\d+: done", out), out
        assert probe.spin_until(lambda: probe.diags and probe.diags[-1].values["active"] == "true", 5.0, proc)
        probe.send(good(2, pw=0.0))
        probe.send(good(3))
        assert probe.spin_until(lambda: probe.applied_with_stamp(30 * MS), 3.0, proc)
        assert not c.stim_command_from_msg(probe.applied_with_stamp(30 * MS)[0]).is_zero()
    finally:
        probe.close()
