"""Faults injected into a running graph, each with the figure that shows the chain fails closed.

The realtime graphs here are started node by node, apart from the launcher (so nothing
supervises them: what happens is the nodes' own doing), with the launcher's own arguments
(``Launch.commands``).  Every test runs in its own ``ros_domain`` (own ROS_DOMAIN_ID,
localhost discovery); every process is stopped by its PID at teardown, also on failure.
"""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

import numpy as np
import pytest

from fes_graph.run_records import RUN_DIR_ENV
from fes_launch.launch import Launch, build_parser
from fes_msgs_py import auth
from fes_msgs_py import convert as c
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for
from fes_msgs_py.stimulation import StimulationCommand
from fes_plant_node.tick_log import read_plant_log

RATE_HZ = 50.0
TICK_MS = 1000.0 / RATE_HZ


def start_graph(ros_domain, tmp_path, strategy: str, duration_s: float, mode: str = "realtime",
                without: tuple[str, ...] = (), launch_args: tuple[str, ...] = ()):
    """The four nodes as fes-launch would start them (same parameters, plus fes-launch's
    launch_args, e.g. a --params-file), each by the test."""
    args = build_parser().parse_args(["--mode", mode, "--strategy", strategy, "--rate-hz", str(RATE_HZ),
                                      "--duration", str(duration_s), "--log-dir", str(tmp_path / "run"),
                                      "--domain-id", str(ros_domain.domain_id), *launch_args])
    launch = Launch(args)
    launch.nodes = [n for n in launch.nodes if n not in without]
    env = {RUN_DIR_ENV: str(launch.run_dir)}        # the nodes' exit records go there
    procs = {c.key: ros_domain.start(c.argv(), name=c.key, extra_env=env) for c in launch.commands()}
    return launch, procs


def wait_for(pred, timeout_s: float, what: str, procs=None) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            out = "\n".join(f"--- {k}:\n{p.output()[-1500:]}" for k, p in (procs or {}).items())
            pytest.fail(f"timeout waiting for {what}\n{out}")
        time.sleep(0.02)


def tick_of(stats: dict, mono_ns: int) -> float:
    """The plant tick (fractional) at a monotonic time (plant time keeps pace with the wall clock)."""
    return (mono_ns - stats["started_monotonic_ns"]) / (TICK_MS * 1e6)


def stimulating(cols) -> np.ndarray:
    return cols["applied_pw_us"].max(axis=1) > 0


#: Ticks a loaded plant may process late (a tick processed late starts the device timeout's
#: clock late, or sees SIGCONT's first message early): 250 ms, in ticks, added to the bounds
#: (seen: 160 ms with the load average at 6 on 2 cores).
LATE_TICKS = round(250.0 / TICK_MS)


def first_use_of(cols, k: int) -> int:
    """The first tick at which the plant integrated the stimulation/applied it held at tick k.

    The plant's device timeout runs from the *arrival* of the last valid applied message, and on
    a loaded machine the driver's last messages arrive some ticks after the signal: the tick a
    message was first used is the latest it can have arrived (``input_stamp_ns`` is the stamp
    of the applied command integrated at each tick, held ones included).
    """
    stamps = cols["input_stamp_ns"]
    return int(np.flatnonzero(stamps == stamps[k])[0])


def run_and_kill(ros_domain, tmp_path, victim: str, sig: int, at_s: float, duration_s: float = 4.0,
                 resume_after_s: float | None = None):
    """Realtime PDMR graph; signal `victim` at_s after the plant started; the plant's log."""
    launch, procs = start_graph(ros_domain, tmp_path, "pdmr", duration_s)
    plant = procs["plant"]
    wait_for(lambda: "realtime ticks from now" in plant.output(), 60.0, "the plant's realtime ticks", procs)
    time.sleep(at_s)
    t_sig = time.monotonic_ns()
    procs[victim].send_signal(sig)
    if resume_after_s is not None:
        time.sleep(resume_after_s)
        procs[victim].send_signal(signal.SIGCONT)
    wait_for(launch.plant_log.exists, duration_s + 30.0, "the plant's log (written when the run ends)", procs)
    cols, stats = read_plant_log(str(launch.plant_log))
    assert 0 < tick_of(stats, t_sig) < stats["ticks"], "the signal did not fall into the realtime ticks"
    return launch, procs, cols, stats, t_sig


