"""Strangers on the graph's sensor side (issue 23, items 1 and 6), each injected into a live graph
with the figure that shows the run was not steered: lockstep bit-identical to the in-process run
(the stranger's messages refused and counted), or failed closed with the intrusion named, exit 1.

* a stranger answering every ``shoulder_state`` with its own ``handle_wrench`` (F_y = 2000 N, the
  tick's stamp): unsigned (signed trust), under an expected node's name (publishers trust: the
  load is impossible), under its own name (publishers trust: an intrusion);
* a stranger's ``joint_states`` stamped one tick ahead of every plant tick (fake angles);
* a second ``/clock`` publisher 0.4 s ahead of the plant's;
* the bag-replay regression recipe (publishers trust, the replayer expected) with a stranger on
  ``joint_states``.

Every graph runs in its own ``ros_domain`` (own ROS_DOMAIN_ID, localhost discovery); fes-launch
and every process are stopped by their PID at teardown, also on failure; the stranger's thread is
stopped in ``finally``.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from fes_msgs_py import convert as c
from fes_msgs_py import signed
from fes_msgs_py import topics as T
from fes_msgs_py.qos import qos_for
from lockstep_compare import differences_from_runner
from test_safety_faults import wait_for

RATE_HZ = 50.0
TICK_NS = round(1e9 / RATE_HZ)
DURATION_S = 1.0


class Stranger:
    """A node of its own name on the graph's domain, spun in a thread: each message of ``listen``
    answered by ``answer(msg)`` (a message or None) on ``topic`` (None: only listens); ``every_s``: the last one
    answered again at that period; ``flood``: (period [s], make(i)) publishes make(0), make(1), ...
    blind, from the start (so that something reaches a node that discovery matched late);
    ``listen_qos``: the reader's QoS (default the graph's, depth 10)."""

    def __init__(self, ctx, name: str, listen: str, topic: str | None, answer, pub_qos=None,
                 every_s: float | None = None, flood=None, listen_qos=None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.node = rclpy.create_node(name, context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(T.msg_type(topic), topic, pub_qos or qos_for(topic)) if topic else None
        self.sent = 0
        self.heard_source_ns: list[int] = []  # per message of `listen` received: its DDS source timestamp
        #                                       [ns, the publisher's system clock]
        self._answer = answer
        self.node.create_subscription(T.msg_type(listen), listen, self._hear, listen_qos or qos_for(listen))
        for state in {T.JOINT_STATES, T.SHOULDER_STATE} - {listen}:     # counted by --wait-for-subscribers
            self.node.create_subscription(T.msg_type(state), state, lambda _m: None, qos_for(state))
        self.last = None                    # the last message heard (every_s: answered again on a timer)
        if every_s is not None:
            self.node.create_timer(every_s, lambda: self.last is not None and self._on(self.last))
        if flood is not None:               # (period [s], make(i) -> message): the i-th blind message
            self._flood_i = 0
            self.node.create_timer(flood[0], lambda: self._flood(flood[1]))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)

    @property
    def heard(self) -> int:
        """Messages of `listen` received."""
        return len(self.heard_source_ns)

    def _hear(self, msg, info) -> None:
        self.heard_source_ns.append(info["source_timestamp"])
        self._on(msg)

    def _on(self, msg) -> None:
        self.last = msg
        out = self._answer(msg)
        if out is not None:
            self.pub.publish(out)
            self.sent += 1

    def _flood(self, make) -> None:
        self.pub.publish(make(self._flood_i))
        self._flood_i += 1
        self.sent += 1

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.ex.spin_once(timeout_sec=0.02)

    def __enter__(self) -> "Stranger":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(5)
        self.ex.shutdown()
        self.node.destroy_node()


def _lockstep(launch, tmp_path: Path, strategy: str, *extra: str) -> tuple[int, str, Path]:
    """A lockstep run beside a Stranger: tick 0 waits for the stranger's readers (--wait-for-subscribers
    1). The run takes 0.12-0.16 s of wall, and a stranger the plant matched later sent nothing that
    the run saw (CI: 1228 sent, 0 refused, 0 sorted out during the run)."""
    ticks = tmp_path / "ticks.npz"
    proc = launch("--mode", "lockstep", "--strategy", strategy, "--rate-hz", str(RATE_HZ), "--duration",
                  str(DURATION_S), "--tick-log", str(ticks), "--log-dir", str(tmp_path / "run"), "--rt", "off",
                  "--wait-for-subscribers", "1", *extra)
    try:
        code = proc.wait(120)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within 120 s:\n{proc.output()[-3000:]}")
    return code, proc.output(), ticks


def _final(tmp_path: Path, prog: str) -> dict:
    return json.loads((tmp_path / "run" / f"{prog}.exit.json").read_text())["final"]


def _fall_to_zero(total: np.ndarray) -> tuple[int, int]:
    """(peak, zero_from): the fall of `total` that ends at the first of its final zeros (zero_from;
    total.size when the last value is not zero), from where it began, never rising (peak)."""
    nonzero = np.flatnonzero(total)
    zero_from = int(nonzero[-1]) + 1 if nonzero.size else 0
    if zero_from == total.size:
        return zero_from, zero_from
    peak = zero_from
    while peak > 0 and total[peak - 1] >= total[peak]:
        peak -= 1
    return peak, zero_from


def _heavy_wrench(msg):
    """The issue's stranger: 2000 N up at the shoulder, stamped with the tick it answers."""
    from fes_msgs_py.shoulder import ShoulderLoad
    _, stamp = c.shoulder_state_from_msg(msg)
    return c.shoulder_load_msg(ShoulderLoad(0.0, 2000.0, 0.0), stamp)


