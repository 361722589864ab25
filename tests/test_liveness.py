"""Issue 23, items 2, 7, 8: the graph keeps advancing (or fails closed, the culprit named) whatever
a stranger's stamps or floods do.

* Stamps ahead (``fes_msgs_py.inputs``): a stamp ahead of the newest one its sender can have sent
  is refused (``stamp_ahead``), in lockstep one a little ahead of the sim clock is held until
  ``/clock`` reaches it; so nothing from the future is answered and the controller's last answered
  stamp never passes the plant's tick.  At core level (every figure exact) and in live graphs.
"""
from __future__ import annotations

import json
import os
import re
import signal
import sys
import threading
import time

import numpy as np
import pytest

from fes_controller_node.core import ControllerCore
from fes_controller_node.strategy import Stimulation
from fes_msgs_py import convert as c
from fes_launch.launch import launched_children
from fes_launch.processes import pid_alive
from fes_launch.stall import StallWatch, stalled_input
from fes_msgs_py.inputs import MAX_HELD, InputPolicy
from fes_plant_node.tick_log import read_plant_log

MS = 1_000_000
S = 1_000 * MS
TICK = 10 * MS                          # 100 Hz
WALL0 = 1_000 * S                       # realtime: the node's wall clock at stamp 0 [ns]
POS, VEL = (0.1, 1.2, -1.3), (0.0, 0.5, 0.2)


class Counting:
    """A stateful strategy: its answer depends on how often it was asked and on the knee angle."""

    name = "counting"
    uses_handle_load = False

    def __init__(self) -> None:
        self.stamps: list[float] = []

    def command(self, m) -> Stimulation:
        self.stamps.append(m.t_s)
        return Stimulation(np.full(5, 100.0 + len(self.stamps) + m.joint_angle_rad[1]), np.full(5, 30.0))


def _core(sim_time: bool) -> tuple[ControllerCore, Counting]:
    strategy = Counting()
    return ControllerCore(strategy, InputPolicy(sim_time=sim_time), start_steady_ns=0), strategy


def _joints(stamp_ns: int, knee: float = POS[1]) -> c.JointState:
    return c.joint_state_msg((POS[0], knee, POS[2]), VEL, stamp_ns)


def _feed(core: ControllerCore, stamp_ns: int, clock_ns: int, knee: float = POS[1]):
    return core.on_joints_input(c.decoded(c.joint_state_from_msg, _joints(stamp_ns, knee)), clock_ns, 0)


def test_lockstep_a_stamp_0p9_s_ahead_is_refused_and_every_tick_is_still_answered():
    core, strategy = _core(sim_time=True)
    for k in range(10):
        assert _feed(core, k * TICK, k * TICK) is not None
    assert _feed(core, 9 * TICK + 900 * MS, 9 * TICK, knee=0.0) is None      # the stranger's
    answered = [_feed(core, k * TICK, k * TICK) for k in range(10, 100)]
    assert all(cmd is not None and cmd.stamp_ns == k * TICK for k, cmd in zip(range(10, 100), answered))
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.ignored == 0 and core.answered == 100
    assert "0.9 s ahead of the newest possible" in core.joints_in.last_rejection


def test_lockstep_a_stamp_just_ahead_of_the_clock_is_held_never_answered_early():
    """Within max_stamp_ahead_s (50 ms) a stamp ahead of /clock is held; the plant's next ticks are
    answered in order (the old code answered it and then ignored every tick up to it: a stall)."""
    core, strategy = _core(sim_time=True)
    assert _feed(core, 0, 0) is not None
    assert _feed(core, 35 * MS, 0, knee=0.0) is None                    # 3.5 ticks ahead: held
    assert core.joints_in.held == 1 and core.answered == 1
    for k in (1, 2, 3):
        assert core.on_clock(k * TICK, 0) == []                         # nothing due yet
        cmd = _feed(core, k * TICK, k * TICK)
        assert cmd is not None and cmd.stamp_ns == k * TICK
    released = core.on_clock(4 * TICK, 0)                               # /clock passed it: released
    assert [cmd.stamp_ns for cmd in released] == [35 * MS]
    cmd = _feed(core, 4 * TICK, 4 * TICK)
    assert cmd is not None and cmd.stamp_ns == 4 * TICK
    assert core.ignored == 0 and core.answered == 6 and sum(core.joints_in.rejected.values()) == 0


