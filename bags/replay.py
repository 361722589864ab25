"""``fes-replay BAG``: play a bag back like ``ros2 bag play``.

Each message's recorded bytes are published as they are (``Publisher.publish(bytes)`` ->
``publish_raw``), on its topic (after ``--remap``), with the QoS the publishers offered when it
was recorded (reliability and durability of ``offered_qos_profiles``; KEEP_LAST with depth
``max(recorded, 10)``), scheduled by ``log_time``: message k goes out at
``wall_start + (log_time_k - log_time_0) / rate``.

``--clock [HZ]`` publishes ``/clock`` from the bag's timeline (``log_time_0 + rate * elapsed
wall time``) at HZ per wall second (default 100), or, with ``--clock 0``, once before each
message with that message's ``log_time``. A recorded ``/clock`` topic is then not replayed
(two clocks would fight).

``--foxglove [PORT]`` also serves every replayed message live to Foxglove
(``bags.live.FoxgloveSink``, ``ws://127.0.0.1:PORT``, default 8765): a viewer then needs no ROS
subscriber.  Its log time is the recorded ``log_time``.

The player only publishes (no callbacks, so no executor spins): it sleeps until each message's
time on an event that SIGINT/SIGTERM set at once (``fes_graph.spin.StopSignals``), not in
polling steps.

``--wait-for-sigusr1`` holds the first message until the process gets SIGUSR1 (after
``--wait-for-subscribers``): discovery is per pair, and a reader may match the player's writer
after the writer matched it, dropping what came before; a script that sees its own readers
matched (``Subscription.get_publisher_count()``, or ``fes-record --ready-when-matched``) then
starts the playback, with no guessed delay.

Exit codes: 0 done (also after SIGINT/SIGTERM), 2 bad bag or arguments.
"""
from __future__ import annotations

import argparse
import signal
import threading
import sys
import time

from fes_graph.cli import split_ros_args
from fes_sim.argtypes import FOXGLOVE_PORT, port_number

from .live import FoxgloveSink
from .reader import BagError, BagReader, message_class, open_bag

CLOCK_TOPIC = "/clock"
#: How long the player waits at the end for reliable subscribers to acknowledge [s].
ACK_TIMEOUT_S = 10.0
#: How often --wait-for-subscribers looks at the publishers' matched counts, and --wait-for-sigusr1 for the signal [s].
MATCH_CHECK_S = 0.02


