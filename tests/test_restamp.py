"""A realtime plant restamps each copy of tick 0 it republishes (issue 24 item 4): the stamps stay
on the wall clock, the signed tags announce the run's start (``auth``'s ``start``), and the
controller, the arm model, the IMU estimator and the report count the run from the copy the
plant went on from - no stateful part is asked twice for tick 0, no pattern starts early.

The live test starts ``fes-launch`` through the ``launch`` fixture (own ROS_DOMAIN_ID,
localhost discovery; every child killed by its pid at teardown, also on failure)."""
from __future__ import annotations

import os
import re
import signal
import sys
import threading
import time

import numpy as np
import pytest

from arm_model_node.arm import ArmModel
from arm_model_node.core import ArmCore
from fes_controller_node.core import ControllerCore
from fes_controller_node.strategy import OpenLoop
from fes_imu_estimator.core import EstimatorCore
from fes_msgs_py import auth, signed
from fes_msgs_py import convert as c
from fes_msgs_py.inputs import InputPolicy
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_msgs_py.stimulation import stimulation_command
from fes_msgs_py.timebase import RunStart, tick_ns
from fes_plant_node.loop import PlantLoop

MS = 1_000_000
WALL = 1_766_000_000 * 1_000 * MS        # a wall-clock stamp of December 2025 [ns]
KEY = bytes(range(32))
POS, VEL = (0.1, 1.2, -1.3), (0.0, 0.5, 0.2)


# ------------------------------------------------------------------------------ the tag
def test_a_tag_carries_the_start_and_the_mac_covers_it():
    signer = auth.Signer(KEY, signed.JOINT_STATES, seq_start=10)
    msg = signed.sign(signer, c.joint_state_msg(POS, VEL, WALL + 20 * MS), WALL + 21 * MS, WALL)
    tag = signed.split_frame(msg.header.frame_id)[1]
    assert re.fullmatch(rf"fes-auth1 seq=11 sent={WALL + 21 * MS} start={WALL} mac=[0-9a-f]{{64}}", tag)
    assert signed.run_start(msg.header.frame_id) == WALL == c.joint_state_from_msg(msg).run_start_ns
    verifier = auth.Verifier(KEY, signed.JOINT_STATES, 1.0, 1.0)
    assert signed.problem(verifier, msg, WALL + 22 * MS) is None
    forged = c.joint_state_msg(POS, VEL, WALL + 20 * MS)
    forged.header.frame_id = tag.replace(f"start={WALL}", f"start={WALL + 500 * MS}").replace("seq=11", "seq=12")
    assert signed.problem(verifier, forged, WALL + 22 * MS).startswith("bad_mac")    # a moved start is caught
    plain = signed.sign(auth.Signer(KEY, signed.JOINT_STATES), c.joint_state_msg(POS, VEL, 0), 0)
    assert signed.run_start(plain.header.frame_id) is None and " start=" not in plain.header.frame_id
    assert signed.run_start("ankle") is None and auth.tag_start("fes-auth1 seq=1 sent=2 start=x mac=ab") is None


def test_run_start_follows_the_announced_start_and_else_the_first_stamp():
    run = RunStart()
    assert run.seconds(WALL, WALL) == 0.0
    assert run.seconds(WALL + 500 * MS, WALL + 500 * MS) == 0.0          # tick 0 restamped
    assert run.seconds(WALL + 520 * MS) == tick_ns(1, 50.0) * 1e-9       # kept without an announcement
    first = RunStart()
    assert first.seconds(WALL + 7 * MS) == 0.0 and first.seconds(WALL + 27 * MS) == tick_ns(1, 50.0) * 1e-9


# ----------------------------------------------------------------------------- the plant
def _answer(loop: PlantLoop, stamp: int, now: int) -> bool:
    loop.on_load(ShoulderLoad(1.0, 2.0, 3.0), stamp, now)
    return loop.on_applied(stimulation_command([100.0, 0, 0, 0, 0], [30.0, 0, 0, 0, 0], stamp), now)


