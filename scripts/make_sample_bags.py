#!/usr/bin/env python3
"""Make the small sample bag(s) under ``tests/data/`` deterministically.

The message bytes are real CDR: each message is published on an isolated, localhost-only ROS
graph (its own ``ROS_DOMAIN_ID``, leased like the tests do) and taken back from a
``raw=True`` subscription, so the bag holds exactly what the middleware puts on the wire
(``rclpy.serialization.serialize_message`` is not used: with these wheels it returns a
longer buffer with garbage padding). The times are synthetic (a 50 Hz timeline starting at
t = 100 s), so the file is the same byte for byte on every run.

``tests/data/sample_50hz_2s.mcap``: 2 s at 50 Hz (100 ticks) of ``/clock``,
``/joint_states``, ``/handle_wrench``, ``/stimulation/command``; message k has
``stamp = log_time = publish_time = 100 s + k * 20 ms``; joint_states position =
(0.01 k, -0.02 k, 0.03 k) [rad]; handle_wrench force.x = k [N]; command pulse widths
(k, 2k, 3k) [us]. Metadata ``run_config`` and an attachment ``run_config.json``.

Usage: ``python scripts/make_sample_bags.py [--out tests/data]`` (with AMENT_PREFIX_PATH set
to the venv prefix, or run from the venv; the script sets it when missing).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

TICKS = 100
PERIOD_NS = 20_000_000
T0_NS = 100_000_000_000
SAMPLE_NAME = "sample_50hz_2s.mcap"
RUN_CONFIG = {"purpose": "bags test sample", "rate_hz": "50", "ticks": str(TICKS),
              "seed": "0", "mode": "synthetic"}
LIBRARY = "fes-bags sample (scripts/make_sample_bags.py)"
TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/handle_wrench": "geometry_msgs/msg/WrenchStamped",
    "/stimulation/command": "sensor_msgs/msg/JointState",
}


def messages(k: int) -> dict:
    """The tick-k messages (rclpy objects), keyed by topic."""
    from geometry_msgs.msg import WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    sec, nsec = divmod(T0_NS + k * PERIOD_NS, 1_000_000_000)
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = sec, nsec
    js = JointState()
    js.header.stamp = clock.clock
    js.header.frame_id = "ankle"
    js.name = ["ankle", "knee", "hip"]
    js.position = [0.01 * k, -0.02 * k, 0.03 * k]
    js.velocity = [0.5, -1.0, 1.5]
    w = WrenchStamped()
    w.header.stamp = clock.clock
    w.header.frame_id = "ankle"
    w.wrench.force.x = float(k)
    w.wrench.force.y = 100.0 + k
    w.wrench.torque.z = -0.5 * k
    cmd = JointState()
    cmd.header.stamp = clock.clock
    cmd.name = ["quadriceps", "hamstrings", "gluteus"]
    cmd.position = [float(k), 2.0 * k, 3.0 * k]
    cmd.velocity = [20.0, 20.0, 20.0]
    cmd.effort = [50.0, 40.0, 60.0]
    return {"/clock": clock, "/joint_states": js, "/handle_wrench": w,
            "/stimulation/command": cmd}


def capture_cdr(timeout_s: float = 20.0) -> dict[str, list[bytes]]:
    """Publish every message and return the raw CDR received, per topic, in tick order."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from bags.reader import message_class
    from fes_launch.processes import DomainLease

    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    with DomainLease() as lease:
        os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        try:
            node = rclpy.create_node("sample_bag_maker", context=ctx)
            got: dict[str, list[bytes]] = {t: [] for t in TOPICS}
            pubs, subs = {}, []
            for t, type_name in TOPICS.items():
                cls = message_class(type_name)
                pubs[t] = node.create_publisher(cls, t, qos)
                subs.append(node.create_subscription(
                    cls, t, lambda data, t=t: got[t].append(data), qos, raw=True))
            from rclpy.executors import SingleThreadedExecutor
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            deadline = time.monotonic() + timeout_s
            while any(p.get_subscription_count() < 1 for p in pubs.values()):
                if time.monotonic() > deadline:
                    raise RuntimeError("loopback subscriptions never matched")
                ex.spin_once(timeout_sec=0.05)
            for k in range(TICKS):
                for t, msg in messages(k).items():
                    pubs[t].publish(msg)
                ex.spin_once(timeout_sec=0.0)
            while any(len(v) < TICKS for v in got.values()):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"loopback lost messages: "
                                       f"{ {t: len(v) for t, v in got.items()} }")
                ex.spin_once(timeout_sec=0.05)
            ex.shutdown()
            node.destroy_node()
        finally:
            ctx.try_shutdown()
    return got


def write_sample(out_dir: Path) -> Path:
    from bags.recorder import stamp_ns_from_cdr
    from bags.writer import BagWriter, replacing, default_qos_dict

    cdr = capture_cdr()
    path = out_dir / SAMPLE_NAME
    qos = default_qos_dict()
    qos.update(liveliness="automatic")
    with replacing(path) as tmp:
        w = BagWriter(tmp, library=LIBRARY, max_chunk_interval_s=None, chunk_size=16 * 1024)
        for t, type_name in TOPICS.items():
            w.add_topic(t, type_name, [dict(qos, depth=1) if t == "/clock" else qos])
        w.add_metadata("run_config", RUN_CONFIG)
        w.add_attachment("run_config.json", json.dumps(RUN_CONFIG, sort_keys=True).encode(),
                         "application/json", log_time_ns=T0_NS, create_time_ns=T0_NS)
        for k in range(TICKS):
            t_ns = T0_NS + k * PERIOD_NS
            for t in TOPICS:
                data = cdr[t][k]
                stamp = stamp_ns_from_cdr(data)
                if stamp != t_ns:
                    raise RuntimeError(f"{t} tick {k}: stamp {stamp} != {t_ns} (order changed?)")
                w.write(t, data, log_time_ns=t_ns, publish_time_ns=stamp)
        w.close()
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = write_sample(args.out)
    print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
