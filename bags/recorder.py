"""``fes-record``: record topics to an MCAP bag the way ``ros2 bag record -s mcap`` does.

Subscriptions are ``raw=True``: the exact CDR bytes received are written, never re-serialized
(``rclpy.serialization.serialize_message`` with these wheels returns a buffer longer than the
CDR, with garbage padding, which the ``rosbags`` reader rejects).

Times:

* ``log_time`` = receive time on the node's clock (sim time with ``--use-sim-time``; in a
  lockstep run the plant publishes ``/clock``; before the first ``/clock`` arrives sim time
  is 0).
* ``publish_time`` = the message's stamp where the type starts with one (``std_msgs/Header``
  or ``builtin_interfaces/Time`` as first field, e.g. rosgraph_msgs/Clock), read directly from
  the CDR: after the 4-byte encapsulation header (``00 01`` = little endian) come ``int32 sec``
  and ``uint32 nanosec``. Otherwise (or if the stamp is negative/invalid) ``log_time``.

QoS: each subscription requests the contract's reliability/durability as a subscriber of the
graph does (``fes_msgs_py.qos.subscription_qos``: the sensor topics best-effort unless
``--use-sim-time``, so a best-effort sensor driver is recorded too) or, for other topics, adapts to the publishers' offers like
rosbag2; depth is ``--qos-depth`` (default 1000, so the DDS reader buffers while Python is
busy). The channel's ``offered_qos_profiles`` are the profiles the publishers offer
(``get_publishers_info_by_topic``), queried when the first message of a topic arrives.

Start handshake (``--ready-when-matched TOPIC=N ...``, used by ``fes-launch --record``): once
each listed topic's subscription has at least N *matched* publishers
(``Subscription.get_publisher_count()``, the middleware's matched count, not the graph
cache), the recorder prints ``fes-record: ready (matched ...)`` and writes the record
``fes-record.ready`` in ``$FES_RUN_DIR`` (``fes_graph.run_records``; also
``fes-record.recording`` once subscribed and ``fes-record.exit`` with the per-topic counts at
exit).  That is the reader side
only: a publisher may not have matched the recorder's reader yet (discovery is per pair and
per direction; a lag of seconds was seen), so fes-launch also waits for every node to report
its publishers matched (see ``fes_msgs_py.topics.RECORDING_READY``).

Scheduling (``--rt-priority N``, fes-launch gives it): once subscribed, the recorder schedules
itself (``fes_graph.main.schedule``: SCHED_FIFO N, memory locked, RLIMIT_RTTIME guard; the mode
of ``$FES_RT``), back to SCHED_OTHER when its spin ends; at close the bag gets a metadata record
``graph.scheduling``: every ``<prog>.scheduling`` record of the run directory (prog -> JSON),
how each process of the run was scheduled.

SIGINT/SIGTERM: stop taking new work, drain what is already queued, close the bag with its
summary, print counts per topic, exit 0.

Usage::

    python -m bags.recorder -o run.mcap [--topics T ...] [--all] [--use-sim-time]
        [--metadata KEY=VALUE ...] [--metadata-file run.json] [--chunk-size BYTES]
        [--chunk-interval S] [--compression none|lz4|zstd] [--ready-when-matched TOPIC=N ...]
        [--rt-priority N] [--ros-args ...]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import struct
import sys
import time
from importlib.metadata import PackageNotFoundError, version

from fes_graph.cli import split_ros_args
from fes_graph.run_records import RUN_DIR_ENV, read_scheduling, write_record

from . import msgdefs
from .writer import (DEFAULT_CHUNK_SIZE, DEFAULT_MAX_CHUNK_INTERVAL_S, INFINITE_NS, LIBRARY,
                     BagWriter, duration_dict)

#: How often the start handshake and topics given by name are looked at until found [s, steady].
CHECK_S = 0.05
#: The drain at exit ends after this long without a message [s].
DRAIN_QUIET_S = 0.1

_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def stamp_ns_from_cdr(data: bytes) -> int | None:
    """Stamp [ns] of a CDR message whose first field is a Time (or a Header); None if invalid.

    CDR layout: bytes 0-1 encapsulation id (0x0000 CDR big endian, 0x0001 CDR little endian),
    bytes 2-3 options, then the body aligned at offset 4: int32 sec, uint32 nanosec.
    """
    if len(data) < 12 or data[0] != 0:
        return None
    if data[1] == 1:
        sec, nsec = _STAMP.unpack_from(data, 4)
    elif data[1] == 0:
        sec, nsec = _STAMP_BE.unpack_from(data, 4)
    else:
        return None   # parameter-list / XCDR2 encodings: not parsed here
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


def qos_to_dict(qos) -> dict:
    """rclpy QoSProfile -> the dict form of ``offered_qos_profiles`` (rosbag2 v9 names)."""
    def dur(d) -> dict:
        ns = d.nanoseconds if hasattr(d, "nanoseconds") else int(d)
        return duration_dict(min(max(ns, 0), INFINITE_NS))

    def enum_name(e) -> str:
        return e.name.lower()

    return {"history": enum_name(qos.history), "depth": int(qos.depth),
            "reliability": enum_name(qos.reliability), "durability": enum_name(qos.durability),
            "deadline": dur(qos.deadline), "lifespan": dur(qos.lifespan),
            "liveliness": enum_name(qos.liveliness),
            "liveliness_lease_duration": dur(qos.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions)}


def parse_metadata_args(pairs: list[str], json_file: str | None) -> dict[str, str]:
    """``KEY=VALUE`` strings and a JSON object file -> str->str (non-str values as JSON)."""
    out: dict[str, str] = {}
    if json_file:
        try:
            with open(json_file, encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--metadata-file {json_file!r}: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"--metadata-file {json_file!r} must hold a JSON object")
        for k, v in data.items():
            out[str(k)] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
    for p in pairs:
        if "=" not in p:
            raise ValueError(f"--metadata expects KEY=VALUE, got {p!r}")
        k, v = p.split("=", 1)
        if not k:
            raise ValueError(f"--metadata key is empty in {p!r}")
        out[k] = v
    return out


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def writer_library() -> str:
    return LIBRARY


def default_topics() -> dict[str, str]:
    from fes_msgs_py.topics import GRAPH_TOPICS
    return dict(GRAPH_TOPICS)


class Recorder:
    """The recording node: raw subscriptions -> :class:`BagWriter`. ROS is imported lazily."""

    def __init__(self, node, writer: BagWriter, topics: dict[str, str] | None,
                 discover_all: bool = False, qos_depth: int = 1000,
                 discovery_period_s: float = 0.5):
        from rclpy.clock import Clock, ClockType
        self.node = node
        self.writer = writer
        self.qos_depth = qos_depth
        self.discover_all = discover_all
        self.subs: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.sub_qos: dict[str, object] = {}
        self.stamped: dict[str, bool] = {}
        self.counts: dict[str, int] = {}
        self.received = 0
        for topic, type_name in (topics or {}).items():
            self.subscribe(topic, type_name)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # wall-clock timers: in sim time a node-clock timer would stop with /clock
        self._flush_timer = node.create_timer(
            max(0.02, (writer.max_chunk_interval_s or 0.2) / 2), self._flush, clock=steady)
        if discover_all:
            self._discover()
            self._discovery_timer = node.create_timer(discovery_period_s, self._discover,
                                                      clock=steady)

    # -- subscriptions -----------------------------------------------------------------------
    def _request_qos(self, resolved: str, name: str):
        from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                               ReliabilityPolicy)
        rel, dur = None, None
        try:
            from fes_msgs_py.qos import subscription_qos
            q = subscription_qos(name, bool(self.node.get_parameter("use_sim_time").value))
            rel, dur = q.reliability, q.durability
        except (ImportError, ValueError):
            offers = self.node.get_publishers_info_by_topic(resolved)
            if offers:  # rosbag2's adapt_request_to_offers
                profiles = [o.qos_profile for o in offers]
                rel = (ReliabilityPolicy.RELIABLE
                       if all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
                       else ReliabilityPolicy.BEST_EFFORT)
                dur = (DurabilityPolicy.TRANSIENT_LOCAL
                       if all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL
                              for p in profiles)
                       else DurabilityPolicy.VOLATILE)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.qos_depth,
                          reliability=rel or ReliabilityPolicy.RELIABLE,
                          durability=dur or DurabilityPolicy.VOLATILE)

    def subscribe(self, topic: str, type_name: str) -> None:
        from .reader import message_class
        resolved = self.node.resolve_topic_name(topic)
        if resolved in self.subs:
            return
        cls = message_class(msgdefs.normalize_type(type_name))
        qos = self._request_qos(resolved, topic)
        self.types[resolved] = msgdefs.normalize_type(type_name)
        self.stamped[resolved] = msgdefs.stamp_field(self.types[resolved])
        self.sub_qos[resolved] = qos
        self.counts[resolved] = 0
        self.subs[resolved] = self.node.create_subscription(
            cls, resolved, lambda data, t=resolved: self._on_message(t, data), qos, raw=True)
        self.node.get_logger().debug(f"recording {resolved} [{type_name}]")

    def _discover(self) -> None:
        for name, types in self.node.get_topic_names_and_types():
            if name in self.subs or any(part.startswith("_") for part in name.split("/")):
                continue  # hidden topics are not recorded (like ros2 bag record -a)
            if len(types) != 1:
                self.node.get_logger().warning(f"not recording {name}: several types {types}")
                continue
            try:
                self.subscribe(name, types[0])
            except Exception as exc:  # type not importable here
                self.node.get_logger().warning(f"not recording {name}: {exc}")
                self.subs[name] = None

    # -- data --------------------------------------------------------------------------------
    def _open_channel(self, topic: str) -> None:
        offers = [qos_to_dict(i.qos_profile)
                  for i in self.node.get_publishers_info_by_topic(topic)]
        if not offers:   # publisher already gone: record what we requested
            offers = [qos_to_dict(self.sub_qos[topic])]
        self.writer.add_topic(topic, self.types[topic], offers)

    def _on_message(self, topic: str, data: bytes) -> None:
        log_ns = self.node.get_clock().now().nanoseconds
        if not self.writer.has_topic(topic):
            self._open_channel(topic)
        pub_ns = stamp_ns_from_cdr(data) if self.stamped[topic] else None
        self.writer.write(topic, data, log_ns, log_ns if pub_ns is None else pub_ns)
        self.counts[topic] += 1
        self.received += 1

    def _flush(self) -> None:
        self.writer.flush_if_stale()

    def close(self) -> None:
        for topic in self.subs:
            if self.subs[topic] is not None and not self.writer.has_topic(topic):
                self._open_channel(topic)   # topics without messages are listed too
        self.writer.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fes-record", description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--output", help="bag file (.mcap); default fes_<date>_<time>.mcap")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="topics to record (default: every topic of fes_msgs_py.topics."
                        "GRAPH_TOPICS); types of topics outside the contract are discovered")
    p.add_argument("-a", "--all", action="store_true",
                   help="record every (non-hidden) topic, discovered as it appears")
    p.add_argument("--use-sim-time", action="store_true",
                   help="log_time from /clock (set in lockstep runs)")
    p.add_argument("--metadata", action="append", default=[], metavar="KEY=VALUE",
                   help="run configuration entry (repeatable); stored as metadata 'run_config'")
    p.add_argument("--metadata-file", metavar="JSON",
                   help="JSON object of run configuration; stored in 'run_config' and attached")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, metavar="BYTES",
                   help=f"close a chunk above this size (default {DEFAULT_CHUNK_SIZE})")
    p.add_argument("--chunk-interval", type=float, default=DEFAULT_MAX_CHUNK_INTERVAL_S,
                   metavar="S", help="close a chunk older than this many wall seconds "
                                     f"(default {DEFAULT_MAX_CHUNK_INTERVAL_S})")
    p.add_argument("--compression", choices=["none", "lz4", "zstd"], default="none")
    p.add_argument("--qos-depth", type=int, default=1000,
                   help="subscription queue depth (default 1000)")
    p.add_argument("--max-duration", type=float, default=None, metavar="S",
                   help="stop after this many wall seconds")
    p.add_argument("--node-name", default="fes_recorder")
    p.add_argument("--rt-priority", type=int, default=0, choices=range(100), metavar="N",
                   help="SCHED_FIFO priority 1..99 once subscribed (memory locked, RLIMIT_RTTIME guard; "
                        "0: the default scheduler, the default; docs/REALTIME.md)")
    p.add_argument("--ready-when-matched", nargs="+", action="extend", default=[],
                   metavar="TOPIC=N", help="start handshake: once every TOPIC has N matched "
                   "publishers, print 'fes-record: ready (matched ...)'")
    return p


def parse_ready_args(items: list[str]) -> dict[str, int]:
    """``TOPIC=N`` strings -> {topic: N}; ValueError naming the bad item."""
    out: dict[str, int] = {}
    for it in items:
        topic, sep, n = it.rpartition("=")
        if not sep or not topic:
            raise ValueError(f"--ready-when-matched expects TOPIC=N, got {it!r}")
        try:
            out[topic] = int(n)
        except ValueError:
            raise ValueError(f"--ready-when-matched expects an int N in {it!r}") from None
        if out[topic] < 0:
            raise ValueError(f"--ready-when-matched: N must be >= 0 in {it!r}")
    return out


def _drain(executor, node, rec: Recorder):
    """Take what DDS already holds (until DRAIN_QUIET_S without a message, at most 2 s) with a
    wait-set executor, which asks every reader for data: the events executor is told of data by
    events it queues, and a message acknowledged to its publisher was seen missing at exit on a
    busy machine (2 of 600). Returns the executor now holding the node."""
    from rclpy.executors import SingleThreadedExecutor
    executor.remove_node(node)
    executor.shutdown(timeout_sec=0.5)
    waitset = SingleThreadedExecutor(context=node.context)
    waitset.add_node(node)
    now = time.monotonic()
    t_drain_end, quiet_until = now + 2.0, now + DRAIN_QUIET_S
    while now < t_drain_end:
        before = rec.received
        waitset.spin_once(timeout_sec=max(0.0, quiet_until - now))     # one callback, or the quiet time
        now = time.monotonic()
        if rec.received != before:
            quiet_until = now + DRAIN_QUIET_S
        elif now >= quiet_until:
            break
    return waitset


def main(argv: list[str] | None = None) -> int:
    cli = argv is None
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        run_config = parse_metadata_args(args.metadata, args.metadata_file)
        ready_when = parse_ready_args(args.ready_when_matched)
    except ValueError as exc:
        print(f"fes-record: error: {exc}", file=sys.stderr)
        return 2
    if args.chunk_size <= 0 or args.chunk_interval <= 0 or args.qos_depth <= 0:
        print("fes-record: error: --chunk-size, --chunk-interval and --qos-depth must be > 0",
              file=sys.stderr)
        return 2
    output = args.output or time.strftime("fes_%Y%m%d_%H%M%S.mcap")
    if os.path.isdir(output):
        output = os.path.join(output, time.strftime("fes_%Y%m%d_%H%M%S.mcap"))

    topics: dict[str, str] = {}
    if args.topics:
        known = default_topics()
        unknown = []
        for t in args.topics:
            if t in known:
                topics[t] = known[t]
            elif t.lstrip("/") in known:
                topics[t] = known[t.lstrip("/")]
            elif "/" + t in known:
                topics[t] = known["/" + t]
            else:
                unknown.append(t)
    elif not args.all:
        topics = default_topics()
        unknown = []
    else:
        unknown = []

    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from fes_graph.main import schedule
    from fes_graph.params import ConfigError
    from fes_graph.realtime import unschedule
    from fes_graph.spin import StopSignals, make_executor

    rclpy.init(args=["fes-record", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    # run as a program: SIGINT / SIGTERM ignored after the spin (a late one during interpreter
    # teardown must not kill us: rc -2); called in-process: the old handlers back
    stop = StopSignals(restore=not cli).install()

    node = rclpy.create_node(args.node_name, parameter_overrides=[
        Parameter("use_sim_time", Parameter.Type.BOOL, bool(args.use_sim_time))])
    try:
        writer = BagWriter(output, chunk_size=args.chunk_size,
                           max_chunk_interval_s=args.chunk_interval,
                           compression=args.compression)
    except (OSError, ValueError) as exc:
        print(f"fes-record: error: cannot write {output!r}: {exc}", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        stop.uninstall()
        return 2

    recorder_info = {
        "command_line": json.dumps(["fes-record", *argv, *ros_args]),
        "host": socket.gethostname(), "python": platform.python_version(),
        "rclpy": _version("ros-rclpy"), "rmw": os.environ.get("RMW_IMPLEMENTATION",
                                                                      "rmw_fastrtps_cpp"),
        "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
        "use_sim_time": str(bool(args.use_sim_time)).lower(),
        "start_wall_time_ns": str(time.time_ns()),
        "chunk_size_bytes": str(args.chunk_size), "chunk_interval_s": str(args.chunk_interval),
        "compression": args.compression, "fes_bags_library": writer_library(),
    }
    writer.add_metadata("recorder", recorder_info)
    if run_config:
        writer.add_metadata("run_config", run_config)
    if args.metadata_file:
        with open(args.metadata_file, "rb") as f:
            writer.add_attachment(os.path.basename(args.metadata_file), f.read(),
                                  "application/json")

    rec = Recorder(node, writer, topics, discover_all=args.all, qos_depth=args.qos_depth)
    executor = make_executor()
    executor.add_node(node)

    # topics outside the contract given by name: wait for their type to appear
    pending = list(unknown)
    print(f"fes-record: recording {len(rec.subs)} topics to {output}"
          + (f" (waiting for types of {pending})" if pending else ""), flush=True)
    write_record("fes-record.recording", {"pid": os.getpid(), "output": output, "topics": sorted(rec.subs)})
    ready_when = {node.resolve_topic_name(t): n for t, n in ready_when.items()}
    exit_code = 0
    not_recorded = sorted(t for t in ready_when if t not in rec.subs)
    state = {"ready": False, "timer": None}

    def check() -> None:
        """The start handshake and the topics waited for by name: DDS match counts and the
        graph have no event in the executor, so a steady timer looks at them until both are done."""
        if ready_when and not state["ready"] and all(
                rec.subs[t].get_publisher_count() >= n for t, n in ready_when.items()):
            state["ready"] = True
            matched = {t: rec.subs[t].get_publisher_count() for t in sorted(ready_when)}
            print("fes-record: ready (matched " + ", ".join(f"{t} {n}" for t, n in matched.items()) + ")",
                  flush=True)
            write_record("fes-record.ready", {"matched": matched})
        if pending:
            found = dict(node.get_topic_names_and_types())
            for t in list(pending):
                resolved = node.resolve_topic_name(t)
                if resolved in found and len(found[resolved]) == 1:
                    rec.subscribe(resolved, found[resolved][0])
                    pending.remove(t)
        if (state["ready"] or not ready_when) and not pending and state["timer"] is not None:
            node.destroy_timer(state["timer"])
            state["timer"] = None

    try:
        if not_recorded:
            print(f"fes-record: error: --ready-when-matched: not recorded: {', '.join(not_recorded)}",
                  file=sys.stderr)
            exit_code = 2
        else:
            schedule("fes-record", args.rt_priority)
            state["timer"] = node.create_timer(CHECK_S, check, clock=Clock(clock_type=ClockType.STEADY_TIME))
            check()
            stop.spin(executor, timeout_sec=args.max_duration)
        executor = _drain(executor, node, rec)
    except ConfigError as exc:        # --rt required and not granted, a bad $FES_RT
        print(f"fes-record: error: {exc}", file=sys.stderr)
        exit_code = 2
    finally:
        unschedule()
        run_dir = os.environ.get(RUN_DIR_ENV)
        if run_dir:
            writer.add_metadata("graph.scheduling", {prog: json.dumps(r, sort_keys=True)
                                                     for prog, r in read_scheduling(run_dir).items()})
        rec.close()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
        stop.uninstall()
    total = sum(rec.counts.values())
    for topic, n in sorted(rec.counts.items()):
        print(f"fes-record: {topic}: {n}")
    print(f"fes-record: {total} messages in {output}"
          + (f" (stopped by {stop.name})" if stop.name else ""), flush=True)
    write_record("fes-record.exit", {"exit_code": exit_code, "output": output, "recorded": dict(sorted(rec.counts.items())),
                                     "messages": total, "stopped_by": stop.name})
    return exit_code


if __name__ == "__main__":
    sys.exit(main())
