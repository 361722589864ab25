"""Node kit for trusting inputs: signed inputs, or known publishers; ``/clock`` from one node.

Parameter ``input_trust`` (``docs/SAFETY.md``, "Signed inputs and publisher trust"):

* ``signed`` (default; the emulated graph): every input message must carry a valid tag of the
  run's key (``fes_msgs_py.signed``: the MAC, a strictly increasing seq per topic, the age of
  its ``sent`` on this node's clock within ``max_input_age_s`` / ``max_input_future_s``).  Any
  other message is refused (reason ``unauthenticated``), counted and never adopted: the run goes
  on exactly as without it.
* ``publishers`` (third-party sensor drivers that cannot sign; the bag-replay recipe): every
  publisher of an input topic (``get_publishers_info_by_topic``: looked at every
  ``WATCH_PERIOD_S``, and before a message is adopted whenever the number of publishers differs
  from the last look that found them all expected) must be a node named in ``input_publishers``.  A publisher
  with another name is an **intrusion**; one the graph cannot name yet (``_NODE_NAME_UNKNOWN_``,
  discovery in progress) makes its topic's messages refused (``untrusted_publisher``) and is an
  intrusion once unnamed for ``IDENTIFY_GRACE_S``.

In both modes, with ``use_sim_time``, ``/clock`` (which cannot be signed) must have exactly one
publisher, the node ``clock_publisher``: a second one, or another node, is an intrusion.

An intrusion is latched: from then on every input is refused, the node's ``/diagnostics`` is
ERROR with the values ``intrusion`` (one line), ``intrusion_topic`` and ``intrusion_node``
(``fes-launch`` names them and exits 1), and the node stops publishing what it derives from its
inputs (the controller: no more commands, so the driver's watchdog ramps stimulation down).

What this cannot stop: a stranger that takes an expected node's name passes the publisher check
(the signature does not care about names); SROS2 would replace both (``docs/SAFETY.md``).
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, Callable, Iterable, Sequence

from fes_graph.params import ConfigError, Param, params_from_dataclass
from fes_msgs_py import auth, signed
from fes_msgs_py.convert import decoded
from fes_msgs_py.plausible import Plausibility
from fes_msgs_py.validate import InputError

TRUST_MODES = ("signed", "publishers")
CLOCK = "/clock"
#: The graph's name of a publisher whose participant has not told its node name yet.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
#: A publisher still unnamed after this long [s, steady] is an intrusion.
IDENTIFY_GRACE_S = 2.0
#: The publishers of the input topics and /clock are looked at this often [s, steady clock].
WATCH_PERIOD_S = 0.1

TRUST_PARAMS: tuple[Param, ...] = (
    Param("input_trust", "signed", "signed: every input must carry a valid tag of the run's key (others are "
          "refused, counted); publishers: for sensor drivers that cannot sign, every publisher of an input topic "
          "must be a node in input_publishers (another is an intrusion: ERROR, no more output)", choices=TRUST_MODES),
    Param("input_publishers", "", "input_trust publishers: the node names that may publish this node's inputs, "
          "comma-separated (required then)"),
    Param("clock_publisher", "plant", "use_sim_time: the one node that may publish /clock (a second publisher, or "
          "another node, is an intrusion)"),
    Param("max_input_age_s", 0.25, "input_trust signed: refuse an input signed longer ago than this [s, node "
          "clock: sim time in lockstep, wall time in realtime]", 0.001, 10.0),
    Param("max_input_future_s", 0.5, "input_trust signed: refuse an input signed further ahead of the node clock "
          "than this [s]", 0.001, 10.0),
)
#: The physical bounds (``fes_msgs_py.plausible``) of handle_wrench and of joint_states.
LOAD_BOUND_PARAMS: tuple[Param, ...] = tuple(p for p in params_from_dataclass(Plausibility)
                                             if p.name.startswith("handle_"))
RATE_BOUND_PARAMS: tuple[Param, ...] = tuple(p for p in params_from_dataclass(Plausibility)
                                             if p.name.startswith("rate_"))


def plausibility(params: dict) -> Plausibility:
    """The node's bounds: its declared bound parameters, the defaults for the others."""
    names = {p.name for p in LOAD_BOUND_PARAMS + RATE_BOUND_PARAMS}
    try:
        return Plausibility(**{k: v for k, v in params.items() if k in names})
    except ValueError as exc:
        raise ConfigError(" ".join(str(exc).split())) from None


@dataclass(frozen=True)
class Endpoint:
    """One publisher of a topic as the ROS graph lists it."""

    node: str            # node name (UNKNOWN_NODE while discovery has not named it)
    namespace: str
    gid: tuple[int, ...]


def endpoints(node, topic: str) -> list[Endpoint]:
    """The publishers of topic (a resolved name) in node's view of the graph."""
    return [Endpoint(i.node_name, i.node_namespace, tuple(i.endpoint_gid))
            for i in node.get_publishers_info_by_topic(topic)]