def parse_remaps(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items:
        if ":=" not in it:
            raise ValueError(f"--remap expects FROM:=TO, got {it!r}")
        a, b = it.split(":=", 1)
        if not a or not b:
            raise ValueError(f"--remap expects FROM:=TO with both names, got {it!r}")
        out[_abs(a)] = _abs(b)
    return out


def _abs(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def qos_from_profiles(profiles: list[dict]):
    """Publisher QoS for replay from recorded offered profiles (rosbag2's adaptation)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    rel_map = {"reliable": ReliabilityPolicy.RELIABLE,
               "best_effort": ReliabilityPolicy.BEST_EFFORT}
    dur_map = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}

    rel_int = {1: "reliable", 2: "best_effort"}          # metadata version <= 8: rmw enums
    dur_int = {1: "transient_local", 2: "volatile"}

    def norm(v, table, ints):
        if isinstance(v, int) and not isinstance(v, bool):
            v = ints.get(v, "")
        return table.get(str(v).lower())

    rels = {norm(p.get("reliability"), rel_map, rel_int) for p in profiles}
    durs = {norm(p.get("durability"), dur_map, dur_int) for p in profiles}
    rel = rels.pop() if len(rels) == 1 else None
    dur = durs.pop() if len(durs) == 1 else None
    depth = max([10] + [int(p.get("depth") or 0) for p in profiles])
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=rel or ReliabilityPolicy.RELIABLE,
                      durability=dur or DurabilityPolicy.VOLATILE)


class Player:
    def __init__(self, node, reader: BagReader, *, rate: float = 1.0,
                 topics: list[str] | None = None, remap: dict[str, str] | None = None,
                 clock_hz: float | None = None, progress: bool = True, log=sys.stderr, sink=None,
                 stop_event: threading.Event | None = None):
        """stop_event: set to stop (``fes_graph.spin.StopSignals.event``); every wait of the
        player wakes at once when it is set."""
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        if clock_hz is not None and clock_hz < 0:
            raise ValueError(f"clock rate must be >= 0 Hz, got {clock_hz}")
        self.node, self.reader, self.rate = node, reader, rate
        self.clock_hz = clock_hz
        self.progress, self.log = progress, log
        self.stopped = stop_event if stop_event is not None else threading.Event()
        remap = remap or {}
        info = reader.topics
        if topics:
            wanted = {_abs(t) for t in topics}
            missing = wanted - set(info)
            if missing:
                raise BagError(f"topics not in the bag: {sorted(missing)} "
                               f"(bag has {sorted(info)})")
        else:
            wanted = set(info)
        if clock_hz is not None and CLOCK_TOPIC in wanted:
            wanted.discard(CLOCK_TOPIC)
            print("fes-replay: --clock given: the recorded /clock is not replayed",
                  file=self.log)
        self.pubs = {}
        self.counts = {}
        self.sink = sink            # also write every message there (bags.live.FoxgloveSink)
        self.remap = remap
        for t in sorted(wanted):
            try:
                cls = message_class(info[t].type)
            except BagError as exc:
                print(f"fes-replay: skipping {t}: {exc}", file=self.log)
                continue
            self.pubs[t] = node.create_publisher(cls, remap.get(t, t),
                                                 qos_from_profiles(info[t].qos_profiles()))
            self.counts[t] = 0
            if sink is not None:
                sink.add_topic(remap.get(t, t), info[t].type)
        self.clock_pub = None
        if clock_hz is not None:
            from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock
            self._Clock = Clock
            self.clock_pub = node.create_publisher(
                Clock, remap.get(CLOCK_TOPIC, CLOCK_TOPIC),
                QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE))
        self.clock_count = 0

    @property
    def stop(self) -> bool:
        return self.stopped.is_set()

    def _all_publishers(self) -> list:
        return list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else [])

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until every publisher has a subscriber (True) or timeout (False)."""
        pubs = self._all_publishers()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.stop:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            self.stopped.wait(MATCH_CHECK_S)     # match counts have no event here
        return all(p.get_subscription_count() > 0 for p in pubs)

    def wait_for_acks(self, timeout_s: float) -> bool:
        """Wait until every reliable subscriber acknowledged every message published (True), or
        timeout (False): tearing down earlier would drop the last samples on a loaded machine."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout_s
        pubs = self._all_publishers()
        return all(p.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.0)))
                   for p in pubs)

    def _publish_clock(self, t_ns: int) -> None:
        msg = self._Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(max(0, int(t_ns)), 1_000_000_000)
        self.clock_pub.publish(msg)
        self.clock_count += 1

    def _sleep_until(self, target: float, wall0: float, bag0: int, next_clock: list) -> bool:
        """Sleep to ``target`` (monotonic s), publishing /clock ticks on the way."""
        periodic = self.clock_pub is not None and self.clock_hz
        while not self.stop:
            now = time.monotonic()
            if periodic and next_clock[0] <= min(now, target):
                self._publish_clock(bag0 + (next_clock[0] - wall0) * self.rate * 1e9)
                next_clock[0] += 1.0 / self.clock_hz
                continue
            if now >= target:
                return True
            wake = min(target, next_clock[0]) if periodic else target
            self.stopped.wait(max(wake - now, 0.0))
        return False

    def play_once(self) -> int:
        """One pass through the bag; returns the number of messages published."""
        bag0 = self.reader.start_ns or 0
        bag_end = self.reader.end_ns or bag0
        total_s = (bag_end - bag0) / 1e9 / self.rate
        wall0 = time.monotonic()
        next_clock = [wall0]
        published = 0
        last_report = wall0
        for m in self.reader.messages(self.pubs.keys()):
            target = wall0 + (m.log_time_ns - bag0) / 1e9 / self.rate
            if not self._sleep_until(target, wall0, bag0, next_clock):
                break
            if self.clock_pub is not None and not self.clock_hz:
                self._publish_clock(m.log_time_ns)
            self.pubs[m.topic].publish(m.data)
            if self.sink is not None:
                self.sink.write(self.remap.get(m.topic, m.topic), m.data, m.log_time_ns)
            self.counts[m.topic] += 1
            published += 1
            now = time.monotonic()
            if self.progress and total_s > 5.0 and now - last_report >= 2.0:
                last_report = now
                el = (m.log_time_ns - bag0) / 1e9
                print(f"fes-replay: {el:.1f}/{(bag_end - bag0) / 1e9:.1f} s of bag "
                      f"({100 * el / max(1e-9, (bag_end - bag0) / 1e9):.0f}%), "
                      f"{published} messages", file=self.log, flush=True)
        if self.clock_pub is not None and not self.stop:
            self._publish_clock(bag_end)   # the timeline ends where the bag ends
        return published


def main(argv: list[str] | None = None) -> int:
    cli = argv is None
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="fes-replay", description=__doc__.split("\n\n")[0])
    p.add_argument("bag")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor")
    p.add_argument("--clock", type=float, nargs="?", const=100.0, default=None, metavar="HZ",
                   help="publish /clock from the bag timeline at HZ (default 100; 0 = at "
                        "each message)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", action="extend")
    p.add_argument("-l", "--loop", action="store_true", help="play again and again")
    p.add_argument("-d", "--start-delay", type=float, default=0.0, metavar="S",
                   help="wall seconds between creating publishers and the first message")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                   help="first wait up to S seconds until every topic has a subscriber")
    p.add_argument("--wait-for-sigusr1", action="store_true",
                   help="then hold the first message until SIGUSR1 (a script's own readers matched)")
    p.add_argument("--strict", action="store_true", help="refuse truncated bags")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.add_argument("--foxglove", type=port_number, nargs="?", const=FOXGLOVE_PORT, default=None, metavar="PORT",
                   help=f"also serve the messages to Foxglove on ws://127.0.0.1:PORT (default {FOXGLOVE_PORT})")
    args = p.parse_args(argv)
    try:
        remap = parse_remaps(args.remap)
        if not args.rate > 0:
            raise ValueError(f"--rate must be > 0, got {args.rate}")
        if args.start_delay < 0 or args.wait_for_subscribers < 0:
            raise ValueError("--start-delay and --wait-for-subscribers must be >= 0")
        reader = open_bag(args.bag, strict=args.strict)
        sink = None if args.foxglove is None else FoxgloveSink(port=args.foxglove)
    except (BagError, ValueError, RuntimeError) as exc:
        print(f"fes-replay: error: {exc}", file=sys.stderr)
        return 2
    if sink is not None:
        print(f"fes-replay: serving Foxglove on ws://{sink.host}:{sink.port}", flush=True)
    if not reader.complete:
        print(f"fes-replay: warning: {reader.path} is incomplete ({reader.problem}); "
              f"replaying the {reader.message_count} readable messages", file=sys.stderr)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fes_graph.spin import StopSignals
    rclpy.init(args=["fes-replay", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    # run as a program: SIGINT / SIGTERM ignored once done (a late one during interpreter
    # teardown must not kill us: rc -2); called in-process: the old handlers back
    stop = StopSignals(restore=not cli).install()
    go = threading.Event()
    if args.wait_for_sigusr1:       # before the publishers exist: a SIGUSR1 can only come after this
        signal.signal(signal.SIGUSR1, lambda *_: go.set())
    node = rclpy.create_node("fes_player")
    try:
        try:
            player = Player(node, reader, rate=args.rate, topics=args.topics, remap=remap,
                            clock_hz=args.clock, progress=not args.quiet, sink=sink,
                            stop_event=stop.event)
        except (BagError, ValueError) as exc:
            print(f"fes-replay: error: {exc}", file=sys.stderr)
            return 2

        if args.wait_for_subscribers:
            if not player.wait_for_subscribers(args.wait_for_subscribers):
                print("fes-replay: warning: not every topic has a subscriber; playing anyway",
                      file=sys.stderr)
        if args.start_delay:
            stop.wait(args.start_delay)
        while args.wait_for_sigusr1 and not (go.is_set() or stop.event.is_set()):
            stop.event.wait(MATCH_CHECK_S)
        print(f"fes-replay: playing {reader.message_count} messages, "
              f"{reader.duration_ns / 1e9:.3f} s of bag at rate {args.rate}", flush=True)
        t0 = time.monotonic()
        total = 0
        passes = 0
        while not player.stop:
            total += player.play_once()
            passes += 1
            if not args.loop:
                break
        wall = time.monotonic() - t0
        for t, n in sorted(player.counts.items()):
            print(f"fes-replay: {t}: {n}")
        print(f"fes-replay: published {total} messages in {passes} pass(es), {wall:.3f} s wall"
              + (f", {player.clock_count} /clock" if player.clock_pub else ""), flush=True)
        if not player.stop and not player.wait_for_acks(ACK_TIMEOUT_S):
            print(f"fes-replay: warning: not every message was acknowledged by its reliable subscribers "
                  f"within {ACK_TIMEOUT_S:g} s", file=sys.stderr)
        return 0
    finally:
        if sink is not None:
            sink.close()
        node.destroy_node()
        rclpy.try_shutdown()
        stop.uninstall()


if __name__ == "__main__":
    sys.exit(main())