def _heavy_wrench_blind(i: int):
    """The same load at every plant tick in turn, without hearing the plant."""
    from fes_msgs_py.shoulder import ShoulderLoad
    return c.shoulder_load_msg(ShoulderLoad(0.0, 2000.0, 0.0), (i % round(DURATION_S * RATE_HZ)) * TICK_NS)


def _params(tmp_path: Path, node: str, **values: str) -> str:
    path = tmp_path / f"{node}.yaml"
    path.write_text(f"{node}:\n  ros__parameters:\n" + "".join(f"    {k}: {v}\n" for k, v in values.items()))
    return str(path)


@pytest.mark.parametrize("trust, name", [("signed", "rogue"), ("publishers", "arm_model")],
                         ids=["signed-unsigned-stranger", "publishers-stranger-named-arm_model"])
def test_stranger_handle_wrench_2000_n_changes_nothing(launch, rclpy_context, tmp_path, trust, name):
    """Lockstep PDMR with a stranger answering every shoulder_state with F_y = 2000 N: signed trust
    refuses it (unauthenticated), publishers trust under the arm model's own name refuses it as
    impossible; either way the run is bit-identical to the in-process run."""
    extra = () if trust == "signed" else ("--params-file", _params(tmp_path, "plant", input_trust="publishers",
                                                                   input_publishers="arm_model"))
    with Stranger(rclpy_context, name, T.SHOULDER_STATE, T.HANDLE_WRENCH, _heavy_wrench,
                  flood=(0.005, _heavy_wrench_blind)) as rogue:
        code, out, ticks = _lockstep(launch, tmp_path, "pdmr", *extra)
    assert code == 0, out[-3000:]
    stats, n, worst, applied = differences_from_runner(str(ticks), "pdmr", DURATION_S, RATE_HZ)
    plant = _final(tmp_path, "fes-plant-node")
    sys.stderr.write(f"\n[{trust}, stranger {name!r}] {rogue.sent} handle_wrench of 2000 N sent, plant refused "
                     f"{stats['inputs_rejected']} ({stats['last_input_rejection'][:90]}), sorted out as stale "
                     f"{stats['stale_inputs']}; largest difference to "
                     f"the in-process run {max(worst.values())}\n")
    # the stranger's messages reached the plant: refused when one came while its tick was current,
    # else sorted out from the header as stale (a late answer, or one before tick 0: seen under two
    # busy loops, 806 sent, 0 refused, 107 stale); none taken, whatever the timing (bit-identical)
    assert rogue.sent > 0 and stats["inputs_rejected"] + stats["stale_inputs"] > 0 and stats["ticks"] == n
    why = "handle_wrench: unsigned" if trust == "signed" else "handle_wrench: implausible: handle load |F_y| = 2000 N"
    assert stats["inputs_rejected"] == 0 or stats["last_input_rejection"].startswith(why), stats["last_input_rejection"]
    assert plant["intrusion"] == "-"
    assert all(d == 0.0 for d in worst.values()), worst
    assert np.any(applied > 0)