def test_driver_sigkill_apart_from_launcher_device_stops_within_timeout(ros_domain, tmp_path):
    launch, procs, cols, stats, t_kill = run_and_kill(ros_domain, tmp_path, "stimulator", signal.SIGKILL, 1.2)
    k_kill = tick_of(stats, t_kill)
    on = stimulating(cols)
    assert on[: int(k_kill)].any(), "no stimulation before the kill: the test saw nothing"
    zero_from = next(k for k in range(int(k_kill), len(on)) if not on[k:].any())
    k_last = first_use_of(cols, zero_from)          # the dead driver's last message arrived by then
    delay_ms = (zero_from - k_last) * TICK_MS
    sys.stderr.write(f"\ndriver SIGKILL at tick {k_kill:.1f}, its last applied used from tick {k_last}: "
                     f"applied zero from tick {zero_from} ({delay_ms:.0f} ms later; device_timeout_s 1.0 + "
                     f"one tick = {1000 + TICK_MS:.0f} ms); device timeouts {stats['device_timeouts']}, "
                     f"ticks {stats['device_timeout_ticks']}\n")
    assert k_last - k_kill <= 25, "the driver's messages kept arriving 0.5 s after SIGKILL"
    assert delay_ms <= 1000.0 + TICK_MS * (1 + LATE_TICKS)
    assert stats["device_timeouts"] == 1 and stats["device_timeout_ticks"] == len(on) - zero_from
    assert procs["plant"].running()                      # it finished the run without the driver


@pytest.mark.realtime     # the ramp is seen only by a plant that keeps its ticks: in the parallel part
def test_controller_sigkill_driver_ramps_down(ros_domain, tmp_path):     # a starved one (109 of 171
    # ticks missed) zeroed by its device timeout (a step) and then died of its patient's hip past -pi
    launch, procs, cols, stats, t_kill = run_and_kill(ros_domain, tmp_path, "controller", signal.SIGKILL, 1.2)
    k_kill = int(tick_of(stats, t_kill))
    pw = cols["applied_pw_us"]
    total = pw.sum(axis=1)
    zero_from = next(k for k in range(k_kill, len(total)) if not total[k:].any())
    delay_ms = (zero_from - k_kill) * TICK_MS
    # commands sent before the kill may still arrive for a tick or two; the ramp starts at the
    # watchdog's deadline, 100 ms (5 ticks) after the last valid command
    falling = total[k_kill + 5:zero_from + 1]
    steps = int(np.count_nonzero(np.diff(falling) < 0))
    sys.stderr.write(f"\ncontroller SIGKILL at tick {k_kill}: stimulation falls in {steps} steps to zero at tick "
                     f"{zero_from} ({delay_ms:.0f} ms; watchdog 0.1 s + ramp_down 0.5 s)\n")
    assert np.all(np.diff(falling) <= 1e-9), "stimulation rose after the controller died"
    assert steps >= 5, f"a step to zero, not a ramp: {falling}"
    assert 500.0 <= delay_ms <= 100.0 + 500.0 + 3 * TICK_MS + 250.0   # the ramp, plus DDS latency