class PublisherWatch:
    """Who publishes one topic, judged against the expected node names (no ROS: given the
    endpoints).  ``single``: at most one publisher (``/clock``).  A publisher the graph has not
    named yet is waited for (its topic not identified: inputs refused) for ``grace_s``, so the
    intrusion names the stranger's node."""

    def __init__(self, topic: str, expected: Iterable[str], single: bool = False,
                 grace_s: float = IDENTIFY_GRACE_S) -> None:
        self.topic = topic
        self.expected = frozenset(expected)
        self.single = single
        self.grace_ns = round(grace_s * 1e9)
        self._unnamed_since: dict[tuple[int, ...], int] = {}

    def judge(self, pubs: Sequence[Endpoint], steady_ns: int) -> tuple[tuple[str, str] | None, bool]:
        """((intrusion text, stranger's node), or None; every publisher identified as expected)."""
        unnamed = {p.gid for p in pubs if p.node == UNKNOWN_NODE}
        self._unnamed_since = {g: self._unnamed_since.get(g, steady_ns) for g in unnamed}
        want = ", ".join(sorted(self.expected))
        for p in pubs:
            if p.node != UNKNOWN_NODE and p.node not in self.expected:
                name = f"{p.namespace.rstrip('/')}/{p.node}"
                return (f"{self.topic}: published by node {name!r}, not an expected publisher ({want})", name), False
        named = [p for p in pubs if p.node != UNKNOWN_NODE]
        if self.single and len(named) > 1:        # even under the expected name: one may publish it
            names = ", ".join(sorted(f"{p.namespace.rstrip('/')}/{p.node}" for p in named))
            return (f"{self.topic}: {len(named)} publishers ({names}); only {want} may publish it", names), False
        for g, since in self._unnamed_since.items():
            if steady_ns - since > self.grace_ns:
                return (f"{self.topic}: a publisher the graph cannot name ({UNKNOWN_NODE}) for "
                        f"{(steady_ns - since) / 1e9:.1f} s", UNKNOWN_NODE), False
        return None, not unnamed


class InputTrust:
    """One node's input trust (see the module docstring): ``refusal(topic, msg)`` before a
    decoded input is handed to the core, ``intrusion`` once latched, ``status()`` for /diagnostics.

    node: the rclpy node (graph queries, timer); topics: its input topics (resolved names are
    looked up through ``node.resolve_topic_name``); key: the run's key (signed trust);
    now_ns: the clock the tags' age is judged on (the node clock; the plant: its signing clock).
    """

    def __init__(self, node, params: dict, topics: Sequence[str], key: bytes, sim_time: bool,
                 now_ns: Callable[[], int]) -> None:
        self.node = node
        self.mode = str(params["input_trust"])
        if self.mode not in TRUST_MODES:
            raise ConfigError(f"input_trust must be one of {', '.join(TRUST_MODES)}, got {self.mode!r}")
        expected = [n.strip() for n in str(params["input_publishers"]).split(",") if n.strip()]
        if self.mode == "publishers" and not expected:
            raise ConfigError("input_trust publishers needs input_publishers (the node names that may publish "
                              f"{', '.join(topics)})")
        self._now_ns = now_ns
        self.verifiers = {t: auth.Verifier(key, t, float(params["max_input_age_s"]),
                                           float(params["max_input_future_s"])) for t in topics}
        resolved = {t: node.resolve_topic_name(t) for t in topics}
        self.watches: dict[str, tuple[str, PublisherWatch]] = {}
        if self.mode == "publishers":
            self.watches = {t: (r, PublisherWatch(r, expected)) for t, r in resolved.items()}
        if sim_time:
            self.watches[CLOCK] = (CLOCK, PublisherWatch(CLOCK, [str(params["clock_publisher"])], single=True))
        self.intrusion: str | None = None
        self.intrusion_topic = ""
        self.intrusion_node = ""
        self.refused = 0
        self._clean: dict[str, int] = {}       # topic -> its number of publishers, all expected, at the last look
        self._timer = node.create_timer(WATCH_PERIOD_S, self.look, clock=_steady_clock()) if self.watches else None

    def look(self, only: str | None = None) -> bool:
        """Look at the publishers (of every watched topic: the timer; or of `only` and /clock:
        before a message of `only` is adopted, the full list only when the number of publishers
        differs from the last look that found them all expected); latch the first intrusion.
        True when every publisher looked at is identified as expected."""
        if self.intrusion is not None:
            return False
        ok = True
        steady = time.monotonic_ns()
        for topic, (resolved, watch) in self.watches.items():
            if only is not None:
                if topic not in (only, CLOCK):
                    continue
                if self.node.count_publishers(resolved) == self._clean.get(topic):
                    continue                 # as at the last clean look (36 us here instead of 240 us)
            pubs = endpoints(self.node, resolved)
            found, identified = watch.judge(pubs, steady)
            if found is not None:
                self._latch(topic, *found)
                return False
            if identified:
                self._clean[topic] = len(pubs)
            else:
                self._clean.pop(topic, None)
            ok = ok and identified
        return ok

    def _latch(self, topic: str, text: str, stranger: str) -> None:
        self.intrusion, self.intrusion_topic, self.intrusion_node = text, topic, stranger
        self.node.get_logger().error(f"intrusion: {text}: no more output from this node")

    def refusal(self, topic: str, msg: Any) -> InputError | None:
        """Why msg on topic must not be adopted (an InputError for the core's guard), or None."""
        err = None
        if not self.look(topic):
            err = InputError(f"intrusion: {self.intrusion}" if self.intrusion is not None else
                             f"a publisher of {topic} is not identified yet", "untrusted_publisher")
        elif self.mode == "signed":
            why = signed.problem(self.verifiers[topic], msg, self._now_ns())
            if why is not None:
                err = InputError(why, "unauthenticated")
        if err is not None:
            self.refused += 1
        return err

    def checked(self, topic: str, decode: Callable[[Any], Any], msg: Any) -> Any:
        """``fes_msgs_py.convert.decoded(decode, msg)``, then the trust: the decoded value, or the
        InputError of the decoder or of :meth:`refusal`."""
        item = decoded(decode, msg)
        if isinstance(item, InputError):
            return item
        return self.refusal(topic, msg) or item

    def with_status(self, status: tuple[int, str, dict[str, object]]) -> tuple[int, str, dict[str, object]]:
        """A node's (level, message, values) with the trust's: the worse level, the trust's message
        first, every value."""
        level, message, values = self.status()
        return (max(level, status[0]), "; ".join(m for m in (message, status[1]) if m), {**values, **status[2]})

    def status(self) -> tuple[int, str, dict[str, object]]:
        """(level: 2 after an intrusion, else 0; message; /diagnostics values)."""
        values: dict[str, object] = {"input_trust": self.mode, "inputs_refused": self.refused,
                                     # every watched topic has publishers, all named and expected at the last
                                     # look: a replay started before loses its first messages (untrusted_publisher)
                                     "inputs_identified": str(all(self._clean.get(t, 0) > 0
                                                                  for t in self.watches)).lower(),
                                     "intrusion": self.intrusion or "-", "intrusion_topic": self.intrusion_topic or "-",
                                     "intrusion_node": self.intrusion_node or "-"}
        for topic, v in self.verifiers.items():
            if self.mode == "signed":
                values.update(v.counts.as_values(f"{topic}_auth_"))
        if self.intrusion is not None:
            return 2, f"intrusion: {self.intrusion}", values
        return 0, "", values