def test_realtime_plant_restamps_tick_0_and_goes_on_from_the_copy_answered():
    loop = PlantLoop("realtime", 50.0, duration_s=0.2)
    loop.start_stamps(WALL)
    loop.published(0)
    loop.start_stamps(WALL + 500 * MS)                   # republished 0.5 s later, restamped
    loop.published(500 * MS)
    assert loop.stamp_ns == WALL + 500 * MS and loop.republished == 1
    assert not _answer(loop, WALL, 510 * MS) and loop.stale == 2       # the first copy's answer: too late
    with pytest.raises(RuntimeError, match="not after the last start"):
        loop.start_stamps(WALL + 400 * MS)
    assert _answer(loop, WALL + 500 * MS, 520 * MS)                    # the newest copy's: the handshake
    loop.advance(520 * MS)
    assert loop.stamp_ns == WALL + 500 * MS + tick_ns(1, 50.0)
    with pytest.raises(RuntimeError, match="while tick 0 is not answered"):
        loop.start_stamps(WALL + 600 * MS)
    for k in range(1, 10):
        loop.published((520 + 20 * k) * MS)
        _answer(loop, loop.stamp_ns, (521 + 20 * k) * MS)
        loop.advance((522 + 20 * k) * MS)
    cols, stats = loop.log_arrays(), loop.stats()
    assert stats["stamp_epoch_ns"] == WALL + 500 * MS and loop.deadline_misses == 0
    assert cols["latency_ns"].tolist() == [-1] + [MS] * 9              # tick 0's copies never timed
    with pytest.raises(RuntimeError):
        PlantLoop("lockstep", 50.0).start_stamps(WALL)


def test_lockstep_republish_keeps_its_stamp():
    loop = PlantLoop("lockstep", 50.0, duration_s=0.1)
    loop.published(0)
    loop.published(500 * MS)
    assert loop.stamp_ns == 0 and loop.republished == 1 and _answer(loop, 0, 501 * MS)


# ------------------------------------------------------------------------- the answering nodes
def _joints(stamp: int, start: int | None):
    msg = c.joint_state_msg(POS, VEL, stamp)
    if start is not None:
        msg = signed.sign(auth.Signer(KEY, signed.JOINT_STATES), msg, stamp, start)
    return c.joint_state_from_msg(msg)


class _Counting(OpenLoop):
    """open_loop, counting the times it is asked (a stateful strategy must be asked once per tick)."""

    def __init__(self) -> None:
        super().__init__()
        self.asked: list[float] = []

    def command(self, m):
        self.asked.append(m.t_s)
        return super().command(m)


def test_controller_answers_a_restamped_tick_0_from_its_cache_and_times_the_run_from_it():
    strategy = _Counting()
    core = ControllerCore(strategy, InputPolicy(sim_time=False))
    late = 500 * MS
    first = core.on_joints_input(_joints(WALL, WALL), WALL + MS, 0)
    again = core.on_joints_input(_joints(WALL + late, WALL + late), WALL + late + MS, 0)
    assert first is not None and again is not None and again.stamp_ns == WALL + late
    assert again.pulse_width_us == first.pulse_width_us and core.answered == 1 and core.repeated == 1
    pulses = [first.pulse_width_us]
    for k in range(1, 151):
        stamp = WALL + late + tick_ns(k, 50.0)
        cmd = core.on_joints_input(_joints(stamp, WALL + late), stamp + MS, 0)
        assert cmd is not None and cmd.stamp_ns == stamp
        pulses.append(cmd.pulse_width_us)
    assert strategy.asked == [tick_ns(k, 50.0) * 1e-9 for k in range(151)]    # once per tick, from the copy
    lockstep = ControllerCore(OpenLoop())                 # plant time from 0: the in-process pattern
    assert pulses == [lockstep.on_joints(_joints(tick_ns(k, 50.0), 0)).pulse_width_us for k in range(151)]
    assert max(p[0] for p in pulses) > 0.0                # the ramp started within the 3 s


def test_arm_model_answers_a_restamped_tick_0_at_run_time_0():
    arm = ArmModel()
    core = ArmCore(arm, InputPolicy(sim_time=False))
    state = ShoulderState(0.2, 0.9, 0.3, 0.05, -0.1, 0.2)
    at0 = core.on_shoulder(state, WALL, WALL)
    copy = core.on_shoulder(state, WALL + 500 * MS, WALL + 500 * MS)
    later = core.on_shoulder(state, WALL + 500 * MS + tick_ns(50, 50.0), WALL + 500 * MS)
    assert copy == (at0[0], WALL + 500 * MS) and at0[0] == arm.load(0.0, state)
    assert later[0] == arm.load(1.0, state) != at0[0]