def test_stranger_publisher_under_its_own_name_is_an_intrusion(launch, rclpy_context, tmp_path):
    """Publishers trust at the plant (input_publishers arm_model): the stranger 'rogue' on
    handle_wrench is an intrusion: fes-launch names the topic and the node, exit 1."""
    params = _params(tmp_path, "plant", input_trust="publishers", input_publishers="arm_model")
    with Stranger(rclpy_context, "rogue", T.SHOULDER_STATE, T.HANDLE_WRENCH, _heavy_wrench) as rogue:
        code, out, ticks = _lockstep(launch, tmp_path, "pdmr", "--params-file", params)
    line = next((ln for ln in out.splitlines() if "intrusion on" in ln), "")
    sys.stderr.write(f"\n[publishers, stranger 'rogue'] exit {code}, {rogue.sent} sent: {line[:200]}\n")
    assert code == 1, out[-3000:]
    assert "intrusion on handle_wrench by node /rogue, reported by plant" in line, out[-3000:]


def test_stranger_joint_states_one_tick_ahead_are_refused(launch, rclpy_context, tmp_path):
    """A stranger's joint_states stamped one tick ahead of each plant tick (the knee 0.1 rad off):
    40 of 100 ticks were built from such data before; signed trust refuses every one."""
    def ahead(msg):
        if not signed.split_frame(msg.header.frame_id)[1]:
            return None                     # its own message (unsigned), heard back
        s = c.joint_state_from_msg(msg)
        return c.joint_state_msg(s.angles_rad + np.array([0.0, 0.1, 0.0]), s.rates_rad_s, s.stamp_ns + TICK_NS)

    def blind(i):                           # from the start, one tick ahead of tick i % 50
        stamp = (i % round(DURATION_S * RATE_HZ) + 1) * TICK_NS
        return c.joint_state_msg(np.radians([-20.0, 111.6, -99.7]), np.zeros(3), stamp)   # seated

    # every plant tick answered at once and again every 5 ms (so that it also reaches a controller
    # whose subscription matched the stranger after the plant's first ticks), and a blind flood
    # from the start: a 1-s run takes 0.12 s of wall, and on CI it ended before the stranger's
    # reader was matched to the plant (0 sent); the flood needs only its writer matched to the
    # controller, which the graph's start-up gives seconds for
    with Stranger(rclpy_context, "rogue", T.JOINT_STATES, T.JOINT_STATES, ahead, every_s=0.005,
                  flood=(0.005, blind)) as rogue:
        code, out, ticks = _lockstep(launch, tmp_path, "pdmr")
    assert code == 0, out[-3000:]
    stats, n, worst, applied = differences_from_runner(str(ticks), "pdmr", DURATION_S, RATE_HZ)
    ctl = _final(tmp_path, "fes-controller-node")
    refused = int(ctl["joint_states_rejected_unauthenticated"])
    sys.stderr.write(f"\n[joint_states one tick ahead] heard {rogue.heard}, {rogue.sent} sent, controller refused {refused} "
                     f"(last: {ctl['joint_states_last_rejection'][:80]}); largest difference {max(worst.values())}\n")
    assert rogue.sent > 0 and refused > 0 and stats["ticks"] == n
    assert all(d == 0.0 for d in worst.values()), worst


