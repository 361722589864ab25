#!/usr/bin/env python3
"""Make ``tests/data/report_open_loop_50hz_3s.mcap``: an in-process run recorded as the graph would.

The run: ``fes_sim.runner.run`` with strategy ``open_loop``, 3 s at 50 Hz (150 ticks), default
plant, arm and reference.  Per tick t_k the bag holds what the nodes publish, built with
``fes_msgs_py.convert`` exactly as the node shells do (``fes_plant_node.node`` ``_publish_state``,
``fes_controller_node.core.ControllerCore``, the arm node, the stimulator driver):

``/clock``, ``/joint_states``, ``/shoulder_state``, ``/plant/ground_reaction`` (torque.z =
COP x * F_y, torque 0 without floor contact), ``/plant/seat_reaction``, ``/plant/muscles`` (the
nine muscle groups), ``/handle_wrench``, ``/stimulation/command`` and ``/stimulation/applied``
(the safety gate's output; current 100 mA on active channels), all stamped t_k; log_time =
publish_time = t_k (sim time, as the recorder logs in lockstep).  Not included (to keep the
file small; fes-report does not read them): ``/plant/stick_figure``, ``/diagnostics``.

The message bytes are real CDR: every message is published on an isolated, localhost-only
ROS graph (a leased ``ROS_DOMAIN_ID``) and taken back from a ``raw=True`` subscription, as
``scripts/make_sample_bags.py`` does (``rclpy.serialization.serialize_message`` pads, see
ARCHITECTURE.md).  Chunks are lz4-compressed.  Metadata ``run_config`` (strategy, rate,
duration, ...) and the attachment ``inprocess_metrics.json`` (``compute_metrics`` of the same
in-process run when the file was made) let tests check ``fes-report`` against the run.

Usage: ``python scripts/make_report_bag.py [--out tests/data]`` (sets AMENT_PREFIX_PATH to the
venv prefix when missing).  Regenerate after a change of the plant, arm or strategy models
(tests/test_report.py then says so).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

NAME = "report_open_loop_50hz_3s.mcap"
STRATEGY = "open_loop"
DURATION_S = 3.0
RATE_HZ = 50.0
LIBRARY = "fes-bags report sample (scripts/make_report_bag.py)"
#: Bag topic -> contract topic, in publishing order within a tick.
TOPICS = ("/clock", "/joint_states", "/shoulder_state", "/plant/ground_reaction",
          "/plant/seat_reaction", "/plant/muscles", "/handle_wrench",
          "/stimulation/command", "/stimulation/applied")


class RecordingStrategy:
    """Wraps a strategy and keeps every Stimulation it answered (for stimulation/command)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.answers = []

    def command(self, m):
        stim = self.inner.command(m)
        self.answers.append(stim)
        return stim


def simulate(strategy: str = STRATEGY, duration_s: float = DURATION_S, rate_hz: float = RATE_HZ):
    """(trace, stimulations) of the in-process run the bag records."""
    from fes_controller_node.strategies import make_strategy
    from fes_sim.runner import RunConfig, run
    rec = RecordingStrategy(make_strategy(strategy))
    trace = run(rec, RunConfig(duration_s, rate_hz))
    return trace, rec.answers


def tick_messages(trace, answers, k: int) -> dict:
    """Bag topic -> rclpy message of tick k (what the nodes publish at t_k)."""
    from fes_msgs_py import convert
    from fes_plant_node.params import MUSCLE_GROUPS
    from fes_msgs_py.stimulation import stimulation_command
    from fes_msgs_py.timebase import tick_ns
    t = tick_ns(k, trace.rate_hz)
    o, load, stim = trace.outputs[k], trace.loads[k], answers[k]
    fx, fy = o.ground_reaction_n
    cop = o.cop_m if math.isfinite(o.cop_m) else None     # as fes_plant_node.node
    return {
        "/clock": convert.clock_msg(t),
        "/joint_states": convert.joint_state_msg(o.joint_angle_rad, o.joint_rate_rad_s, t),
        "/shoulder_state": convert.shoulder_state_msg(o.shoulder_state, t),
        "/plant/ground_reaction": convert.reaction_msg(fx, fy, t, cop_x_m=cop),
        "/plant/seat_reaction": convert.reaction_msg(*o.seat_force_n, t),
        "/plant/muscles": convert.muscles_msg(o.activation, o.fitness, o.muscle_force_n, t,
                                              names=MUSCLE_GROUPS),
        "/handle_wrench": convert.shoulder_load_msg(load, t),
        "/stimulation/command": convert.stim_command_msg(
            stimulation_command(stim.pulse_width_us, stim.frequency_hz, t)),
        "/stimulation/applied": convert.stim_command_msg(
            stimulation_command(trace.applied_pw_us[k], trace.applied_f_hz[k], t)),
    }


