"""The controlled stop and the operator's authority bound to one driver instance (issue 23).

* Controlled stop: when a node dies, or fes-launch / the driver gets SIGINT or SIGTERM, the
  driver ramps every channel to zero over ``ramp_down_s`` (0.5 s) and then exits; the recorder
  keeps recording meanwhile.  Figures from the recorded ``stimulation/applied``: how long the
  fall took, in how many steps, and that it never rose.
* Nonce and replay state: a ``reset_estop`` sniffed from one driver instance and replayed to a
  restarted one is refused (``replayed``), the stop stays latched, the refusal is counted.

Graphs run under fes-launch through conftest's ``launch`` fixture, drivers alone through
``ros_domain`` (own ROS_DOMAIN_ID, localhost discovery, every process stopped at teardown).
"""
from __future__ import annotations

import json
import signal
import sys
import time

import numpy as np
import pytest

from fes_launch.launch import launched_children
from fes_msgs_py import auth
from fes_msgs_py import convert as c
from fes_msgs_py.stimulation import StimulationCommand, zero_command
from fes_stimulator.driver import StimulatorDriver
from fes_stimulator.estop_store import EstopStore
from fes_stimulator.ramps import RampParams
from fes_stimulator.safety import SafetyGate
from fes_stimulator.backend import SimBackend

from test_launch_supervision import _wait, _wait_for
from test_stim_node_integration import INSTANT, Probe, good, start_driver

MS = 1_000_000
RATE_HZ = 50.0
#: The ramp fes-launch's driver runs (RampParams' default) and what the recorded fall must show.
RAMP_DOWN_S = RampParams().ramp_down_s
MIN_FALL_S = 0.4
MIN_STEPS = 20


# ------------------------------------------------------------------------------ core (no ROS)
def _driver(ramp_down_s: float = 0.5):
    out: list[StimulationCommand] = []
    gate = SafetyGate(watchdog_s=0.1, ramps=RampParams(ramp_down_s=ramp_down_s, ramp_up_s=1e-6,
                                                       rise_rate_max_us_per_s=1e7))
    drv = StimulatorDriver(gate, SimBackend(), on_output=out.append)
    drv.activate(0)
    drv.on_command(good(0, pw=0.0), 0)                 # consumes the start ramp
    drv.on_command(good(1, pw=400.0), 10 * MS)
    return drv, out


def test_controlled_stop_ramps_linearly_to_zero_and_takes_no_command():
    drv, out = _driver()
    assert drv.gate.output.pulse_width_us[0] == 400.0
    t0 = 1_000 * MS                                    # the stop's own clock (steady)
    assert drv.begin_stop(t0)
    levels = [drv.stop_step(t0 + k * 20 * MS, 20 * MS + k).pulse_width_us[0] for k in range(30)]
    assert levels[0] == 400.0 and levels[-1] == 0.0
    assert all(b <= a for a, b in zip(levels, levels[1:])), levels          # never rises
    n_zero = levels.index(0.0)
    assert n_zero == 25 - 1 or n_zero == 25, levels                          # 0.5 s in 20-ms steps
    assert levels[12] == pytest.approx(400.0 * (1 - 12 * 0.02 / 0.5))       # linear
    assert drv.on_command(good(2, pw=500.0), t0 + 100 * MS) is None         # no command during the stop
    assert drv.on_tick(t0 + 100 * MS) is None
    assert drv.health(t0).values["stopping"] == "true"


def test_controlled_stop_continues_a_watchdog_ramp_from_its_level_and_an_estop_zeroes_at_once():
    drv, out = _driver()
    trip = drv.on_tick(10 * MS + 100 * MS + 200 * MS)     # the watchdog ramp, 0.2 s in: 60 % left
    assert trip is not None and trip.pulse_width_us[0] == pytest.approx(240.0)
    assert drv.begin_stop(5_000 * MS)
    first = drv.stop_step(5_000 * MS, 0).pulse_width_us[0]
    assert first == pytest.approx(240.0)                  # from where the output was, not from 400 us
    assert drv.stop_step(5_100 * MS, 0).pulse_width_us[0] < first
    drv.on_estop(True, 0)
    assert drv.stop_step(5_120 * MS, 0).is_zero()         # the e-stop beats the ramp