def test_second_clock_publisher_fails_closed(launch, rclpy_context, tmp_path):
    """A stranger joining a running lockstep PDMR graph and publishing /clock 0.4 s ahead of every
    plant /clock: the controller and the arm model report the intrusion and stop their output;
    fes-launch names /clock and the node, exit 1; every tick the plant integrated is the
    in-process run's."""
    from fes_controller_node.strategies import make_strategy
    from fes_plant_node.tick_log import read_plant_log
    from fes_sim.runner import RunConfig, run

    mine: set[int] = set()

    def ahead(msg):
        t_ns = c.clock_from_msg(msg)
        if t_ns in mine:
            return None                     # its own /clock, heard back
        mine.add(t_ns + 400_000_000)
        if first_sent[0] is None:
            first_sent[0] = time.monotonic()
        return c.clock_msg(t_ns + 400_000_000)

    first_sent: list[float | None] = [None]
    # lockstep runs ~8x faster than real time and a stranger in this process was named 3 s after its
    # first /clock (CI): 120 s of plant time are still running when it is named
    duration = 120.0
    ticks = tmp_path / "ticks.npz"
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--rate-hz", str(RATE_HZ), "--duration", str(duration),
                  "--tick-log", str(ticks), "--log-dir", str(tmp_path / "run"), "--rt", "off")
    # ticking: "running" alone can still be tick 0 unanswered (seen under load: 0 ticks, 3 republishes)
    wait_for(lambda: re.search(r"running: t = [0-9.]+ s, [1-9][0-9]* ticks", proc.output()) is not None, 120.0,
             "the lockstep ticks", {"fes-launch": proc})
    with Stranger(rclpy_context, "rogue", T.CLOCK, T.CLOCK, ahead) as rogue:
        wait_for(lambda: "intrusion on" in proc.output() or not proc.running(), 60.0, "fes-launch's intrusion report",
                 {"fes-launch": proc})
        t_named = time.monotonic()
        try:
            code = proc.wait(120)
        except subprocess.TimeoutExpired:
            pytest.fail(f"fes-launch did not stop within 120 s:\n{proc.output()[-3000:]}")
    out = proc.output()
    line = next((ln for ln in out.splitlines() if "intrusion on" in ln), "")
    cols, stats = read_plant_log(str(ticks))
    k = stats["ticks"]
    trace = run(make_strategy("pdmr", rate_hz=RATE_HZ), RunConfig(duration, RATE_HZ))
    # the ticks up to the intrusion are the in-process run's; after it the launcher stops the
    # driver first, and a plant still ticking integrates its controlled stop: never rising
    pw, ref_pw = cols["applied_pw_us"], np.array(trace.applied_pw_us)[:k]
    equal = np.all(pw == ref_pw, axis=1) & np.all(cols["joint_angle_rad"] == np.array(
        [o.joint_angle_rad for o in trace.outputs])[:k], axis=1)
    n_same = k if equal.all() else int(np.argmin(equal))
    ramp = pw[max(n_same - 1, 0):].sum(axis=1)
    same = n_same > 0 and bool(np.all(np.diff(ramp) <= 0.0))
    when = ("before its first /clock (its publisher alone)" if first_sent[0] is None else
            f"{(t_named - first_sent[0]) * 1e3:.0f} ms after its first /clock (seen by this test)")
    sys.stderr.write(f"\n[second /clock] joined a running graph, {rogue.sent} sent; fes-launch named it {when}, "
                     f"exit {code}; the plant ran {k} of "
                     f"{round(duration * RATE_HZ)} ticks, "
                     f"{n_same} as in-process, then {k - n_same} of the driver's stop "
                     f"({'never rising' if same else 'NOT falling'}): {line[:220]}\n")
    assert code == 1, out[-3000:]
    assert "intrusion on /clock by node" in line and "rogue" in line, out[-3000:]
    assert not stats["finished"] and same


