"""One member of a ring of processes that forward one message: the graph's transport doing no
work (``fes-bench ring``, started by ``fes_launch.ring``).

Member ``i`` of ``n`` subscribes ``/_fes_bench/ring_<i>`` and publishes ``/_fes_bench/ring_<i+1
mod n>`` (``std_msgs/Header``, the graph's tick QoS ``fes_msgs_py.qos.TICK_QOS``, spun on the
graph's executor ``fes_graph.spin.make_executor``), forwarding every message it takes.  One
lockstep tick of the node graph is such a lap of 4 processes (plant -> arm model -> controller
-> stimulator driver -> plant, each waiting for the one before), so what a lap costs here
bounds the lockstep tick from below on this machine.

With ``--clock`` every member runs on sim time (``use_sim_time``: rclpy subscribes ``/clock``)
and member 0 publishes ``/clock`` (``fes_msgs_py.qos.CLOCK_QOS``) at the start of every lap, one
tick time further, as the plant does in lockstep: what the graph's /clock costs.

Member 0 sends a probe (``frame_id`` "probe") every ``PROBE_PERIOD_S`` until one comes back
(every member up and matched), then times ``laps`` laps of one message (``frame_id`` "lap"),
dropping late probes, prints one JSON line (``lap_report``) and exits; the others forward until
SIGINT / SIGTERM.  Member 0 exits 1 when the ring does not close within ``timeout_s``.

With ``--rt-priority N`` a member schedules itself once its node is built
(``fes_graph.main.schedule``: SCHED_FIFO N, memory locked, RLIMIT_RTTIME guard, the mode of
``$FES_RT``), as a graph node does; its JSON gains ``scheduling`` (its record).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Header

from fes_graph.main import schedule
from fes_graph.params import ConfigError
from fes_graph.realtime import unschedule
from fes_graph.spin import StopSignals, make_executor
from fes_msgs_py import convert
from fes_msgs_py import topics as T
from fes_msgs_py.qos import CLOCK_QOS, TICK_QOS

RING_TOPIC = "/_fes_bench/ring_{}"
PROBE_PERIOD_S = 0.2
PROBE, LAP = "probe", "lap"
#: Sim time per lap with --clock [ns] (a 100 Hz tick).
LAP_TICK_NS = 10_000_000


def lap_report(lap_ns: list[int], processes: int, cpu_s: float) -> dict:
    """The JSON of member 0: laps, laps per second of the summed lap times, the lap times [ms]
    (mean, p50, p99, p99.9, max), mean hop [µs] (lap / processes), and member 0's CPU per lap [µs]
    (cpu_s: its process CPU time over the laps, every thread, middleware's included)."""
    import numpy as np

    ms = np.asarray(lap_ns, dtype=float) * 1e-6
    total_s = float(ms.sum()) * 1e-3
    return {"processes": processes, "laps": len(lap_ns), "wall_s": total_s,
            "laps_per_s": len(lap_ns) / total_s,
            "lap_ms": {"mean": float(ms.mean()), "p50": float(np.percentile(ms, 50)),
                       "p99": float(np.percentile(ms, 99)), "p99.9": float(np.percentile(ms, 99.9)),
                       "max": float(ms.max())},
            "hop_us_mean": float(ms.mean()) * 1e3 / processes,
            "member0_cpu_us_per_lap": cpu_s / len(lap_ns) * 1e6}


class RingMember(Node):
    """Forward ring_<index> to ring_<index+1>; member 0 also probes and times laps (and with
    clock publishes /clock every lap; every member then on sim time)."""

    def __init__(self, index: int, processes: int, laps: int, clock: bool = False) -> None:
        super().__init__(f"fes_ring_{index}", parameter_overrides=[Parameter("use_sim_time", value=clock)])
        self.index, self.processes, self.laps = index, processes, laps
        self.lap_ns: list[int] = []
        self.done = None                                 # member 0: a Future set after the last lap
        self._lap_start = 0
        self._cpu_start = 0.0
        self.cpu_s = 0.0                                 # member 0: process CPU over the laps [s]
        self._clock_pub = self.create_publisher(convert.Clock, T.CLOCK, CLOCK_QOS) if clock and index == 0 else None
        self._pub = self.create_publisher(Header, RING_TOPIC.format((index + 1) % processes), TICK_QOS)
        self.create_subscription(Header, RING_TOPIC.format(index), self._on_message, TICK_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._probe = self.create_timer(PROBE_PERIOD_S, self._send_probe, clock=steady) if index == 0 else None

    def _send_probe(self) -> None:
        self._pub.publish(Header(frame_id=PROBE))

    def _on_message(self, msg: Header) -> None:
        if self.index != 0:
            self._pub.publish(msg)
        elif msg.frame_id == LAP:
            self._lap_done()
        elif self._probe is not None:                   # the first probe back: the ring is closed
            self.destroy_timer(self._probe)
            self._probe = None
            self._cpu_start = time.process_time()
            self._send_lap()

    def _send_lap(self) -> None:
        self._lap_start = time.perf_counter_ns()
        if self._clock_pub is not None:
            self._clock_pub.publish(convert.clock_msg((len(self.lap_ns) + 1) * LAP_TICK_NS))
        self._pub.publish(Header(frame_id=LAP))

    def _lap_done(self) -> None:
        self.lap_ns.append(time.perf_counter_ns() - self._lap_start)
        if len(self.lap_ns) < self.laps:
            self._send_lap()
        else:
            self.cpu_s = time.process_time() - self._cpu_start
            if self.done is not None:
                self.done.set_result(None)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fes_graph.ring", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--index", type=int, required=True, help="this member's place, 0..processes-1")
    ap.add_argument("--processes", type=int, required=True, help="members in the ring (>= 2)")
    ap.add_argument("--laps", type=int, default=2000, help="laps member 0 times (>= 1)")
    ap.add_argument("--clock", action="store_true", help="members on sim time, member 0 publishes /clock per lap")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="member 0: longest wait for the ring [s]")
    ap.add_argument("--rt-priority", type=int, default=0, choices=range(100), metavar="N",
                    help="SCHED_FIFO priority 1..99 once built (0: the default scheduler, the default)")
    args = ap.parse_args(argv)
    if args.processes < 2 or not 0 <= args.index < args.processes or args.laps < 1 or not args.timeout_s > 0:
        ap.error("needs processes >= 2, 0 <= index < processes, laps >= 1, timeout-s > 0")
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = RingMember(args.index, args.processes, args.laps, args.clock)
    executor = make_executor()
    executor.add_node(node)
    code = 0
    try:
        sched = schedule(f"fes_graph.ring_{args.index}", args.rt_priority)
    except ConfigError as exc:
        print(f"fes_graph.ring: error: {exc}", file=sys.stderr)
        return 2
    with StopSignals() as stop:
        if args.index == 0:
            node.done = stop.future(executor)
            stop.spin(executor, node.done, timeout_sec=args.timeout_s)
            if len(node.lap_ns) == args.laps:
                report = lap_report(node.lap_ns, args.processes, node.cpu_s)
                report["member0_clock_s"] = node.get_clock().now().nanoseconds * 1e-9   # sim time with --clock
                report["scheduling"] = sched.as_dict()
                print(json.dumps(report), flush=True)
            else:
                print(f"fes_graph.ring: error: {len(node.lap_ns)} of {args.laps} laps within "
                      f"{args.timeout_s:g} s", file=sys.stderr)
                code = 1
        else:
            stop.spin(executor)
    unschedule()
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