def test_lockstep_a_tick_that_overtook_its_clock_is_answered_when_the_clock_comes():
    """The plant's own data arriving before its /clock (or a replayed bag's periodic clock) is held,
    then answered as soon as /clock comes: the same commands as in order."""
    core, _ = _core(sim_time=True)
    ref, _ = _core(sim_time=True)
    got, expected = [], []
    for k in range(20):
        expected.append(_feed(ref, k * TICK, k * TICK))
        if k % 2:
            assert _feed(core, k * TICK, (k - 1) * TICK) is None       # data before its /clock
            got += core.on_clock(k * TICK, 0)
        else:
            got.append(_feed(core, k * TICK, k * TICK))
    assert got == expected and core.joints_in.held == 10


def test_lockstep_the_held_inputs_are_bounded():
    core, _ = _core(sim_time=True)
    _feed(core, 0, 0)
    for i in range(MAX_HELD + 5):
        _feed(core, 1 + i * 1000, 0)                                    # distinct stamps, 1 us apart
    assert core.joints_in.held == MAX_HELD and core.joints_in.rejected["stamp_ahead"] == 5


def test_realtime_a_stamp_0p9_s_ahead_is_refused_and_every_tick_is_still_answered():
    core, _ = _core(sim_time=False)
    for k in range(10):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert _feed(core, 9 * TICK + 900 * MS, WALL0 + 9 * TICK + 2 * MS, knee=0.0) is None
    for k in range(10, 100):
        cmd = _feed(core, k * TICK, WALL0 + k * TICK + MS)
        assert cmd is not None and cmd.stamp_ns == k * TICK
    assert core.joints_in.rejected["stamp_ahead"] == 1 and core.ignored == 0 and core.answered == 100


def test_realtime_a_delayed_message_does_not_make_the_next_ones_look_ahead():
    """The ahead reference is the smallest offset (least delayed message): after a message 300 ms
    late, the next on-time ones (300 ms 'ahead' of an offset learned from the late one) pass."""
    core, _ = _core(sim_time=False)
    for k in range(5):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert _feed(core, 5 * TICK, WALL0 + 5 * TICK + 300 * MS) is not None        # 300 ms late
    for k in range(6, 40):
        assert _feed(core, k * TICK, WALL0 + k * TICK + MS) is not None
    assert sum(core.joints_in.rejected.values()) == 0 and core.answered == 40


def test_realtime_the_start_handshake_and_a_caught_up_burst_pass():
    """Tick 0 republished every 0.5 s for 2 s (plant time stands still), then ticks on the wall
    clock, then a late timer's burst of 5 ticks published at once: nothing refused."""
    core, _ = _core(sim_time=False)
    for i in range(5):
        assert _feed(core, 0, WALL0 + i * 500 * MS + MS) is not None         # the same stamp: cached
    lag = 2_000 * MS
    for k in range(1, 30):
        assert _feed(core, k * TICK, WALL0 + lag + k * TICK + MS) is not None
    burst_wall = WALL0 + lag + 35 * TICK                                       # 5 ticks late, at once
    for k in range(30, 35):
        assert _feed(core, k * TICK, burst_wall) is not None
    assert sum(core.joints_in.rejected.values()) == 0 and core.repeated == 4


# ------------------------------------------------------------------ live graphs (fes-launch)
RATE_HZ = 50.0