class ClockGuard:
    """``/clock`` from one node, for a node on sim time that has no input trust of its own (the
    stimulator driver: its watchdog and the age of the commands it takes are judged on sim time,
    so a second ``/clock`` publisher could trip it, or keep a stale command fresh).
    :meth:`trusted` before a command is taken: False while a publisher of ``/clock`` is not
    identified, and for good once a second one, or another node, is seen (latched, as
    :class:`InputTrust`'s intrusion, then ``on_intrusion()`` is called once); looked at every
    ``WATCH_PERIOD_S`` too."""

    def __init__(self, node, clock_publisher: str, on_intrusion: Callable[[], None] = lambda: None) -> None:
        self.node = node
        self._on_intrusion = on_intrusion
        self.watch = PublisherWatch(CLOCK, [clock_publisher], single=True)
        self.intrusion: str | None = None
        self.intrusion_node = ""
        self.refused = 0
        self._clean: int | None = None       # the number of /clock publishers, all expected, at the last look
        self._timer = node.create_timer(WATCH_PERIOD_S, self.look, clock=_steady_clock())

    def look(self) -> bool:
        """Look at the publishers of /clock (the full list only when their number changed since
        the last clean look); latch an intrusion.  True when every one is identified as expected."""
        if self.intrusion is not None:
            return False
        if self._clean is not None and self.node.count_publishers(CLOCK) == self._clean:
            return True
        pubs = endpoints(self.node, CLOCK)
        found, identified = self.watch.judge(pubs, time.monotonic_ns())
        if found is not None:
            self.intrusion, self.intrusion_node = found
            self.node.get_logger().error(f"intrusion: {self.intrusion}: no command taken any more")
            self._on_intrusion()
            return False
        self._clean = len(pubs) if identified else None
        return identified

    def trusted(self) -> bool:
        """Whether a command may be taken now (False: counted in ``clock_refused``)."""
        ok = self.look()
        self.refused += not ok
        return ok

    def values(self) -> dict[str, str]:
        """/diagnostics values (fes-launch names an intrusion from them)."""
        return {"clock_refused": str(self.refused), "intrusion": self.intrusion or "-",
                "intrusion_topic": CLOCK if self.intrusion else "-", "intrusion_node": self.intrusion_node or "-"}


def _steady_clock():
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)
