"""Bags of the node graph: record a run (nothing lost from tick 0), replay it into a controller.

* ``fes-launch --record`` in lockstep and realtime: the bag, read by the independent ``rosbags``
  library, holds every message the nodes published.  "Published" is what each node counted
  itself (``fes_graph.counting``: every publisher of every node counts what it hands to the
  middleware and writes it into its exit record in the run directory; fes-launch collects these into
  ``summary["recording"]``), and for the plant's topics also ticks + republished ticks of its
  per-tick log.
* The controller regression: ``joint_states``, ``handle_wrench`` and ``/clock`` of the committed
  lockstep bag (``scripts/make_graph_bag.py``) replayed into a live ``fes-controller-node``
  give the recorded ``stimulation/command`` per stamp.
* ``fes-bag-info`` shows the run configuration.

Every process is started through the ``ros_domain`` fixture (own ROS_DOMAIN_ID, localhost
discovery) and stopped by its pgid at teardown, also on failure; the nodes fes-launch started
(it prints their pids) are killed by pid if any survived it.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fes_launch.processes import script_argv
from fes_msgs_py.signed import run_start
from fes_msgs_py.timebase import starts_period

ROOT = Path(__file__).resolve().parent.parent
GRAPH_BAG = ROOT / "tests" / "data" / "graph_pdmr_lockstep_100hz_1p5s.mcap"

#: Topics published once per tick (plus republished ticks) - the recorder must have all.
PLANT_TOPICS = ("/joint_states", "/shoulder_state", "/plant/ground_reaction", "/plant/seat_reaction",
                "/plant/muscles")
#: The plant's default stick_figure_period_s as ns: plant/stick_figure on tick 0 and every 40 ms.
STICK_FIGURE_PERIOD_NS = 40_000_000
TICK_TOPICS = PLANT_TOPICS + ("/handle_wrench", "/stimulation/command")
def _run_launch(launch, *args: str, timeout_s: float = 90.0) -> tuple[int, str]:
    """Run fes-launch (conftest's `launch`) to completion: (exit code, output)."""
    proc = launch(*args)
    try:
        code = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within {timeout_s} s:\n{proc.output()[-3000:]}")
    return code, proc.output()


def _read_with_rosbags(path: Path) -> dict[str, list]:
    """topic -> [(log_time_ns, decoded message)] for every message (rosbags' AnyReader)."""
    from rosbags.highlevel import AnyReader
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for c in reader.connections:
            out.setdefault(c.topic, [])
        for conn, t, raw in reader.messages():
            out[conn.topic].append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def _stamp(msg) -> int:
    s = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec


def _check_bag_times(bag: Path, mode: str, wall0_ns: int, wall1_ns: int, duration_s: float) -> None:
    """Every header stamp and log time of the bag: realtime, wall clock within the run (ROS
    time, no 1970 stamp); lockstep, sim time within [0, duration]."""
    from bags.reader import open_bag
    margin = 1_000_000_000     # [ns]
    lo, hi = (wall0_ns - margin, wall1_ns + margin) if mode == "realtime" else (0, round(duration_s * 1e9))
    stamps = {}
    for topic, msgs in _read_with_rosbags(bag).items():
        for log_ns, m in msgs:
            stamps[f"{topic} log_time"] = stamps.get(f"{topic} log_time", []) + [log_ns]
            if hasattr(m, "header") or hasattr(m, "clock"):
                stamps[f"{topic} stamp"] = stamps.get(f"{topic} stamp", []) + [_stamp(m)]
    if mode == "realtime":
        for m in open_bag(bag).messages():
            stamps.setdefault("publish_time", []).append(m.publish_time_ns)
    outside = {k: [t for t in v if not lo <= t <= hi] for k, v in stamps.items()}
    assert len(stamps) > 10 and not any(outside.values()), {k: v[:3] for k, v in outside.items() if v}


def _check_recorded_run(bag: Path, summary: dict, cols: dict, stats: dict, mode: str) -> str:
    """The assertions shared by both modes; returns a one-line report."""
    rec = summary["recording"]
    pub, got, early = rec["published"], rec["recorded"], rec["early"]
    assert rec["nodes_without_counts"] == [], rec
    assert rec["lost"] == {} and rec["more_than_published"] == {}, rec
    # early = published before the writer had matched the recorder: may or may not be in the bag
    assert all(n - early[t] <= got.get(t, 0) <= n for t, n in pub.items()), rec
    msgs = _read_with_rosbags(bag)
    counts = {t: len(v) for t, v in msgs.items()}
    assert counts == {t: n for t, n in got.items()}, (counts, got)   # rosbags sees what was written
    ticks = stats["ticks"]
    n_states = ticks + stats["republished"]        # every state publish, tick 0 republished included
    for topic in PLANT_TOPICS:     # tick 0 waited for the recorder: nothing early, nothing lost
        assert pub[topic] == n_states == counts[topic], (topic, pub[topic], n_states, counts[topic])
    assert pub["/clock"] == counts["/clock"] == (n_states if mode == "lockstep" else 0)
    for topic in ("/handle_wrench", "/stimulation/command"):
        assert counts[topic] == pub[topic] > 0 and early[topic] == 0, (topic, counts[topic], pub[topic])
    t_ns = [int(t) + stats["stamp_epoch_ns"] for t in cols["t_ns"]]     # the ticks' stamps
    assert (stats["stamp_epoch_ns"] == 0) == (mode == "lockstep")
    # realtime: each copy of tick 0 the plant republished is restamped (its tag announces it as the
    # start); the ones before the copy answered are in the bag, and answered too, but not ticks
    starts = {_stamp(m): run_start(m.header.frame_id) for _, m in msgs["/joint_states"]}
    copies = {s for s, start in starts.items() if s == start and s != stats["stamp_epoch_ns"]}
    assert len(copies) == (0 if mode == "lockstep" else stats["republished"]), (copies, stats["republished"])
    if mode == "lockstep":
        # applied: one per command, plus the driver's zeros (activation, watchdog before the
        # first command - these may be early - and at stop)
        assert counts["/stimulation/applied"] >= counts["/stimulation/command"]
    else:
        # realtime: a late state may be superseded before it is answered (latest-wins sensor
        # queues) and answers in flight at the wall-clock stop are never published (the bag holds
        # all that was, above); answers carry tick stamps, and most ticks are answered
        for topic in ("/handle_wrench", "/stimulation/command"):
            answered = {_stamp(m) for _, m in msgs[topic]} - copies
            assert answered <= set(t_ns) and len(answered) >= 0.5 * len(t_ns), (topic, len(answered), len(t_ns))
        assert counts["/stimulation/applied"] > 0
    # the stick figure at its viewer rate, on the ticks plant time decides, nothing lost
    figure_ticks = [t for k, t in enumerate(t_ns) if starts_period(k, stats["rate_hz"], STICK_FIGURE_PERIOD_NS)]
    figures = msgs["/plant/stick_figure"]
    assert pub["/plant/stick_figure"] == len(figures) <= len(figure_ticks) + stats["republished"]
    assert sorted({_stamp(m.markers[0]) for _, m in figures} - copies) == figure_ticks
    per_figure = round(STICK_FIGURE_PERIOD_NS * stats["rate_hz"] / 1e9)    # 40 ms: 4 ticks at 100 Hz, 2 at 50
    assert len(figure_ticks) == len(range(0, ticks, per_figure))
    # every tick's state is in the bag, stamped t_k (realtime: caught-up ticks too)
    assert sorted({_stamp(m) for _, m in msgs["/joint_states"]} - copies) == t_ns
    assert {_stamp(m) for _, m in msgs["/shoulder_state"]} - copies == set(t_ns)
    if mode == "lockstep":      # every tick answered (the plant waited for it)
        for topic in ("/handle_wrench", "/stimulation/command"):
            assert {_stamp(m) for _, m in msgs[topic]} == set(t_ns), topic
        assert set(t_ns) <= {_stamp(m) for _, m in msgs["/stimulation/applied"]}
    names = list(msgs["/plant/muscles"][0][1].name)
    from fes_plant_node.params import MUSCLE_GROUPS
    assert names == list(MUSCLE_GROUPS)
    return (f"{mode}: {ticks} ticks, republished {stats['republished']}, overruns "
            f"{stats.get('overruns', 0)}, misses {stats['deadline_misses']}; recorded/published "
            + ", ".join(f"{t} {got.get(t, 0)}/{n}" + (f" ({early[t]} early)" if early[t] else "")
                        for t, n in sorted(pub.items())))


#: The realtime case tests what the bag holds in realtime mode, not 10 ms deadlines with five
#: processes and a recorder on a loaded 2-core VM (measured: 100-250 ms graph latency at times;
#: deadline figures come from fes-launch's summary): 50 Hz, arm support only, 0.6 s, so that
#: late arm loads cannot make the emulated body collapse (it did, at 1.1 s, with open_loop).
@pytest.mark.parametrize("mode, strategy, duration_s, rate_hz",
                         [("lockstep", "open_loop", 1.5, 100), ("realtime", "none", 0.6, 50)])
def test_recorded_run_has_every_published_message(launch, tmp_path, mode, strategy, duration_s, rate_hz):
    from bags.reader import open_bag
    from bags.report import arrays_from_bag
    from fes_plant_node.tick_log import read_plant_log

    bag, summary, ticks = tmp_path / "run.mcap", tmp_path / "summary.json", tmp_path / "ticks.npz"
    wall0 = time.time_ns()
    code, out = _run_launch(launch, "--mode", mode, "--strategy", strategy, "--duration", str(duration_s),
                       "--rate-hz", str(rate_hz), "--record", str(bag), "--summary-json", str(summary),
                       "--tick-log", str(ticks))
    wall1 = time.time_ns()
    assert code == 0, out[-3000:]
    assert "recording connected after" in out and "the bag holds every one of" in out, out[-3000:]
    _check_bag_times(bag, mode, wall0, wall1, duration_s)
    s = json.loads(summary.read_text())
    cols, stats = read_plant_log(str(ticks))
    assert stats["finished"] and stats["ticks"] == round(duration_s * rate_hz)
    line = _check_recorded_run(bag, s, cols, stats, mode)
    sys.stderr.write(f"\n[record] {line}\n")
    # fes-report keeps exactly the ticks with an arm answer (lockstep: all of them)
    run = arrays_from_bag(open_bag(bag))
    answered = ({_stamp(m) for _, m in _read_with_rosbags(bag)["/handle_wrench"]}
                & {int(t) + stats["stamp_epoch_ns"] for t in cols["t_ns"]})
    assert len(run.arrays.t_s) == len(answered) and (mode == "realtime" or len(answered) == stats["ticks"])
    assert run.source["stamp_origin_ns"] == stats["stamp_epoch_ns"]      # times from the run's start
    assert 0.0 <= run.arrays.t_s[0] and run.arrays.t_s[-1] <= duration_s
    if mode == "lockstep":      # the tick grid is even: no gaps
        assert not [w for w in run.warnings if "uneven" in w or "dropped" in w], run.warnings


def _command_table(msgs) -> dict[int, np.ndarray]:
    """stamp -> (pulse widths, frequencies, currents) of stimulation/command messages."""
    return {_stamp(m): np.concatenate([np.asarray(m.position, float), np.asarray(m.velocity, float),
                                       np.asarray(m.effort, float)]) for m in msgs}


def test_replayed_sensors_reproduce_recorded_controller_commands(ros_domain, rclpy_context):
    """Controller regression: the bag's joint_states + handle_wrench (+ /clock) -> a live
    controller of the bag's strategy -> its commands equal the recorded ones per stamp."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from bags.reader import open_bag
    from fes_msgs_py.convert import diagnostics_from_msg
    from fes_msgs_py.qos import qos_for
    reader = open_bag(GRAPH_BAG, strict=True)
    rc = reader.run_config()
    assert rc["mode"] == "lockstep"
    recorded = _command_table(m for bm, m in reader.decoded(["/stimulation/command"]))
    states = {(lambda s: s.sec * 10**9 + s.nanosec)(m.header.stamp)
              for bm, m in reader.decoded(["/joint_states"])}
    assert len(recorded) == len(states) == 150 and set(recorded) == states

    ctl = ros_domain.start(script_argv("fes-controller-node", "fes_controller_node.node", "--ros-args",
                                   "-p", f"strategy:={rc['strategy']}", "-p",
                                   f"rate_hz:={float(rc['rate_hz'])!r}", "-p", "use_sim_time:=true",
                                   "-p", f"auth_key_file:={ros_domain.key_file}",
                                   # the recipe (docs/GRAPH.md): the replayer is the expected publisher
                                   "-p", "input_trust:=publishers", "-p", "input_publishers:=fes_player",
                                   "-p", "clock_publisher:=fes_player"),
                           name="controller")
    node = rclpy.create_node("command_listener", context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    got: list = []
    sub = node.create_subscription(JointState, "stimulation/command", got.append,
                                   QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                              reliability=ReliabilityPolicy.RELIABLE))
    identified: list[str] = []                  # the controller's inputs_identified, newest last
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: identified.extend(
        d.values["inputs_identified"] for d in diagnostics_from_msg(m)
        if d.name.startswith("controller") and "inputs_identified" in d.values), qos_for("/diagnostics"))
    deadline = time.monotonic() + 30.0
    while sub.get_publisher_count() < 1:        # the controller's publisher matched us
        assert ctl.running() and time.monotonic() < deadline, ctl.output()[-2000:]
        ex.spin_once(timeout_sec=0.05)
    play = ros_domain.start(script_argv("fes-replay", "bags.replay", str(GRAPH_BAG), "--topics",
                                    "/joint_states", "/handle_wrench", "--clock", "--rate", "0.25",
                                    "--wait-for-subscribers", "30", "--wait-for-sigusr1", "-q"), name="replay")
    # publishers trust: the first message of a replayer the controller has not named yet is refused
    # (untrusted_publisher), so it plays once the controller says every publisher is identified
    deadline = time.monotonic() + 30.0
    while not (identified and identified[-1] == "true"):
        assert ctl.running() and play.running() and time.monotonic() < deadline, ctl.output()[-2000:]
        ex.spin_once(timeout_sec=0.05)
    play.send_signal(signal.SIGUSR1)
    deadline = time.monotonic() + 40.0
    while (len(got) < len(recorded) or play.running()) and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    assert play.returncode == 0 and "warning" not in play.output(), play.output()
    replayed = _command_table(got)
    assert len(got) == len(replayed) == len(recorded), (len(got), len(recorded), ctl.output()[-1500:])
    assert set(replayed) == set(recorded)
    worst = max(float(np.max(np.abs(replayed[s] - recorded[s]))) for s in recorded)
    active = sum(bool(np.any(v[:5] > 0)) for v in recorded.values())
    sys.stderr.write(f"\n[controller regression] {rc['strategy']}: {len(recorded)} stamps "
                     f"({active} with stimulation), largest difference {worst!r} (us / Hz / mA)\n")
    assert active > 50                          # the comparison saw real commands
    assert worst <= 1e-9, f"replayed controller differs from the recording by {worst}"
    node.destroy_node()


def test_bag_info_shows_the_run_configuration():
    info = subprocess.run(script_argv("fes-bag-info", "bags.info", str(GRAPH_BAG)), capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0, info.stderr
    text = info.stdout
    assert "Metadata 'run_config':" in text
    for line in ("strategy: pdmr", "mode: lockstep", "rate_hz: 100.0", "launched_by: fes-launch"):
        assert f"  {line}" in text, text
    js = subprocess.run(script_argv("fes-bag-info", "bags.info", "--json", str(GRAPH_BAG)),
                        capture_output=True, text=True, timeout=60)
    s = json.loads(js.stdout)
    assert s["complete"] and s["metadata"]["run_config"]["strategy"] == "pdmr"
    counts = {t["topic"]: t["count"] for t in s["topics"]}
    assert all(counts[t] == 150 for t in TICK_TOPICS + ("/clock",)), counts
    # tick 0 and the first tick of every stick_figure_period_s (40 ms): ticks 0, 4, ..., 148
    assert counts["/plant/stick_figure"] == len(range(0, 150, STICK_FIGURE_PERIOD_NS // 10_000_000))


def test_recorder_ready_when_matched_arguments():
    from bags.recorder import parse_ready_args
    assert parse_ready_args(["handle_wrench=1", "/diagnostics=4"]) == {"handle_wrench": 1,
                                                                        "/diagnostics": 4}
    for bad in ("handle_wrench", "=1", "x=one", "x=-1"):
        with pytest.raises(ValueError, match="ready-when-matched"):
            parse_ready_args([bad])


def test_plant_recording_gate_opens_only_for_its_own_token(rclpy_context, tmp_path):
    """A stale launcher's handshake subscriber (the untokenised topic, or another run's token)
    does not open the plant's recording gate, nor does its start timeout start it unrecorded;
    this run's token does. A bad token is refused."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import Empty

    from fes_graph.params import ConfigError
    from fes_msgs_py import topics as T
    from fes_msgs_py.auth import new_key_file
    from fes_plant_node.node import PlantNode

    key = str(new_key_file(tmp_path / "k"))

    def plant(token: str) -> PlantNode:
        return PlantNode(context=rclpy_context, parameter_overrides=[
            Parameter("wait_for_recorder", value=True), Parameter("recording_token", value=token),
            Parameter("auth_key_file", value=key), Parameter("start_timeout_s", value=0.0)])

    for bad in ("", "R1", "1abc", "a/b", "a" * 64):
        with pytest.raises(ConfigError, match="recording token"):
            plant(bad)
    node = plant("rthisrun")
    recorder = Node("fes_recorder", context=rclpy_context)
    subs = [recorder.create_subscription(T.msg_type(topic), topic, lambda _m: None, 10) for topic in node._pubs]

    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(recorder)
    ex.add_node(node)                 # its start poll runs: start_timeout_s 0 must not start it

    def ready_after(seconds: float) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
            if node._recorder_ready():
                return True
        return False

    try:
        stale = [recorder.create_subscription(Empty, t, lambda _m: None, 1)
                 for t in (T.RECORDING_READY, T.recording_ready_topic("rotherrun"))]
        assert not ready_after(1.5), "a stale launcher's gate opened this run's"
        assert not node._plant_started, "a recorded run started on its start timeout, unrecorded"
        subs.append(recorder.create_subscription(Empty, T.recording_ready_topic("rthisrun"), lambda _m: None, 1))
        assert ready_after(5.0), f"the run's own gate did not open ({len(stale)} stale gates beside it)"
        end = time.monotonic() + 2.0
        while not node._plant_started and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        assert node._plant_started
    finally:
        ex.shutdown()
        recorder.destroy_node()
        node.destroy_node()