def test_nothing_to_ramp_when_inactive_or_zero():
    drv, _ = _driver()
    drv.on_command(zero_command(30 * MS), 30 * MS)
    assert drv.gate.output.is_zero() and not drv.begin_stop(0)
    drv.deactivate(40 * MS)
    assert not drv.begin_stop(0)


def test_estop_state_file_keeps_the_replay_state_and_fails_closed(tmp_path):
    store = EstopStore(tmp_path / "d.estop")
    assert not store.latched() and store.control_last_seq() is None
    store.store_control_seq(41)
    assert not store.latched() and store.control_last_seq() == 41
    store.latch("fes/estop asserted")
    assert store.latched() and store.control_last_seq() == 41
    store.clear()
    assert not store.latched() and store.control_last_seq() == 41          # the seq outlives the latch
    (tmp_path / "d.estop").write_bytes(b"\xff\x00 not json")
    assert store.latched()                                                  # unreadable: latched
    (tmp_path / "d.estop").write_text(json.dumps({"latched_at_unix_s": 1.0, "reason": "old format"}))
    assert store.latched()


def test_control_signed_for_another_driver_instance_is_refused_as_replayed(tmp_path):
    key = b"\x01" * 32
    from fes_stimulator.driver import Authority
    store = EstopStore(tmp_path / "d.estop")
    first = StimulatorDriver(SafetyGate(), SimBackend(), authority=Authority(key), estop_store=store)
    signer = auth.Signer(key, auth.CONTROL)
    text = auth.control_text(signer, "reset_estop", first.authority.nonce, time.time_ns())
    assert first.on_control(*auth.parse_control(text)) == (True, "emergency stop was not latched")
    first.on_estop(True, 0)
    first.on_estop(False, 0)
    restarted = StimulatorDriver(SafetyGate(), SimBackend(), authority=Authority(key), estop_store=store)
    assert restarted.authority.nonce != first.authority.nonce
    assert restarted.authority.control.last_seq == first.authority.control.last_seq    # restored
    ok, why = restarted.on_control(*auth.parse_control(text))          # the sniffed message, at once
    assert not ok and why.startswith("replayed: signed for another instance"), why
    assert restarted.gate.status().estop_latched and store.latched()
    assert restarted.authority.control.counts.rejected["replayed"] == 1
    stale = auth.control_text(signer, "reset_estop", restarted.authority.nonce, time.time_ns() - 1_100 * MS)
    assert restarted.on_control(*auth.parse_control(stale))[1].startswith("stale")   # window 1 s
    fresh = auth.control_text(signer, "reset_estop", restarted.authority.nonce, time.time_ns())
    assert restarted.on_control(*auth.parse_control(fresh))[0] and not store.latched()


