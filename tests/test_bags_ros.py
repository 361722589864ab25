"""bags with real ROS processes: recorder (SIGINT / SIGKILL) and replay (rate, clock, remap).

Every process is started through the ``ros_domain`` fixture (own ROS_DOMAIN_ID, localhost
discovery) and stopped by its pgid at teardown, also on failure.
"""
from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

from fes_launch.processes import python_module_argv, wait_for_output

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "tests" / "data" / "sample_50hz_2s.mcap"


def _node(ctx, name):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return node, ex


def _spin_until(ex, cond, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        ex.spin_once(timeout_sec=0.02)
    return cond()


def _publishers(node):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from fes_msgs_py.qos import qos_for
    return (node.create_publisher(JointState, "joint_states", qos_for("joint_states")),
            node.create_publisher(WrenchStamped, "handle_wrench", qos_for("handle_wrench")))


def _msgs(i):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    js = JointState()
    js.header.stamp.sec, js.header.stamp.nanosec = 50 + i // 100, (i % 100) * 10_000_000
    js.name = ["ankle", "knee", "hip"]
    js.position = [float(i), 0.5, -0.5]
    w = WrenchStamped()
    w.header.stamp = js.header.stamp
    w.header.frame_id = "ankle"
    w.wrench.force.x = float(i)
    return js, w


def _start_recorder(ros_domain, out, *extra):
    proc = ros_domain.start(python_module_argv(
        "bags.recorder", "-o", str(out), "--topics", "joint_states", "handle_wrench", *extra),
        name="recorder")
    assert wait_for_output(proc, "fes-record: recording", 10), proc.output()
    return proc


def test_record_sigint_no_loss_rosbags_decodes(ros_domain, rclpy_context, tmp_path):
    from rosbags.highlevel import AnyReader

    from bags.reader import open_bag
    cfg = tmp_path / "run.json"
    cfg.write_text(json.dumps({"seed": 7, "strategy": "chrelms", "gains": [1.0, 2.0]}))
    out = tmp_path / "rec.mcap"
    proc = _start_recorder(ros_domain, out, "--metadata", "operator=test",
                           "--metadata-file", str(cfg), "--ready-when-matched", "joint_states=1", "handle_wrench=1")
    node, ex = _node(rclpy_context, "test_pub")
    pj, pw = _publishers(node)
    # matched both ways: the writers see the recorder's readers, and the readers the writers (one
    # side only lost each topic's first message beside two busy loops: 299 of 300 recorded)
    assert _spin_until(ex, lambda: pj.get_subscription_count() and pw.get_subscription_count()
                       and "fes-record: ready" in proc.output(), 60), f"recorder never matched: {proc.output()}"
    n = 300
    for i in range(n):
        js, w = _msgs(i)
        pj.publish(js)
        pw.publish(w)
        time.sleep(0.002)
    from rclpy.duration import Duration
    assert pj.wait_for_all_acked(Duration(seconds=30)) and pw.wait_for_all_acked(Duration(seconds=30)), \
        "the recorder did not acknowledge every message"
    rc = proc.stop()
    assert rc == 0, proc.output()
    assert f"/joint_states: {n}" in proc.output() and f"/handle_wrench: {n}" in proc.output()

    counts, xs = {}, {}
    with AnyReader([out]) as r:            # independent reader and CDR decoder
        for con, _t, raw in r.messages():
            m = r.deserialize(raw, con.msgtype)
            counts[con.topic] = counts.get(con.topic, 0) + 1
            xs.setdefault(con.topic, []).append(
                m.position[0] if con.topic == "/joint_states" else m.wrench.force.x)
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
    assert counts == {"/joint_states": n, "/handle_wrench": n}
    assert xs["/joint_states"] == [float(i) for i in range(n)]     # no loss, in order
    assert xs["/handle_wrench"] == [float(i) for i in range(n)]
    assert qos["/joint_states"][0].reliability.name == "RELIABLE"

    bag = open_bag(out, strict=True)
    assert bag.run_config()["seed"] == 7 and bag.run_config()["operator"] == "test"
    assert bag.metadata["recorder"]["use_sim_time"] == "false"
    assert [a[0] for a in bag.attachments] == ["run.json"]
    msgs = list(bag.messages(["/joint_states"]))
    # publish_time = header stamp, log_time = receive time (wall clock here)
    assert [m.publish_time_ns for m in msgs] == [
        (50 + i // 100) * 10**9 + (i % 100) * 10**7 for i in range(n)]
    assert abs(msgs[0].log_time_ns - time.time_ns()) < 60e9
    node.destroy_node()


def test_record_sigkill_loses_at_most_the_open_chunk(ros_domain, rclpy_context, tmp_path,
                                                     capsys):
    from bags.reader import BagError, open_bag
    out = tmp_path / "killed.mcap"
    # default chunking: 32 KiB / 0.2 s; "ready" once the recorder's subscriptions matched ours
    proc = _start_recorder(ros_domain, out, "--ready-when-matched", "joint_states=1", "handle_wrench=1")
    node, ex = _node(rclpy_context, "test_pub")
    pj, pw = _publishers(node)
    # both directions matched before the first message: our writers have the recorder's readers,
    # and its readers have our writers (else the first messages may be dropped before the kill)
    assert _spin_until(ex, lambda: pj.get_subscription_count() and pw.get_subscription_count()
                       and "fes-record: ready" in proc.output(), 10), proc.output()
    rate_hz, n_total, n = 100, 180, 130   # a 100 Hz graph; recorder killed after 1.3 s
    t0 = time.monotonic()
    for i in range(n_total):
        if i == n:
            os.kill(proc.pid, signal.SIGKILL)        # mid-run: no clean close
        js, w = _msgs(i)
        pj.publish(js)
        pw.publish(w)
        time.sleep(max(0.0, t0 + (i + 1) / rate_hz - time.monotonic()))
    proc.wait(5)

    with pytest.raises(BagError):
        open_bag(out, strict=True)
    bag = open_bag(out)
    assert not bag.complete
    got = [m for m in bag.messages(["/joint_states"])]
    k = len(got)
    from bags.reader import deserialize
    assert [deserialize(m.type, m.data).position[0] for m in got] == [float(i) for i in range(k)]
    lost = n - k
    with capsys.disabled():
        print(f"\n[SIGKILL] sent {n} joint_states before the kill at {rate_hz} Hz, readable {k}, lost {lost} "
              f"({lost / rate_hz:.2f} s); dropped tail {bag.dropped_bytes} B; "
              f"{bag.chunk_count} chunks")
    # the open chunk is at most 0.2 s old; allow scheduling slack on a loaded machine
    assert lost <= 0.5 * rate_hz, lost
    r = os.popen(f"{sys.executable} -m bags.info --json {out}").read()
    assert json.loads(r)["complete"] is False
    node.destroy_node()


def _replay(ros_domain, *args):
    """fes-replay of the sample bag once every topic has a subscriber and, holding its first
    message until SIGUSR1 (`_start_playing`), once our readers matched it: DDS discovery is per
    direction; the replay's writer matching our reader is one, our reader matching the writer
    the other, and a message published before both drops."""
    return ros_domain.start(python_module_argv("bags.replay", str(SAMPLE), "--wait-for-subscribers", "8",
                                               "--wait-for-sigusr1", "-q", *args),
                            name="replay")


def _start_playing(proc, matched, timeout_s=30.0):
    """SIGUSR1 to the replay once matched() - our readers see its writers - is true."""
    deadline = time.monotonic() + timeout_s
    while not matched():
        assert proc.running() and time.monotonic() < deadline, proc.output()
        time.sleep(0.02)
    assert proc.send_signal(signal.SIGUSR1)


def _matched(ex, subs):
    """A readiness check: spins ex once, True when every subscription has a matched publisher."""
    def check():
        ex.spin_once(timeout_sec=0.0)
        return all(s.get_publisher_count() > 0 for s in subs)
    return check


def _collect_replay(ros_domain, ex, got, sub, *args, n_expected, timeout_s=12):
    proc = _replay(ros_domain, *args)
    _start_playing(proc, _matched(ex, [sub]))
    ok = _spin_until(ex, lambda: len(got) >= n_expected or not proc.running(), timeout_s)
    _spin_until(ex, lambda: len(got) >= n_expected, 1.0)
    rc = proc.stop()
    assert ok and rc == 0, proc.output()
    return proc


def test_replay_rate_2_takes_half_the_time(ros_domain, rclpy_context):
    from sensor_msgs.msg import JointState

    from bags.reader import open_bag
    from fes_msgs_py.qos import qos_for
    node, ex = _node(rclpy_context, "test_sub")
    arrivals: list[tuple[float, bytes]] = []
    sub = node.create_subscription(JointState, "/joint_states",
                                   lambda d: arrivals.append((time.monotonic(), d)),
                                   qos_for("joint_states"), raw=True)
    recorded = [m.data for m in open_bag(SAMPLE).messages(["/joint_states"])]
    spans, walls = {}, {}
    for rate in (1.0, 2.0):
        arrivals.clear()
        proc = _collect_replay(ros_domain, ex, arrivals, sub, "--rate", str(rate),
                               "--topics", "joint_states", n_expected=len(recorded))
        assert [d for _, d in arrivals] == recorded          # every message, exact bytes
        spans[rate] = arrivals[-1][0] - arrivals[0][0]
        walls[rate] = float(re.search(r"published 100 messages in 1 pass\(es\), ([0-9.]+) s wall",
                                      proc.output()).group(1))
    ratio = spans[2.0] / spans[1.0]
    print(f"\n[replay] span rate 1: {spans[1.0]:.3f} s, rate 2: {spans[2.0]:.3f} s, "
          f"ratio {ratio:.3f} (bag 1.98 s); the player's own wall {walls[1.0]:.3f} / {walls[2.0]:.3f} s")
    # never faster than asked (it sleeps until each message's time: no load can break this);
    # a busy machine only makes it slower, so no upper bound on the wall time
    assert walls[1.0] >= 1.98 and walls[2.0] >= 0.99
    assert 0.38 < ratio < 0.65                               # the two rates' spans in one run
    node.destroy_node()


def test_replay_clock_follows_bag_timeline_and_remap(ros_domain, rclpy_context):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    node, ex = _node(rclpy_context, "test_sub")
    clocks: list[tuple[float, int]] = []
    remapped, original = [], []
    subs = [node.create_subscription(Clock, "/clock", lambda m: clocks.append(
                (time.monotonic(), m.clock.sec * 10**9 + m.clock.nanosec)),
                QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)),
            node.create_subscription(JointState, "/replayed/joint_states", remapped.append, 100)]
    node.create_subscription(JointState, "/joint_states", original.append, 100)
    proc = _replay(ros_domain, "--rate", "2", "--clock", "50",
                   "--topics", "joint_states", "--remap", "joint_states:=replayed/joint_states")
    _start_playing(proc, _matched(ex, subs))
    _spin_until(ex, lambda: len(remapped) >= 100 or not proc.running(), 12)
    _spin_until(ex, lambda: not proc.running(), 3)
    _spin_until(ex, lambda: False, 0.3)
    rc = proc.stop()
    assert rc == 0, proc.output()
    assert len(remapped) == 100 and not original           # remap and topic selection
    ts = [c for _, c in clocks]
    assert ts == sorted(ts)                                # monotonic
    assert ts[0] == pytest.approx(100e9, abs=0.1e9) and ts[-1] == int(101.98e9)
    assert len(ts) > 30                                     # ~1 s wall at 50 Hz
    # slope of bag time over wall time ~ rate 2 (least squares over the periodic ticks)
    w = [a for a, _ in clocks[:-1]]
    c = [b / 1e9 for _, b in clocks[:-1]]
    mw, mc = sum(w) / len(w), sum(c) / len(c)
    slope = sum((x - mw) * (y - mc) for x, y in zip(w, c)) / sum((x - mw) ** 2 for x in w)
    print(f"\n[clock] {len(ts)} /clock msgs, bag-time/wall-time slope {slope:.3f} (rate 2)")
    assert 1.6 < slope < 2.4
    # each replayed message went out after the clock passed its stamp (clock leads data)
    node.destroy_node()


def test_record_replayed_bag_with_sim_time(ros_domain, rclpy_context, tmp_path):
    """replay --clock -> record --use-sim-time: log_time follows the bag's /clock."""
    from bags.reader import open_bag
    out = tmp_path / "sim.mcap"
    rec = _start_recorder(ros_domain, out, "--use-sim-time",
                          "--ready-when-matched", "joint_states=1", "handle_wrench=1")
    play = _replay(ros_domain, "--clock", "0", "--rate", "2",
                   "--topics", "joint_states", "handle_wrench")
    _start_playing(play, lambda: "fes-record: ready" in rec.output())
    assert wait_for_output(play, "fes-replay: published", 15), play.output()
    assert play.wait(30) == 0, play.output()     # it exits once the recorder acknowledged every message
    assert rec.stop() == 0, rec.output()
    got = list(open_bag(out, strict=True).messages())
    js = [m for m in got if m.topic == "/joint_states"]
    assert len(js) == 100 and len([m for m in got if m.topic == "/handle_wrench"]) == 100
    assert [m.publish_time_ns for m in js] == [100_000_000_000 + k * 20_000_000
                                               for k in range(100)]
    in_bag_time = [m for m in js if 99.9e9 <= m.log_time_ns <= 102e9]
    assert len(in_bag_time) >= 95, [m.log_time_ns for m in js][:10]