def test_driver_sigstop_old_commands_are_stale_after_sigcont(ros_domain, tmp_path):
    launch, procs, cols, stats, t_stop = run_and_kill(ros_domain, tmp_path, "stimulator", signal.SIGSTOP, 1.0,
                                                      duration_s=5.0, resume_after_s=2.0)
    k_stop = tick_of(stats, t_stop)
    on = stimulating(cols)
    k_last = first_use_of(cols, int(k_stop + 1500 / TICK_MS))   # the stopped driver's last message
    assert k_last - k_stop <= 25, "the driver's messages kept arriving 0.5 s after SIGSTOP"
    stopped = range(k_last + int((1000 + TICK_MS) / TICK_MS) + 1 + LATE_TICKS,   # a late plant resumes early
                    int(k_stop + 2000 / TICK_MS) - LATE_TICKS)
    assert len(stopped) >= 20
    assert not on[list(stopped)].any(), "stimulation went on while the driver was stopped"
    assert stats["device_timeouts"] >= 1
    # after SIGCONT: what the plant integrates answers a recent tick (a queued command older than
    # max_command_age_s 0.25 s is refused by the driver as stale; its queue holds 10 at most)
    resumed = [k for k in range(int(k_stop + 2000 / TICK_MS) + 5, len(on)) if on[k]]
    ages_ms = [(cols["t_ns"][k] - cols["input_stamp_ns"][k]) / 1e6 for k in resumed]
    procs["stimulator"].stop()
    exit_rec = launch.run_dir / "fes-stimulator-driver.exit.json"
    wait_for(exit_rec.exists, 10.0, "the driver's exit record", procs)
    final = json.loads(exit_rec.read_text())["final"]
    sys.stderr.write(f"\ndriver SIGSTOP 2 s at tick {k_stop:.1f}, its last applied used from tick {k_last}: "
                     f"zero during ticks {stopped.start}-{stopped.stop} "
                     f"(device timeouts {stats['device_timeouts']}); after SIGCONT {len(resumed)} ticks stimulated, "
                     f"age of the applied command max {max(ages_ms, default=0):.0f} ms; stale commands refused "
                     f"{final['auth_rejected[stale]']}\n")
    assert resumed, "stimulation did not resume after SIGCONT"
    assert max(ages_ms) <= 250.0 + 100.0