# ------------------------------------------------------------------------ live driver (ROS)
def test_sniffed_reset_estop_replayed_to_a_restarted_driver_is_refused_still_latched_counted(
        ros_domain, rclpy_context):
    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        assert "done" in probe.control("reset_estop")            # the operator's reset, sniffed
        sniffed = probe.last_control_text
        probe.estop_pub.publish(c.estop_msg(True))
        assert probe.spin_until(lambda: any(x.values.get("estop_latched") == "true" for x in probe.diags), 3.0, proc)
        probe.estop_pub.publish(c.estop_msg(False))
        assert probe.spin_until(lambda: probe.diags[-1].values.get("estop_input") == "false", 3.0, proc)
        first_nonce = probe.nonce()
        proc.send_signal(signal.SIGKILL)
        proc.wait(5)
        probe.diags.clear()
        proc2 = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT, name="stim2")
        probe.wait_connected(proc2)
        # the old instance's last /diagnostics may still be queued here (a starved test process):
        # wait for the new instance's nonce, then it is the newest
        assert probe.spin_until(lambda: any(d.values.get("control_nonce") not in (None, "", first_nonce)
                                            for d in probe.diags), 30.0, proc2), probe.diags[-3:]
        assert probe.nonce() != first_nonce
        t_replay = time.monotonic()
        answer = probe.control("reset_estop", text=sniffed)       # the nonce is judged before the age
        replay_s = time.monotonic() - t_replay
        last = probe.diags[-1].values
        probe.applied.clear()
        for k in range(1, 4):
            probe.send(good(k))
        assert probe.spin_until(lambda: len(probe.applied) >= 3, 3.0, proc2)
        sys.stderr.write(f"\nsniffed reset_estop replayed to the restarted driver (answered in {replay_s:.2f} s): "
                         f"{answer}; control_rejected[replayed] {last['control_rejected[replayed]']}, "
                         f"estop_latched {last['estop_latched']}; {len(probe.applied)} commands applied as zero\n")
        assert "refused: replayed: signed for another instance" in answer, answer
        assert last["estop_latched"] == "true" and last["control_rejected[replayed]"] == "1", last
        assert all(c.stim_command_from_msg(m).is_zero() for m in probe.applied)      # still stopped
        assert json.loads((ros_domain.log_dir / "driver.estop").read_text())["latched"] is True
    finally:
        probe.close()


def test_driver_alone_ramps_down_on_sigterm(ros_domain, rclpy_context):
    """SIGTERM to a driver run alone: the output falls to zero over ramp_down_s in 25 steps of
    20 ms (steady clock), never rising, then the driver exits 0."""
    proc = start_driver(ros_domain, "watchdog_s:=5.0", "ramp_up_s:=0.000001", "rise_rate_max_us_per_s:=10000000.0")
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        probe.send(good(0, pw=0.0))                  # consumes the start ramp
        probe.send(good(1, pw=400.0))
        assert probe.spin_until(lambda: probe.applied_with_stamp(10 * MS), 3.0, proc)
        n0 = len(probe.applied)
        t_sig = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert probe.spin_until(lambda: any(c.stim_command_from_msg(m).is_zero() for m in probe.applied[n0:]),
                                5.0, proc) or not proc.running()
        assert proc.wait(10) == 0, proc.output()
        probe.spin_until(lambda: False, 0.1)
        ramp = [(c.time_to_ns(m.header.stamp) / 1e9, c.stim_command_from_msg(m).pulse_width_us[0])
                for m in probe.applied[n0:]]             # each step stamped with the driver's clock
        levels = [pw for _, pw in ramp]
        zero_at = levels.index(0.0)
        fall_s = ramp[zero_at][0] - ramp[0][0]
        steps = sum(1 for a, b in zip(levels, levels[1:zero_at + 1]) if b < a)
        sys.stderr.write(f"\ndriver SIGTERM: {levels[0]:.0f} us -> 0 in {steps} steps over {fall_s:.3f} s "
                         f"(its stamps; exit {time.monotonic() - t_sig:.2f} s after the signal)\n")
        assert 300.0 < levels[0] <= 400.0, levels         # the first step comes right after the signal
        assert all(b <= a for a, b in zip(levels, levels[1:])), levels
        assert steps >= MIN_STEPS and fall_s >= MIN_FALL_S
    finally:
        probe.close()


# ------------------------------------------------------------------------ under fes-launch
def _applied_from_bag(bag) -> tuple[np.ndarray, np.ndarray]:
    """(stamp [ns], total pulse width [us]) of every recorded stimulation/applied, in the order
    the recorder received them.  The stamp (the bag's publish time), not the recorder's receive
    time, tells what was sent after the signal: a starved recorder receives pre-signal messages
    late; the controlled stop's messages carry the driver's own clock."""
    from bags.reader import open_bag
    from fes_msgs_py import topics as T
    rows = [(m.log_time_ns, m.publish_time_ns, float(sum(msg.position)))
            for m, msg in open_bag(bag).decoded(["/" + T.STIM_APPLIED])]
    rows.sort(key=lambda r: r[0])       # stable: messages of one log time stay in the bag's order
    return np.array([r[1] for r in rows]), np.array([r[2] for r in rows])