def test_imu_estimator_steps_its_filter_once_for_tick_0_and_passes_the_start_on():
    from fes_imu_estimator.estimator import SegmentAngleEstimator
    from fes_msgs_py.imu import SEGMENTS
    from fes_plant_node.imu import IDEAL_IMU, ImuModel

    chain, g = (0.45, 0.50, 0.50), 9.81
    model = ImuModel(IDEAL_IMU, chain, g)
    mounts = tuple(f * length for f, length in zip(IDEAL_IMU.mount_fractions, chain))
    stepped: list[int] = []
    est = SegmentAngleEstimator(chain, mounts, g)
    step = est.step
    est.step = lambda samples, stamp: stepped.append(stamp) or step(samples, stamp)   # type: ignore[method-assign]
    core = EstimatorCore(est, InputPolicy(sim_time=False))
    pose = ((0.26, -1.57, -0.06), (0, 0, 0), (0, 0, 0))

    def feed(stamp: int, start: int):
        return [core._on_sample(seg, smp, stamp, start) for seg, smp in zip(SEGMENTS, model.sample(*pose, stamp))][-1]

    first, copy = feed(WALL, WALL), feed(WALL + 500 * MS, WALL + 500 * MS)
    tick1 = feed(WALL + 520 * MS, WALL + 500 * MS)
    assert copy == (first[0], WALL + 500 * MS, WALL + 500 * MS) and core.repeated == 1
    assert tick1[1:] == (WALL + 520 * MS, WALL + 500 * MS) and stepped == [WALL, WALL + 520 * MS]


def test_the_report_counts_the_run_from_the_announced_start():
    from bags.report import _run_origin

    starts = {WALL: WALL, WALL + 500 * MS: WALL + 500 * MS, WALL + 520 * MS: WALL + 500 * MS}
    joints = {s: _joints(s, a) for s, a in starts.items()}
    assert _run_origin(joints, sorted(joints), lockstep=False) == (WALL + 500 * MS, 1)
    unsigned = {s: _joints(s, None) for s in starts}
    assert _run_origin(unsigned, sorted(unsigned), lockstep=False) == (WALL, 0)
    assert _run_origin({0: _joints(0, None)}, [0], lockstep=True) == (0, 0)


# ------------------------------------------------------------------------------ a live graph
class Watcher:
    """A node on the graph's domain that records (send wall time, stamp, start) of every
    joint_states and the pulse widths of every stimulation/command; its joint_states reader
    (made by :meth:`start`) is the one subscriber ``--wait-for-subscribers 1`` holds tick 0 for.

    The send time is the middleware's source timestamp: the plant's own wall clock as its writer
    sent the message, not this process's arrival time (a pytest worker starved beside two busy
    loops and the graph's SCHED_FIFO nodes took 190 ms to read a tick: that measured the watcher)."""

    def __init__(self, ctx) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node("watcher", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.joints: list[tuple[int, int, int | None]] = []
        self.commands: dict[int, tuple[float, ...]] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)

    def start(self) -> None:
        """Subscribe (the plant's tick 0 goes out once these are matched) and spin."""
        from fes_msgs_py import topics as T
        from fes_msgs_py.qos import qos_for, subscription_qos

        self.node.create_subscription(c.JointState, T.JOINT_STATES, self._on_joints,
                                      subscription_qos(T.JOINT_STATES, False, depth=100))
        self.node.create_subscription(T.msg_type(T.SHOULDER_STATE), T.SHOULDER_STATE, lambda _m: None,
                                      qos_for(T.SHOULDER_STATE))
        self.node.create_subscription(c.JointState, T.STIM_COMMAND, self._on_command, qos_for(T.STIM_COMMAND))
        self.thread.start()

    def _on_joints(self, msg, info) -> None:
        self.joints.append((info["source_timestamp"], c.time_to_ns(msg.header.stamp), c.run_start_of(msg)))

    def _on_command(self, msg) -> None:
        cmd = c.stim_command_from_msg(msg, check=False)
        self.commands.setdefault(cmd.stamp_ns, cmd.pulse_width_us)

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.05)

    def copies_of_tick_0(self) -> int:
        """joint_states received of tick 0 (each copy announces its own stamp as the start)."""
        return sum(1 for _, stamp, start in self.joints if stamp == start)