class Stranger:
    """A node on the graph's domain that watches joint_states and, once a stamp reaches at_s of
    run time, publishes one joint_states of its own stamped ahead_s after it (knee 0: a patient
    standing straight, which would change PDMR's answer)."""

    def __init__(self, ctx, at_s: float, ahead_s: float, sim_time: bool) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from fes_msgs_py import topics as T
        from fes_msgs_py.qos import qos_for, subscription_qos

        self.node = rclpy.create_node("stranger", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(c.JointState, T.JOINT_STATES, qos_for(T.JOINT_STATES))
        self.node.create_subscription(c.JointState, T.JOINT_STATES, self._on_joints,
                                      subscription_qos(T.JOINT_STATES, sim_time, depth=1))    # the newest
        self.node.create_subscription(T.msg_type(T.SHOULDER_STATE), T.SHOULDER_STATE,
                                      lambda _m: None, qos_for(T.SHOULDER_STATE))   # --wait-for-subscribers counts it
        self.identified = False       # the controller named every publisher (this one too): /diagnostics
        self.node.create_subscription(c.DiagnosticArray, T.DIAGNOSTICS, self._on_diag, qos_for(T.DIAGNOSTICS))
        self.at_ns, self.ahead_ns = round(at_s * 1e9), round(ahead_s * 1e9)
        self.sim_time = sim_time
        self.first_ns: int | None = None
        self.sent: list[int] = []                       # the stamps sent
        self.stop = threading.Event()

    def _on_joints(self, msg) -> None:
        stamp = c.time_to_ns(msg.header.stamp)
        if self.first_ns is None:
            self.first_ns = stamp
        if self.sent or stamp - self.first_ns < self.at_ns:         # once (its own message comes back too)
            return
        if self.pub.get_subscription_count() < 2 or not self.identified:   # the controller's reader and its
            return              # own, and the controller knows it (else: untrusted_publisher); the next tick
        # realtime: the plant's stamps trail the wall clock by its start handshake (tick 0
        # republished, HARDWARE.md), and the controller judges "ahead" against the wall clock:
        # stamped 0.9 s after a lagging plant stamp, the message was not ahead at all (seen: lag
        # 0.9 s with --rt off). 0.9 s ahead of both is ahead of the controller's reference.
        fake = (stamp if self.sim_time else max(stamp, time.time_ns())) + self.ahead_ns
        self.pub.publish(_joints(fake, knee=0.0))
        self.sent.append(fake)

    def _on_diag(self, msg) -> None:
        for d in c.diagnostics_from_msg(msg):
            if d.name.startswith("controller") and "inputs_identified" in d.values:
                self.identified = d.values["inputs_identified"] == "true"

    def run(self) -> None:
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.05)


def _with_stranger(launch, rclpy_context, tmp_path, mode: str, ahead_s: float, duration_s: float):
    """The stranger is a sensor driver the controller trusts by name (``input_trust: publishers``,
    the swap recipe's third-party driver that cannot sign): its stamp, not its signature, is what
    is judged (unsigned in signed trust it would be refused as ``unauthenticated`` first)."""
    stranger = Stranger(rclpy_context, at_s=0.3, ahead_s=ahead_s, sim_time=mode == "lockstep")
    thread = threading.Thread(target=stranger.run, daemon=True)
    thread.start()
    ticks = tmp_path / "ticks.npz"
    trust = tmp_path / "trust.yaml"
    trust.write_text("controller:\n  ros__parameters:\n    input_trust: publishers\n"
                     "    input_publishers: plant,arm_model,stranger\n")
    try:
        # --rt off: on SCHED_FIFO the lockstep graph runs flat out on both cores and starves this
        # (SCHED_OTHER) process, so the stranger saw a stale stamp and its "0.9 s ahead" arrived late
        # (CI: ignored as an old stamp, never judged ahead). The stamp check is the subject, not RT.
        proc = launch("--mode", mode, "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration", str(duration_s),
                      "--tick-log", str(ticks), "--log-dir", str(tmp_path / "run"), "--params-file", str(trust),
                      "--rt", "off", "--wait-for-subscribers", "1")     # tick 0 once the stranger is matched
        code = proc.wait(120)
    finally:
        stranger.stop.set()
        thread.join(5)
    ctl = json.loads((tmp_path / "run" / "fes-controller-node.exit.json").read_text())["final"]
    return proc, code, stranger, ticks, ctl