def _fall(t_ns: np.ndarray, total: np.ndarray, t_signal_ns: int) -> tuple[float, int, bool, float]:
    """The recorded fall after the signal (t_ns: the messages' stamps): (seconds from its peak to
    the first zero, strict decreases, never rose after the peak, the peak [us]).  The peak: the highest of the first 10
    messages after the signal (commands in flight when the signal came)."""
    after = np.flatnonzero(t_ns >= t_signal_ns)
    assert after.size > MIN_STEPS, f"only {after.size} applied messages recorded after the signal"
    head = after[:10]
    i_peak = int(head[np.argmax(total[head])])
    seq = total[i_peak:]
    zeros = np.flatnonzero(seq == 0.0)
    assert zeros.size, "stimulation never reached zero in the recording"
    i_zero = int(zeros[0])
    fall = seq[:i_zero + 1]
    steps = int(np.count_nonzero(np.diff(fall) < 0))
    never_rose = bool(np.all(np.diff(seq) <= 1e-9))
    return (t_ns[i_peak + i_zero] - t_ns[i_peak]) / 1e9, steps, never_rose, float(total[i_peak])


def _run_and_signal(launch, tmp_path, victim: str, sig: int):
    bag = tmp_path / "run.mcap"
    proc = launch("--mode", "realtime", "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration", "4",
                  "--record", str(bag), "--log-dir", str(tmp_path / "run"))
    _wait_for(proc, "graph up", 120.0)
    plant_log = tmp_path / "run" / "plant.log"
    deadline = time.monotonic() + 60.0
    while "realtime ticks from now" not in (plant_log.read_text() if plant_log.exists() else ""):
        assert proc.running() and time.monotonic() < deadline, proc.output()[-3000:]
        time.sleep(0.02)
    time.sleep(1.2)                            # into PDMR's stimulation (seat-off at about 1.3 s)
    t_sig = time.time_ns()
    if victim == "fes-launch":
        proc.send_signal(sig)
    else:
        import os
        os.kill(launched_children(proc.output())[victim], sig)
    code = _wait(proc, 60.0)
    return proc, code, bag, t_sig


@pytest.mark.parametrize("victim,sig,expected_code", [("controller", signal.SIGKILL, 1),
                                                      ("fes-launch", signal.SIGTERM, 128 + signal.SIGTERM)])
def test_under_fes_launch_stimulation_ramps_down_after_a_fault_or_sigterm(launch, tmp_path, victim, sig,
                                                                          expected_code):
    proc, code, bag, t_sig = _run_and_signal(launch, tmp_path, victim, sig)
    out = proc.output()
    assert code == expected_code, out[-3000:]
    assert "stimulator stopped in" in out and "controlled stop" in out, out[-3000:]
    t_ns, total = _applied_from_bag(bag)
    fall_s, steps, never_rose, peak = _fall(t_ns, total, t_sig)
    stop_line = next(ln for ln in out.splitlines() if "stimulator stopped in" in ln)
    sys.stderr.write(f"\n{victim} {signal.Signals(sig).name} under fes-launch: recorded stimulation/applied "
                     f"falls from {peak:.0f} us (sum) to zero in {steps} steps over {fall_s:.3f} s, never rising: "
                     f"{never_rose}; {stop_line.split(': ', 1)[1]}\n")
    assert peak > 0.0, "no stimulation when the signal came: the test saw nothing"
    assert never_rose, "stimulation rose during the stop"
    assert steps >= MIN_STEPS, f"a step to zero, not a ramp: {steps} steps"
    assert fall_s >= MIN_FALL_S, f"the fall took {fall_s:.3f} s"