def test_recording_gaps_name_what_keeps_the_recording_from_connecting(tmp_path):
    """The launcher's recording check, and the reason it gives when the recording never
    connects (a node's report without the recorder by name, e.g. still _NODE_NAME_UNKNOWN_)."""
    from fes_graph.run_records import write_record
    from fes_launch.recording import READY, recording_connected, recording_gaps

    ok = {"subscribers /clock": "1 matched of 1: fes_recorder"}
    unnamed = {"subscribers /stimulation/command": "2 matched of 2: _NODE_NAME_UNKNOWN_,stimulator_driver"}
    diag = {"plant": ok, "controller": unnamed}
    assert recording_gaps(tmp_path, diag, {"plant", "controller"}) == [
        "fes-record has not matched every publisher",
        "controller /stimulation/command: 2 matched of 2: _NODE_NAME_UNKNOWN_,stimulator_driver"]
    write_record(READY, {"ready": True}, tmp_path)
    assert recording_gaps(tmp_path, diag, {"plant"}) == [] and recording_connected(tmp_path, diag, {"plant"})
    assert recording_gaps(tmp_path, {"plant": {"subscribers /clock": "1 matched of 2: fes_recorder,x"}},
                          {"plant", "arm_model"}) == ["arm_model: no subscriber report yet",
                                                      "plant /clock: 1 matched of 2: fes_recorder,x"]
    assert not recording_connected(tmp_path, diag, {"plant", "controller"})


def test_recording_summary_counts_early_messages_per_topic_and_names_outside_publishers(tmp_path):
    """The hardware recipe's summary said "(and 2631 of the 8 they published before discovery)":
    the early messages in the bag are counted per topic, and a topic no graph node published (a
    sensor driver's) is listed apart, never as recorded-more-than-published."""
    from fes_graph.run_records import exit_record_name, write_record
    from fes_launch.recording import RECORDER_PROG, recording_summary
    write_record(exit_record_name("fes-controller-node"),
                 {"published": {"/stimulation/command": 100}, "early": {"/stimulation/command": 8}}, tmp_path)
    write_record(exit_record_name(RECORDER_PROG),
                 {"recorded": {"/stimulation/command": 95, "/joint_states": 2631}}, tmp_path)
    rec = recording_summary(tmp_path, {"controller": "fes-controller-node"})
    assert rec["early_recorded"] == {"/stimulation/command": 3}     # 95 - (100 - 8)
    assert rec["outside_graph"] == {"/joint_states": 2631}
    assert rec["lost"] == {} and rec["more_than_published"] == {}