def capture_cdr(per_tick: list[dict], timeout_s: float = 60.0) -> list[dict[str, bytes]]:
    """Publish each tick's messages on a leased localhost domain; the raw CDR received, per tick.

    KEEP_ALL / RELIABLE for the capture, so nothing is dropped (the bag records the graph's
    offered QoS, fes_msgs_py.qos, separately)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from fes_launch.processes import DomainLease

    topics = list(per_tick[0])
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    with DomainLease() as lease:
        os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=lease.domain_id)
        try:
            node = rclpy.create_node("report_bag_maker", context=ctx)
            got: dict[str, list[bytes]] = {t: [] for t in topics}
            pubs, subs = {}, []
            for t in topics:
                cls = type(per_tick[0][t])
                pubs[t] = node.create_publisher(cls, t, qos)
                subs.append(node.create_subscription(
                    cls, t, lambda data, t=t: got[t].append(bytes(data)), qos, raw=True))
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            deadline = time.monotonic() + timeout_s
            while any(p.get_subscription_count() < 1 for p in pubs.values()):
                if time.monotonic() > deadline:
                    raise RuntimeError("loopback subscriptions never matched")
                ex.spin_once(timeout_sec=0.05)
            for msgs in per_tick:
                for t in topics:
                    pubs[t].publish(msgs[t])
                ex.spin_once(timeout_sec=0.0)
            while any(len(v) < len(per_tick) for v in got.values()):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"loopback lost messages: { {t: len(v) for t, v in got.items()} }")
                ex.spin_once(timeout_sec=0.05)
            ex.shutdown()
            node.destroy_node()
        finally:
            ctx.try_shutdown()
    return [{t: got[t][k] for t in topics} for k in range(len(per_tick))]


def write_bag(path: Path, strategy: str = STRATEGY, duration_s: float = DURATION_S,
              rate_hz: float = RATE_HZ) -> dict:
    """Simulate, capture, write the bag at path; returns the in-process metrics."""
    from bags.recorder import qos_to_dict, stamp_ns_from_cdr
    from bags.writer import BagWriter, replacing
    from fes_msgs_py.qos import qos_for
    from fes_msgs_py.topics import GRAPH_TOPICS
    from fes_sim.cli import json_safe
    from fes_sim.metrics import RunArrays, compute_metrics
    from fes_msgs_py.timebase import tick_ns
    from fes_plant_node.patients import resolve_patient

    trace, answers = simulate(strategy, duration_s, rate_hz)
    metrics = compute_metrics(RunArrays.from_trace(trace), strategy)
    metrics["realtime_factor"] = None            # wall time: not reproducible, not in a bag
    per_tick = [tick_messages(trace, answers, k) for k in range(len(trace.outputs))]
    cdr = capture_cdr(per_tick)
    run_config = {"strategy": strategy, "rate_hz": f"{rate_hz:g}", "duration_s": f"{duration_s:g}",
                  "ticks": str(len(per_tick)), "mode": "in-process run (fes_sim.runner), recorded "
                  "as the node graph publishes it", "seed": "0",
                  "generator": "scripts/make_report_bag.py",
                  "patient": json.dumps(resolve_patient("paper").as_dict(), sort_keys=True)}
    with replacing(path) as tmp:
        w = BagWriter(tmp, library=LIBRARY, max_chunk_interval_s=None, compression="lz4",
                      chunk_size=64 * 1024)
        for t in TOPICS:
            w.add_topic(t, GRAPH_TOPICS[t.lstrip("/") if t != "/clock" else t],
                        [qos_to_dict(qos_for(t.lstrip("/") if t != "/clock" else t))])
        w.add_metadata("run_config", run_config)
        w.add_attachment("inprocess_metrics.json",
                         json.dumps(json_safe(metrics), indent=1, sort_keys=True).encode(),
                         "application/json", log_time_ns=0, create_time_ns=0)
        for k, msgs in enumerate(cdr):
            t_ns = tick_ns(k, rate_hz)
            for t in TOPICS:
                data = msgs[t]
                stamp = stamp_ns_from_cdr(data)
                if stamp != t_ns:
                    raise RuntimeError(f"{t} tick {k}: stamp {stamp} != {t_ns} (order changed?)")
                w.write(t, data, log_time_ns=t_ns, publish_time_ns=t_ns)
        w.close()
    return metrics


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "tests" / "data")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / NAME
    write_bag(path)
    print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