def _stop_heard(launch, rclpy_context, tmp_path, mode: str, duration: str, kill):
    """A PDMR run (mode, duration) beside an observer of the driver's stimulation/applied in this
    process; once 10 stimulating ones are heard, kill(proc) (its value is returned).  Then the fall
    heard from the kill on: (proc, kill's value, the values [us, sum of the channels] from the one
    before the kill, the fall's start in them, the fall to the first final zero, its strict steps)."""
    import numpy as np
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import subscription_qos
    from test_intrusion import Stranger, _fall_to_zero

    # total pulse width [us] of each stimulation/applied, in order, through a reader 1000 deep: with
    # the graph's depth 10, the observer (this process, starved beside two busy loops) lost the older
    # messages of a burst and heard a lagging tail of pre-kill values as a rise, or a ramp without
    # its middle as a step.  Which were sent after the kill is judged by their DDS source timestamps,
    # not by how many this process had read when it killed (it read the queued pre-kill ones later)
    heard: list[float] = []
    with Stranger(rclpy_context, "observer", T.STIM_APPLIED, None, lambda msg: heard.append(float(sum(msg.position))),
                  listen_qos=subscription_qos(T.STIM_APPLIED, False, depth=1000)) as observer:
        proc = launch("--mode", mode, "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration", duration,
                      "--log-dir", str(tmp_path / "run"))
        _wait_for(proc, "graph up", 120.0)
        deadline = time.monotonic() + 60.0
        while sum(1 for total in heard if total > 0) < 10:        # into PDMR's stimulation, heard here
            assert proc.running() and time.monotonic() < deadline, proc.output()[-3000:]
            time.sleep(0.005)
        killed_ns = time.time_ns()           # [ns, system clock, as the source timestamps]
        result = kill(proc)
        time.sleep(0.2)                      # the last messages in flight
    sent_ns = np.array(observer.heard_source_ns[:len(heard)])
    killed_at = int(np.searchsorted(sent_ns, killed_ns))       # the first one sent after the kill
    after = np.array(heard[max(killed_at - 1, 0):])
    peak, zero_from = _fall_to_zero(after)
    assert zero_from < after.size, f"stimulation never reached zero after the kill: {after[-30:]}"
    fall = after[peak:zero_from + 1]
    return proc, result, after, peak, fall, int(np.count_nonzero(np.diff(fall) < 0))


def test_sigkill_of_fes_launch_still_ramps_the_stimulation_down(launch, rclpy_context, tmp_path):
    """fes-launch SIGKILLed during PDMR's stimulation (realtime): the kernel sends every child its
    parent-death signal, SIGKILL, but the driver SIGINT, so it runs its controlled stop.  Its
    stimulation/applied, as an observer in this process hears them (the recorder dies with the
    launcher), falls to zero in >= 20 steps, never rising, and the orphaned driver exits."""
    from fes_launch.processes import pid_alive

    def kill(proc) -> int:
        driver = launched_children(proc.output())["stimulator"]
        proc.send_signal(signal.SIGKILL)
        deadline = time.monotonic() + 30.0
        while pid_alive(driver) and time.monotonic() < deadline:
            time.sleep(0.05)
        return driver

    _, driver, after, peak, fall, steps = _stop_heard(launch, rclpy_context, tmp_path, "realtime", "6", kill)
    assert not pid_alive(driver), "the orphaned driver did not exit"
    sys.stderr.write(f"\nfes-launch SIGKILL: the driver's stimulation/applied after it falls from {fall[0]:.0f} us "
                     f"(sum) to zero in {steps} steps ({after.size} heard from the kill on); the driver exited\n")
    assert peak <= 10, f"stimulation fell, rose, then fell again after the kill: {after[:40]}"
    assert fall[0] > 0 and steps >= MIN_STEPS, f"a step to zero, not a ramp: {fall}"