class Rogue:
    """A stranger on the domain: publishes on the stimulation topics and the control topic."""

    def __init__(self, ctx, stamps_ns, wrong_key: bytes | None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node("rogue", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.pubs = {t: self.node.create_publisher(c.JointState, t, qos_for(t)) for t in (T.STIM_COMMAND, T.STIM_APPLIED)}
        self.control = self.node.create_publisher(c.String, T.STIM_CONTROL, qos_for(T.STIM_CONTROL))
        self.stamps = list(stamps_ns)
        self.signers = {t: auth.Signer(wrong_key, t) for t in self.pubs} if wrong_key else None
        self.sent = 0
        self.stop = threading.Event()

    def max_command(self, stamp_ns: int) -> StimulationCommand:
        return StimulationCommand.from_arrays([500.0] * 5, [50.0] * 5, [130.0] * 5, stamp_ns)

    def run(self):
        while not self.stop.is_set():
            for t_ns in self.stamps:
                for topic, pub in self.pubs.items():
                    cmd = self.max_command(t_ns)
                    tag = auth.sign_stimulation(self.signers[topic], cmd, t_ns) if self.signers else ""
                    pub.publish(c.stim_command_msg(cmd, tag))
                    self.sent += 1
                self.ex.spin_once(timeout_sec=0.0)
                if self.stop.is_set():
                    break


@pytest.mark.parametrize("wrong_key", [False, True], ids=["unsigned", "wrong-key"])
def test_rogue_publisher_changes_nothing_the_plant_receives(launch, ros_domain, rclpy_context, tmp_path, wrong_key):
    """Lockstep PDMR with a stranger flooding stimulation/command and /applied with maximum pulses
    stamped exactly at the plant's ticks: the run is bit-identical to the in-process run."""
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run

    duration = 10.0         # lockstep runs ~8x faster than real time: 3 s ended before the plant matched the flood (CI: 0 rejected)
    rogue = Rogue(rclpy_context, [round(k * 1e9 / RATE_HZ) for k in range(int(duration * RATE_HZ))],
                  b"\x01" * 32 if wrong_key else None)
    thread = threading.Thread(target=rogue.run, daemon=True)
    thread.start()
    ticks = tmp_path / "ticks.npz"
    try:
        # The default --hang-timeout (3 s): the flood starts before the driver is up, and the driver's
        # and the plant's floodable inputs are sorted out from their headers into a deep history
        # (docs/SAFETY.md, "Floods"), so their /diagnostics timers keep their period (it needed
        # --hang-timeout 15 before: a slow VM's driver fell > 3 s behind, 1 run in 4). --rt off:
        # under --rt auto the SCHED_FIFO graph starves this normal-priority stranger for the 0.2 s
        # the run lasts, so its packets did not reach the plant at all (measured: 0 rejected) and the
        # plant's check went untested; on the default scheduler the flood competes with the graph.
        proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration",
                      str(duration), "--tick-log", str(ticks), "--log-dir", str(tmp_path / "run"), "--rt", "off")
        # fes-launch ends the run itself: finished, or stalled when no tick came for --stall-timeout
        # (5 s); a wrong-key flood slows a progressing run 21-49x (docs/SAFETY.md, "Floods"), more
        # on a busy machine (over 90 s once, in a fresh clone), so this only guards against a hang
        code = proc.wait(600)
    finally:
        rogue.stop.set()
        thread.join(5)
    out = proc.output()
    # a wrong-key flood shares the driver's authentication budget with the controller's commands
    # (docs/SAFETY.md, "Floods"): on a busy machine the driver may answer no tick for
    # --stall-timeout, which is a fail-closed stop (exit 1, the driver named); never exit 0 with
    # a changed run
    stalled = wrong_key and code == 1 and "lockstep stalled" in out and "stimulator_driver" in out
    assert code == 0 or stalled, out[-3000:]
    cols, stats = read_plant_log(str(ticks))
    k = stats["ticks"]
    assert stalled or k == round(duration * RATE_HZ)
    trace = run(make_strategy("pdmr", rate_hz=RATE_HZ), RunConfig(duration, RATE_HZ))
    pw, ref_pw = cols["applied_pw_us"], np.array(trace.applied_pw_us)[:k]
    ref_angle = np.array([o.joint_angle_rad for o in trace.outputs])[:k]
    same = np.all(pw == ref_pw, axis=1) & np.all(cols["joint_angle_rad"] == ref_angle, axis=1)
    # stalled: fes-launch stops the driver first, and the plant integrates its controlled stop
    # from the stalled tick on (never rising); every tick before it is the in-process run's
    n = k if same.all() or not stalled else int(np.argmin(same))
    assert not stalled or bool(np.all(np.diff(pw[max(n - 1, 0):].sum(axis=1)) <= 0.0)), "stimulation rose after the stall"
    worst = float(np.max(np.abs(pw[:n] - ref_pw[:n]), initial=0.0))
    worst_angle = float(np.max(np.abs(cols["joint_angle_rad"][:n] - ref_angle[:n]), initial=0.0))
    drv = json.loads((tmp_path / "run" / "fes-stimulator-driver.exit.json").read_text())["final"]
    rejected_by_driver = int(drv["auth_rejected"])
    sys.stderr.write(f"\nrogue ({'wrong key' if wrong_key else 'unsigned'}) sent {rogue.sent} maximum messages: "
                     f"driver rejected {rejected_by_driver}, plant rejected {stats['applied_rejected']}; "
                     f"largest difference to the in-process run: {worst} us, {worst_angle} rad over {n} ticks"
                     f"{f' (stalled, exit 1; then {k - n} ticks of the controlled stop)' if stalled else ''}\n")
    assert rogue.sent > 0 and rejected_by_driver > 0 and stats["applied_rejected"] > 0
    assert worst == 0.0 and worst_angle == 0.0          # 0 of N applied
    assert int(drv["auth_rejected[unsigned]" if not wrong_key else "auth_rejected[bad_mac]"]) == rejected_by_driver