def test_lockstep_one_joint_states_0p9_s_ahead_changes_nothing(launch, rclpy_context, tmp_path):
    """Issue 23 item 2: one joint_states stamped 0.9 s ahead into a lockstep PDMR run used to become
    the controller's last answered stamp and stall the graph for good; now it is refused and the
    run is bit-identical to the in-process run."""
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run

    # lockstep runs ~8x faster than real time: the stranger sends only once the controller's
    # /diagnostics (1 s period) say it is identified (CI: 4 s, never sent)
    duration = 10.0
    proc, code, stranger, ticks, ctl = _with_stranger(launch, rclpy_context, tmp_path, "lockstep", 0.9, duration)
    assert code == 0, proc.output()[-3000:]
    assert len(stranger.sent) == 1, "the stranger never saw the controller's reader matched"
    cols, stats = read_plant_log(str(ticks))
    trace = run(make_strategy("pdmr", rate_hz=RATE_HZ), RunConfig(duration, RATE_HZ))
    worst = float(np.max(np.abs(cols["applied_pw_us"] - np.array(trace.applied_pw_us))))
    sys.stderr.write(f"\nlockstep, joint_states 0.9 s ahead at t = 0.3 s: controller stamp_ahead "
                     f"{ctl['joint_states_rejected_stamp_ahead']} (held {ctl['joint_states_held_ahead']}), ignored {ctl['ignored_old_stamps']}, "
                     f"{stats['ticks']} ticks, republished {stats['republished']}, largest difference {worst} us\n")
    # adopted, the fake would have made every plant tick up to 1.2 s old: none answered, the graph
    # stalled (the old bug). Every tick answered is what the full, bit-identical run shows;
    # ignored_old_stamps is no figure of it: it also counts each handle_wrench that reached the
    # controller after the next joint_states was answered (PDMR does not wait for it; 0-9 seen)
    assert int(ctl["joint_states_rejected_stamp_ahead"]) == 1
    assert stats["finished"] and stats["ticks"] == round(duration * RATE_HZ)
    assert worst == 0.0


def test_realtime_one_joint_states_0p9_s_ahead_is_refused_and_no_tick_goes_unanswered(launch, rclpy_context,
                                                                                        tmp_path):
    """Realtime: it used to silence the controller for 0.9 s (11 ticks at zero stimulation: every
    plant tick older than it ignored); now it is refused and no plant tick is ignored."""
    proc, code, stranger, ticks, ctl = _with_stranger(launch, rclpy_context, tmp_path, "realtime", 0.9, 2.0)
    assert code == 0, proc.output()[-3000:]
    assert len(stranger.sent) == 1, "the stranger never saw the controller's reader matched"
    log, stats = read_plant_log(str(ticks))
    longest = _longest_run(log["missed_applied"])
    sys.stderr.write(f"\nrealtime, joint_states 0.9 s ahead at t = 0.3 s: controller stamp_ahead "
                     f"{ctl['joint_states_rejected_stamp_ahead']}, ignored {ctl['ignored_old_stamps']}, "
                     f"answered {ctl['answered']} of {stats['ticks']} plant ticks, longest run of ticks "
                     f"without stimulation/applied {longest}\n")
    assert int(ctl["joint_states_rejected_stamp_ahead"]) == 1
    # adopted, the fake would make 0.9 s of plant ticks (45) older than the last answer: none of them
    # answered, 45 ticks in a row without a command.  On the default scheduler beside a busy suite a
    # woken controller also skips ticks (18 of 100 once), but scattered: the run in a row is judged
    assert longest < 0.9 * RATE_HZ / 5