def test_lockstep_controller_sigkill_ramps_down_on_the_drivers_steady_clock(launch, rclpy_context, tmp_path):
    """Lockstep PDMR, the controller SIGKILLed during stimulation: sim time stops with the graph
    (no command answers the plant's tick), so the driver's watchdog on sim time never trips;
    fes-launch stops the driver first, whose controlled stop ramps on its steady clock.  Its
    stimulation/applied, heard in this process in their order, fall to zero in >= 20 steps,
    never rising; exit 1 naming the controller."""
    import os

    def kill(proc) -> int:
        os.kill(launched_children(proc.output())["controller"], signal.SIGKILL)
        return _wait(proc, 60.0)

    proc, code, after, peak, fall, steps = _stop_heard(launch, rclpy_context, tmp_path, "lockstep", "120", kill)
    out = proc.output()
    assert code == 1 and "controller (pid" in out and "died" in out, out[-3000:]
    assert "controlled stop" in out, out[-3000:]
    sys.stderr.write(f"\nlockstep controller SIGKILL: the driver's stimulation/applied fall from {fall[0]:.0f} us (sum) "
                     f"to zero in {steps} steps ({after.size} heard from the kill on, peak at {peak})\n")
    assert peak <= 10, f"stimulation fell, rose, then fell again after the kill: {after[:40]}"
    assert fall[0] > 0 and steps >= MIN_STEPS, f"a step to zero, not a ramp: {fall}"


# ------------------------------------------------------------------------ fes-stim-control
def test_stim_control_takes_only_the_drivers_own_answer_and_repeats_the_estop_until_acknowledged(
        ros_domain, rclpy_context):
    """A stranger subscribes to fes/estop and fes/stimulator_control: with no driver, `estop` is
    not acknowledged (exit 3, after --timeout) and `reset-estop` finds no driver (exit 1) - the
    old tool took the stranger's subscription for the driver and said the e-stop was published.
    With the driver: `estop`, `release`, `reset-estop` each acknowledged by it (exit 0)."""
    from fes_launch.processes import script_argv
    from fes_msgs_py import topics as T
    from fes_msgs_py.qos import qos_for

    stranger = Probe(rclpy_context, None)
    heard: list = []
    stranger.node.create_subscription(c.String, T.STIM_CONTROL, heard.append, qos_for(T.STIM_CONTROL))
    stranger.node.create_subscription(c.Bool, T.ESTOP, heard.append, qos_for(T.ESTOP))

    def ctl(op: str, timeout_s: float = 1.5):
        argv = [op, "--domain-id", str(ros_domain.domain_id), "--timeout", str(timeout_s)]
        if op == "reset-estop":
            argv += ["--key-file", str(ros_domain.key_file)]
        r = ros_domain.start(script_argv("fes-stim-control", "fes_launch.stim_control", *argv), name=f"ctl-{op}")
        while r.running():
            stranger.spin_until(lambda: False, 0.05)      # the stranger answers discovery meanwhile
        return r.wait(1), r.output()

    try:
        code, out = ctl("estop", 6.0)      # long enough for the stranger to discover it (1.5 s at load 6)
        assert code == 3 and "estop: no acknowledgement from stimulator_driver" in out, out
        sends = int(out.split(" sent on")[0].rsplit("(", 1)[1])
        assert heard and sends >= 5, (len(heard), out)                  # the stranger got them, repeated
        code, out = ctl("reset-estop")
        assert code == 1 and "no stimulator driver 'stimulator_driver'" in out, out
        proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT)
        stranger.wait_connected(proc)
        results = {op: ctl(op, 10.0) for op in ("estop", "release", "reset-estop")}
        sys.stderr.write("\nfes-stim-control with a stranger listening, no driver: estop exit 3 after "
                         f"{sends} sends; with the driver: " + "; ".join(
                             f"{op} exit {code_}: {out_.strip().splitlines()[-1]}"
                             for op, (code_, out_) in results.items()) + "\n")
        assert results["estop"][0] == 0 and "estop acknowledged by stimulator_driver" in results["estop"][1]
        assert results["release"][0] == 0 and "release acknowledged" in results["release"][1]
        assert results["reset-estop"][0] == 0 and "reset_estop #" in results["reset-estop"][1] \
            and ": done: emergency stop reset" in results["reset-estop"][1], results["reset-estop"][1]
    finally:
        stranger.close()