def test_realtime_stamps_stay_on_the_wall_clock_after_republished_tick_0(launch, rclpy_context, tmp_path):
    """The controller is stopped (SIGSTOP) before tick 0, so the plant republishes it twice
    (0.5 s apart); resumed, the controller answers the queued copies: the run goes on from the
    newest, its stamps on the wall clock within a tick of that copy's answer (the time the
    graph took to answer it, 10-50 ms; before the restamp they trailed by the whole handshake,
    1 s here, on top) - the wall clock of the plant's own sends (``Watcher``) - and open_loop's
    pattern is timed from that
    copy (the commands equal the in-process pattern at every tick's run time)."""
    from fes_launch.launch import launched_children
    from fes_plant_node.tick_log import read_plant_log

    rate_hz, tick_ms = 50.0, 20.0
    watcher = Watcher(rclpy_context)
    proc = launch("--mode", "realtime", "--strategy", "open_loop", "--rate-hz", str(rate_hz), "--duration", "3",
                  "--tick-log", str(tmp_path / "ticks.npz"), "--log-dir", str(tmp_path / "run"),
                  "--wait-for-subscribers", "1",
                  "--hang-timeout", "15")     # the controller is stopped on purpose: not to be named hung
    deadline = time.monotonic() + 120.0
    only_watcher = re.compile(r"waiting for the graph \(joint_states subscribers (\d+)/(\d+), "
                              r"shoulder_state subscribers (\d+)/(\d+)\): ")

    def matched_but_the_watcher() -> bool:    # the plant's own matched counts: controller and arm in
        return any(int(m[0]) == int(m[1]) - 1 and int(m[2]) == int(m[3]) - 1
                   for m in only_watcher.findall(proc.output()))

    while not matched_but_the_watcher():
        assert proc.running() and time.monotonic() < deadline, proc.output()[-3000:]
        time.sleep(0.02)
    controller = launched_children(proc.output())["controller"]
    os.kill(controller, signal.SIGSTOP)              # before the watcher lets tick 0 go out
    try:
        watcher.start()
        while watcher.copies_of_tick_0() < 3:        # published, republished twice, unanswered
            assert proc.running() and time.monotonic() < deadline, proc.output()[-3000:]
            time.sleep(0.01)
    finally:
        os.kill(controller, signal.SIGCONT)
    try:
        code = proc.wait(120)
    finally:
        watcher.stop.set()
        watcher.thread.join(5)
    assert code == 0, proc.output()[-3000:]
    cols, stats = read_plant_log(str(tmp_path / "ticks.npz"))
    epoch = stats["stamp_epoch_ns"]
    ticks = [(wall, stamp) for wall, stamp, start in watcher.joints if start == epoch and stamp > epoch]
    trail_ms = np.array([(wall - stamp) / 1e6 for wall, stamp in ticks])
    copies = sorted({stamp for _, stamp, start in watcher.joints if stamp == start})
    handshake_ms = (copies[-1] - copies[0]) / 1e6
    # the answer to the copy the run went on from: its send to tick 1's (the plant publishes tick 1
    # when tick 0's inputs are in, and ticks on from there: the stamps trail by this - a tick)
    seen = {stamp: wall for wall, stamp, _ in reversed(watcher.joints)}
    answer_ms = (seen[epoch + tick_ns(1, rate_hz)] - seen[epoch]) / 1e6
    ref = ControllerCore(OpenLoop())
    want = {epoch + tick_ns(k, rate_hz): ref.on_joints(_joints(tick_ns(k, rate_hz), 0)).pulse_width_us
            for k in range(stats["ticks"] + 1)}
    got = {s: pw for s, pw in watcher.commands.items() if s in want}
    wrong = [s for s, pw in got.items() if pw != want[s]]
    sys_msg = (f"\nrealtime, controller stopped for tick 0: {len(copies)} copies of tick 0 over {handshake_ms:.0f} ms "
               f"(plant republished {stats['republished']}), then {stats['ticks']} ticks; stamps trail the "
               f"plant's send times by median {np.median(trail_ms):.2f} ms, p90 {np.percentile(trail_ms, 90):.2f} ms "
               f"(the last copy answered in {answer_ms:.1f} ms); "
               f"{len(got)} commands compared with the in-process pattern, {len(wrong)} differ\n")
    sys.stderr.write(sys_msg)
    assert len(copies) >= 3 and stats["republished"] >= 2 and handshake_ms >= 900.0
    assert epoch in copies                                             # the run went on from a copy
    assert len(ticks) > 0.8 * stats["ticks"] and -tick_ms < np.median(trail_ms) < answer_ms + tick_ms, sys_msg
    assert len(got) > 0.8 * stats["ticks"] and not wrong, sys_msg
    assert any(pw[0] > 0 for pw in got.values())                     # the ramp (from 1 s) is in the 3 s
