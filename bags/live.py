"""``fes-foxglove``: the graph's topics live in Foxglove, through the ``foxglove-sdk`` WebSocket server.

The server speaks the Foxglove WebSocket protocol (foxglove-sdk 0.30 accepts the subprotocol
``foxglove.sdk.v1``; JSON ``serverInfo`` / ``advertise``, binary message data): a client (the
Foxglove app, ``ws://HOST:PORT``) gets one channel per topic, schema encoding ``ros2msg`` with the full ``.msg`` text of the type
(``bags.msgdefs.full_text``, as in the bags) and message encoding ``cdr``.  The bytes are the
ones DDS delivered, forwarded as they are: the bridge is the recorder's node
(:class:`bags.recorder.Recorder`: ``raw=True`` subscriptions to every topic of
``fes_msgs_py.topics.GRAPH_TOPICS`` with the contract's QoS) writing into a
:class:`FoxgloveSink` instead of a bag.  A channel is advertised when its topic's first message
arrives; log time = receive time [ns, wall clock].  ``fes-replay --foxglove`` feeds the same sink
from a bag.  Layout for the app: ``docs/foxglove/fes_layout.json``.  foxglove-sdk 0.30 may
advertise a channel a moment before it accepts subscriptions to it (``status`` "Unknown channel
ID: N"): a client that subscribes at once may have to ask again (the tests' client does).

``fes-launch --foxglove [PORT]`` starts this bridge beside the nodes.  Alone::

    fes-foxglove [--host 127.0.0.1] [--port 8765] [--ros-args ...]

Exit codes: 0 stopped by SIGINT / SIGTERM; 2 bad arguments or the server cannot listen (port in use).
"""
from __future__ import annotations

import argparse
import signal
import sys

from fes_graph.cli import split_ros_args
from fes_sim.argtypes import FOXGLOVE_HOST, FOXGLOVE_PORT, port_number

from . import msgdefs

DEFAULT_HOST = FOXGLOVE_HOST
PROG = "fes-foxglove"


class FoxgloveSink:
    """A foxglove-sdk WebSocket server with one ``ros2msg`` / ``cdr`` channel per topic.

    Offers the part of :class:`bags.writer.BagWriter`'s interface the recorder uses
    (``add_topic``, ``has_topic``, ``write``, ``flush_if_stale``, ``close``).  Its own
    ``foxglove.Context``, so several sinks can live in one process.  Raises RuntimeError when
    the server cannot listen on host:port.
    """

    max_chunk_interval_s = None        # the recorder's flush timer: nothing to flush here

    def __init__(self, host: str = DEFAULT_HOST, port: int = FOXGLOVE_PORT, name: str = "fes"):
        import foxglove
        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self._context)
        except Exception as exc:       # the SDK raises its own error types (e.g. address in use)
            raise RuntimeError(f"cannot serve on {host}:{port}: {exc}") from None
        self.host = host
        self._channels: dict[str, object] = {}

    @property
    def port(self) -> int:
        """The port the server listens on (the one chosen when 0 was asked)."""
        return int(self.server.port)

    def add_topic(self, topic: str, type_name: str, qos_profiles=()) -> None:
        """Advertise a channel for topic (type ``pkg/msg/Type``); the QoS profiles are not used."""
        if topic in self._channels:
            return
        full = msgdefs.normalize_type(type_name)
        schema = self._foxglove.Schema(name=full, encoding="ros2msg",
                                       data=msgdefs.full_text(full).encode("utf-8"))
        self._channels[topic] = self._foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                       context=self._context)

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Send the CDR bytes of one message to every client subscribed to the topic's channel."""
        self._channels[topic].log(bytes(data), log_time=int(log_time_ns))   # type: ignore[attr-defined]

    def flush_if_stale(self) -> bool:
        return False

    def close(self) -> None:
        """Stop the server (idempotent)."""
        self.server.stop()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0].replace("``", ""))
    p.add_argument("--host", default=DEFAULT_HOST,
                   help=f"address to listen on (default {DEFAULT_HOST}; 0.0.0.0 for other machines)")
    p.add_argument("--port", type=port_number, default=FOXGLOVE_PORT,
                   help=f"WebSocket port (default {FOXGLOVE_PORT}; 0 = any free port, printed)")
    return p


def main(argv: list[str] | None = None) -> int:
    cli = argv is None
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        sink = FoxgloveSink(args.host, args.port)
    except RuntimeError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from .recorder import Recorder, default_topics

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signal.Signals(signum).name

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    rclpy.init(args=[PROG, *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("fes_foxglove")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        bridge = Recorder(node, sink, default_topics(), qos_depth=10)   # type: ignore[arg-type]
        print(f"{PROG}: serving {len(bridge.subs)} topics on ws://{sink.host}:{sink.port}", flush=True)
        while stop["signal"] is None:
            executor.spin_once(timeout_sec=0.05)
    finally:
        sink.close()
        executor.shutdown(timeout_sec=0.5)
        node.destroy_node()
        rclpy.try_shutdown()
        if cli:   # done: a late signal during interpreter teardown must not kill us
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    print(f"{PROG}: forwarded {bridge.received} messages (stopped by {stop['signal']})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