def test_replay_recipe_with_a_stranger_on_joint_states(ros_domain, rclpy_context):
    """The regression recipe's controller (publishers trust, fes_player expected, docs/GRAPH.md):
    a stranger's joint_states publisher is an intrusion (ERROR, named) and no command follows."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from fes_launch.processes import script_argv
    ctl = ros_domain.start(script_argv("fes-controller-node", "fes_controller_node.node", "--ros-args",
                                       "-p", "strategy:=pdmr", "-p", "use_sim_time:=true", "-p", "input_trust:=publishers",
                                       "-p", "input_publishers:=fes_player", "-p", "clock_publisher:=fes_player",
                                       "-p", "diagnostics_period_s:=0.2", "-p", f"auth_key_file:={ros_domain.key_file}"),
                           name="controller")
    node = rclpy.create_node("rogue", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    diags: list = []
    commands: list = []
    node.create_subscription(c.DiagnosticArray, T.DIAGNOSTICS, lambda m: diags.extend(
        d for d in c.diagnostics_from_msg(m) if d.name.startswith("controller")), qos_for(T.DIAGNOSTICS))
    node.create_subscription(c.JointState, T.STIM_COMMAND, commands.append, qos_for(T.STIM_COMMAND))
    pub = node.create_publisher(c.JointState, T.JOINT_STATES, qos_for(T.JOINT_STATES))
    try:
        t0 = time.monotonic()

        def intrusion_reported() -> bool:
            ex.spin_once(timeout_sec=0.05)
            if pub.get_subscription_count() > 0:
                pub.publish(c.joint_state_msg((0.1, 1.5, 1.5), (0.0, 0.0, 0.0), 0))
            return bool(diags) and diags[-1].values.get("intrusion", "-") != "-"

        wait_for(intrusion_reported, 120.0, "the controller's intrusion report", {"controller": ctl})
        d = diags[-1]
        sys.stderr.write(f"\n[replay recipe, stranger on joint_states] reported {time.monotonic() - t0:.1f} s after "
                         f"the start: {d.message[:160]}; commands {len(commands)}\n")
        assert d.level == c.DIAG_ERROR and d.values["intrusion_topic"] == T.JOINT_STATES
        assert d.values["intrusion_node"] == "/rogue" and commands == []
    finally:
        ex.shutdown()
        node.destroy_node()


def test_intrusion_at_the_controller_ramps_stimulation_down(ros_domain, rclpy_context, tmp_path):
    """Realtime PDMR (nodes started apart from the launcher: what follows is the nodes' own
    doing), controller in publishers trust (input_publishers plant, arm_model): a stranger's joint_states
    publisher appears mid-run.  The controller latches the intrusion and commands nothing more;
    the driver's watchdog (0.1 s) ramps every channel down over ramp_down_s (0.5 s), never rising."""
    from fes_plant_node.tick_log import read_plant_log
    from test_safety_faults import TICK_MS, start_graph, tick_of

    params = _params(tmp_path, "controller", input_trust="publishers", input_publishers="plant,arm_model")
    launch, procs = start_graph(ros_domain, tmp_path, "pdmr", 6.0, launch_args=("--params-file", params))
    wait_for(lambda: "realtime ticks from now" in procs["plant"].output(), 120.0, "the plant's realtime ticks", procs)
    heard: list[float] = []                  # the driver's stimulation/applied, total pulse width [us]
    with Stranger(rclpy_context, "observer", T.STIM_APPLIED, None, lambda msg: heard.append(float(sum(msg.position)))):
        time.sleep(1.2)
        wait_for(lambda: len(heard) >= 10, 30.0, "the observer hearing the driver", procs)
        t_join, t_join_wall = time.monotonic_ns(), time.time()
        with Stranger(rclpy_context, "rogue", T.SHOULDER_STATE, T.JOINT_STATES, lambda msg: None):
            wait_for(launch.plant_log.exists, 60.0, "the plant's log (written when the run ends)", procs)
    cols, stats = read_plant_log(str(launch.plant_log))
    k_join = int(tick_of(stats, t_join))
    total = cols["applied_pw_us"].sum(axis=1)
    peak, zero_from = _fall_to_zero(total)
    assert zero_from < total.size, "the plant's stimulation never reached zero"
    steps = int(np.count_nonzero(np.diff(total[peak:zero_from + 1]) < 0))
    procs["controller"].stop()
    ctl = _final(tmp_path, "fes-controller-node")
    latched = re.search(r"\[(\d+\.\d+)\] \[controller\]: intrusion", procs["controller"].output())
    detect_ms = (float(latched.group(1)) - t_join_wall) * 1e3 if latched else float("nan")
    sys.stderr.write(f"\n[intrusion at the controller, realtime] stranger at tick {k_join}, latched {detect_ms:.0f} ms "
                     f"later (the controller's log); stimulation falls from tick {peak} in {steps} steps to zero at "
                     f"tick {zero_from} ({(zero_from - peak) * TICK_MS:.0f} ms); {ctl['intrusion'][:110]}\n")
    assert ctl["intrusion_topic"] == T.JOINT_STATES and ctl["intrusion_node"] == "/rogue", ctl["intrusion"]
    # PDMR's own output may already be falling when the stranger comes (seen: from 4 ticks before)
    assert total[k_join] > 0 and zero_from > k_join, "stimulation was off before the stranger came"
    # The plant's log samples the driver's 25 ramp steps at its own realtime ticks: a tick it misses
    # under load skips a step, and a starved plant refuses the steps it reads late as stale
    # (max_applied_age_s 0.25) and, a device timeout later, zeroes them (CI: 8 steps seen, then the
    # held 1551 us for 25 ticks and 0; "rejected applied 6, device timeouts 1"), a safe fall of its
    # own.  The driver's ramp is counted where it is sent: every stimulation/applied it published,
    # as an observer in this process heard them (reliable, in order).
    heard_peak, heard_zero = _fall_to_zero(np.array(heard))
    assert heard_zero < len(heard), f"the driver's output never reached zero: {heard[-30:]}"
    fall = np.array(heard[heard_peak:heard_zero + 1])
    ramp_steps = int(np.count_nonzero(np.diff(fall) < 0))
    sys.stderr.write(f"[intrusion at the controller, realtime] the driver's applied: {fall[0]:.0f} us -> 0 in "
                     f"{ramp_steps} steps ({len(heard)} heard); the plant saw {steps} of them\n")
    assert ramp_steps >= 20, f"a step to zero, not a ramp: {fall}"          # 25 steps of 20 ms over 0.5 s