def _longest_run(flags) -> int:
    """The most consecutive True values in flags."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


# ------------------------------------------------------------------ the stall watchdog (item 7)
def test_stall_watch_counts_only_a_running_plant_without_new_ticks():
    watch = StallWatch(2.0)
    assert watch.stalled_s({"state": "waiting for the graph", "ticks": 0}, 0.0) is None
    assert watch.stalled_s({"state": "waiting for the graph", "ticks": 0}, 10.0) is None   # not started
    assert watch.stalled_s({"state": "running", "ticks": 0}, 10.0) is None
    assert watch.stalled_s({"state": "running", "ticks": 0}, 12.0) is None                  # exactly 2 s
    assert watch.stalled_s({"state": "running", "ticks": 0}, 12.5) == 2.5
    assert watch.stalled_s({"state": "running", "ticks": 7}, 13.0) is None                  # a tick came
    watch.restart(20.0)                                # fes-launch was not scheduled from 13 to 20 s
    assert watch.stalled_s({"state": "running", "ticks": 7}, 21.0) is None
    assert watch.stalled_s({"state": "running", "ticks": 7}, 22.5) == 2.5


def test_stalled_input_names_the_node_that_did_not_answer():
    graph = {"plant", "arm_model", "controller", "stimulator_driver"}
    plant = {"ticks": 30, "stamp_ns": 600_000_000, "waiting_for": "handle_wrench, stimulation/applied"}
    diag = {"arm_model": {"last_stamp_ns": 580_000_000}, "controller": {"last_answered_stamp_ns": 580_000_000}}
    text = stalled_input(plant, diag, graph)
    assert text == ("the plant waits at tick 30 (t = 0.600 s) for handle_wrench from arm_model (its last answer: "
                    "0.580 s); stimulation/command from controller (its last answer: 0.580 s)")
    plant["waiting_for"] = "stimulation/applied"
    diag["controller"]["last_answered_stamp_ns"] = 600_000_000
    assert stalled_input(plant, diag, graph).endswith("for stimulation/applied from stimulator_driver (the "
                                                      "controller answered the tick)")
    diag["controller"]["last_answered_stamp_ns"] = 1_500_000_000
    assert "it answered 1.500 s, ahead of the plant's tick" in stalled_input(plant, diag, graph)
    assert "no controller in the graph" in stalled_input(plant, {}, graph - {"controller"})


def _stalled_run(launch, tmp_path, *args: str):
    proc = launch("--mode", "lockstep", "--rate-hz", str(RATE_HZ), "--strategy", "pdmr", "--duration", "30",
                  "--log-dir", str(tmp_path / "run"), *args)
    return proc


def _wait_line(proc, needle: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while needle not in proc.output():
        assert proc.running() or needle in proc.output(), proc.output()[-3000:]
        assert time.monotonic() < deadline, f"no {needle!r}:\n{proc.output()[-3000:]}"
        time.sleep(0.05)


def test_a_lockstep_graph_without_a_controller_stalls_and_is_named(launch, tmp_path):
    """Nothing answers the plant's stimulation/applied: the stall is named after --stall-timeout,
    exit 1 (it used to run until killed)."""
    proc = _stalled_run(launch, tmp_path, "--without", "controller", "--stall-timeout", "1.5")
    code = proc.wait(90)
    out = proc.output()
    m = re.search(r"lockstep stalled: no tick for ([\d.]+) s \(--stall-timeout 1.5 s\): the plant waits at tick 0 "
                  r"\(t = 0.000 s\) for stimulation/applied: no controller in the graph", out)
    assert code == 1 and m, out[-3000:]
    assert float(m.group(1)) >= 1.5
    sys.stderr.write(f"\nlockstep without a controller: {m.group(0)}; exit {code}\n")


def test_a_stopped_arm_model_is_named_as_the_stalled_input(launch, tmp_path):
    """The arm model SIGSTOPped mid-run (its hang would be seen only after --hang-timeout 30 s): the
    stall names handle_wrench and the arm model after --stall-timeout 3 s, exit 1."""
    proc = _stalled_run(launch, tmp_path, "--stall-timeout", "3", "--hang-timeout", "30")
    _wait_line(proc, "graph up", 90.0)
    pid = launched_children(proc.output())["arm"]
    _wait_line(proc, "running: t = ", 60.0)            # the plant ticks (its 1 s progress line)
    os.killpg(pid, signal.SIGSTOP)
    try:
        code = proc.wait(60)
    finally:
        if pid_alive(pid):
            os.killpg(pid, signal.SIGCONT)
    out = proc.output()
    m = re.search(r"lockstep stalled: no tick for ([\d.]+) s \(--stall-timeout 3 s\): the plant waits at tick "
                  r"(\d+) \(t = ([\d.]+) s\) for handle_wrench from arm_model \(its last answer: (none yet|[\d.]+ s)\)"
                  r"$", out, re.MULTILINE)
    assert code == 1 and m, out[-3000:]
    tick, t_s, last = int(m.group(2)), float(m.group(3)), m.group(4)     # last: its last /diagnostics' figure
    assert t_s == pytest.approx(tick / RATE_HZ) and (last == "none yet" or float(last[:-2]) < t_s)
    sys.stderr.write(f"\narm model SIGSTOP in lockstep: {m.group(0)}; exit {code}\n")


# ------------------------------------------------------------------ floods (item 8)
def test_raw_header_reads_stamp_and_tag_without_deserializing():
    from rclpy.serialization import serialize_message

    from fes_msgs_py.shoulder import ShoulderLoad
    from fes_msgs_py.stimulation import StimulationCommand

    cmd = StimulationCommand.from_arrays([500.0] * 5, [50.0] * 5, [130.0] * 5, 1_234_567_890_123)
    assert c.raw_header(serialize_message(c.stim_command_msg(cmd, ""))) == (1_234_567_890_123, True)
    signed = serialize_message(c.stim_command_msg(cmd, "fes-auth1 seq=1 sent=2 mac=ab"))
    assert c.raw_header(signed) == (1_234_567_890_123, False)
    assert c.from_raw(signed, c.JointState).header.frame_id == "fes-auth1 seq=1 sent=2 mac=ab"
    assert c.raw_header(serialize_message(c.shoulder_load_msg(ShoulderLoad(1.0, 2.0, 3.0), 20 * MS))) == (20 * MS, False)
    bad = c.JointState()
    bad.header.stamp.nanosec = 1_000_000_000                         # malformed: left to the decoder
    assert c.raw_header(serialize_message(bad)) is None
    assert c.raw_header(b"\x00\x00" + signed[2:]) is None             # not little-endian CDR
    assert c.raw_header(signed[:12]) is None


def test_plant_sorts_out_a_flood_from_the_header_as_the_full_path_would_count_it():
    from fes_plant_node.loop import PlantLoop

    loop = PlantLoop("lockstep", 50.0, 1.0)
    assert loop.sorted_out(0) and loop.stale == 1       # nothing published yet: nothing can answer
    loop.published(0)
    assert loop.sorted_out(20 * MS) and loop.stale == 2              # not the current tick
    assert not loop.sorted_out(0)                                    # the current tick: decoded
    assert loop.sorted_out(0, unsigned_applied=True) and loop.applied_rejected == 1
    assert loop.applied_last_rejection.startswith("unsigned")
    rt = PlantLoop("realtime", 50.0, 1.0)
    assert rt.sorted_out(0) and rt.stale == 1                        # before tick 0: in realtime too
    rt.published(0)
    assert not rt.sorted_out(20 * MS) and rt.stale == 1              # realtime holds any applied


def test_driver_counts_an_unsigned_command_sorted_out_from_its_header(tmp_path):
    from fes_stimulator.node import PARAMETERS, build_driver
    from fes_msgs_py.auth import new_key_file

    values = {p.name: p.default for p in PARAMETERS}
    values.update(auth_key_file=str(new_key_file(tmp_path / "k")), estop_state_file=str(tmp_path / "e.estop"))
    driver = build_driver(values, lambda cmd: None)
    driver.activate(0)
    driver.on_unsigned_command(1_000)
    values = driver.health(1_000).values
    assert values["auth_rejected"] == "1" and values["auth_rejected[unsigned]"] == "1"


def test_a_lockstep_run_under_a_flood_is_bit_identical_with_the_default_hang_timeout(launch, ros_domain, tmp_path):
    """A stranger process floods stimulation/command, stimulation/applied and handle_wrench (unsigned
    maximum commands, a 2 kN load, stamped at the plant's ticks) for the whole of a lockstep PDMR run
    under fes-launch's default --hang-timeout: exit 0 (no node's /diagnostics fell 3 s behind), the
    driver's watchdog never fired, the flood reached both nodes, and the run is bit-identical to the
    in-process run."""
    from fes_controller_node.strategies import make_strategy
    from fes_launch.flood import FLOOD_TOPICS
    from fes_launch.processes import python_module_argv
    from fes_sim.runner import RunConfig, run

    # 2 s took 0.27 s of wall: the plant matched the flood after its run (CI: 0 rejected); tick 0 now
    # waits for the flood's writers on the plant's inputs, and 10 s gives the driver's reader time too
    duration = 10.0
    flood = ros_domain.start(python_module_argv("fes_launch.flood", "publish", "--domain-id", str(ros_domain.domain_id),
                                                "--seconds", "300"), name="flood")
    ticks = tmp_path / "ticks.npz"
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration", str(duration),
                  "--tick-log", str(ticks), "--log-dir", str(tmp_path / "run"), "--rt", "off",
                  "--wait-for-publishers", "1")
    code = proc.wait(180)
    flood.send_signal(signal.SIGINT)
    flood.wait(30)
    # the flood's own end too: a flood that died or stalled leaves the plant short of its writers
    assert code == 0, proc.output()[-3000:] + f"\n----- flood (rc {flood.returncode}) -----\n" + flood.output()[-1500:]
    sent = json.loads([ln for ln in flood.output().splitlines() if ln.startswith("{")][-1])["sent"]
    cols, stats = read_plant_log(str(ticks))
    trace = run(make_strategy("pdmr", rate_hz=RATE_HZ), RunConfig(duration, RATE_HZ))
    worst = float(np.max(np.abs(cols["applied_pw_us"] - np.array(trace.applied_pw_us))))
    drv = json.loads((tmp_path / "run" / "fes-stimulator-driver.exit.json").read_text())
    plant = json.loads((tmp_path / "run" / "fes-plant-node.exit.json").read_text())
    diag = {k: r["published"].get("/diagnostics", 0) for k, r in (("driver", drv), ("plant", plant))}
    sys.stderr.write(f"\nflood of {sum(sent.values())} messages on {', '.join(FLOOD_TOPICS)}: lockstep {stats['ticks']} "
                     f"ticks in {stats['wall_s']:.2f} s wall, republished {stats['republished']}; driver rejected "
                     f"{drv['final']['auth_rejected']}, watchdog trips {drv['final']['watchdog_trips']}; plant rejected "
                     f"applied {stats['applied_rejected']}, stale {stats['stale_inputs']}; /diagnostics published "
                     f"{diag}; largest difference {worst} us\n")
    assert int(drv["final"]["auth_rejected[unsigned]"]) > 0 and stats["applied_rejected"] > 0
    assert int(drv["final"]["watchdog_trips"]) == 0
    assert stats["finished"] and worst == 0.0


def test_a_stall_timeout_below_two_diagnostics_periods_is_refused(launch):
    proc = launch("--mode", "lockstep", "--stall-timeout", "0.5")
    assert proc.wait(60) == 2
    assert "fes-launch: error: --stall-timeout must be at least 1 s (two of the plant's /diagnostics periods), got 0.5" \
        in proc.output()


def test_fes_bench_flood_times_a_quiet_and_a_flooded_run(ros_domain):
    """The benchmark's pair (timing is printed, never asserted): both runs complete, the flood
    reached the graph, the flooded run lost no tick to a republish."""
    from fes_launch.processes import script_argv

    proc = ros_domain.start(script_argv("fes-bench", "fes_sim.bench", "flood", "--duration", "0.5"), name="bench")
    assert proc.wait(300) == 0, proc.output()[-3000:]
    r = json.loads([ln for ln in proc.output().splitlines() if ln.startswith("{")][-1])
    assert r["benchmark"] == "flood" and r["flooded_ticks"] == 25 and r["flooded_over_quiet"] > 0
    assert all(n > 0 for n in r["flood_sent"].values()) and int(r["driver_auth_rejected"]) > 0
    assert r["driver_watchdog_trips"] == "0" and set(r["loadavg"]) == {"before", "after"}
    sys.stderr.write(f"\nfes-bench flood (0.5 s): quiet {r['quiet_wall_s']:.2f} s, flooded {r['flooded_wall_s']:.2f} s, "
                     f"x{r['flooded_over_quiet']:.2f}, republished {r['flooded_republished']}, load {r['loadavg']}\n")


def test_check_budget_allows_its_rate_and_burst_and_counts_the_rest():
    from fes_stimulator.check_budget import CheckBudget

    b = CheckBudget(100.0, burst=5)
    assert [b.take(0) for _ in range(7)] == [True] * 5 + [False] * 2 and b.limited == 2
    assert b.take(10 * MS) and not b.take(10 * MS)                 # 10 ms at 100/s: one more
    assert sum(b.take(k * MS) for k in range(20, 1020)) == 100    # a second of 1000 tries: 100 pass
    with pytest.raises(ValueError, match="rate_per_s > 0"):
        CheckBudget(0.0, 1)
