"""Publish counts per topic: what a node handed to the middleware.

Every graph node holds one :class:`PublishCounts` (``node.publish_counts``) and wraps its
publishers with :meth:`PublishCounts.counted`; at exit the node kit writes
:meth:`PublishCounts.record` into the node's exit record in the run directory
(``fes_graph.run_records``):

* ``published``: every message handed to the middleware, per resolved topic;
* ``early``: of these, the ones published before the publisher had, for the first time,
  matched every subscriber its graph view knew, among them the recorder when
  ``$FES_RECORDER_NODE`` names one (``fes-launch --record`` sets it), else at least one
  subscriber.  A node's first messages (its first ``/diagnostics``, the stimulator's zero at
  activation and watchdog zeros before the first command) go out while discovery is still
  running, so no recorder could have them.

``fes_launch.recording`` compares these with the recorder's counts: a recorder that loses
nothing has between ``published - early`` and ``published`` messages of every topic (an early
message may still have reached it: the writer's graph view can lag its matching).
"""
from __future__ import annotations

import os
import time

from rclpy.duration import Duration

#: Environment variable naming the recorder's node (set by ``fes-launch --record``).
RECORDER_ENV = "FES_RECORDER_NODE"
#: rclpy's node name of a subscription whose node the graph does not know yet (discovery of
#: the participant's node list lags the endpoint's).
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


class CountingPublisher:
    """A publisher that counts the messages it hands to the middleware, per resolved topic.

    ``counts`` / ``early`` are its :class:`PublishCounts`' dicts (topic -> messages), ``recorder``
    its ``$FES_RECORDER_NODE`` (or None). A message is *early* while the publisher has not yet once
    had every subscriber known in the graph matched (``get_subscription_count() >=
    count_subscribers() >= 1``, and the recorder among them if set); after that first moment
    nothing is early any more. A lifecycle publisher counts
    only while activated (an inactive one drops the message). Everything else is delegated to
    the wrapped publisher.
    """

    def __init__(self, pub, node, counts: dict[str, int], early: dict[str, int], recorder: str | None) -> None:
        self._pub = pub
        self._node = node
        self._counts = counts
        self._early = early
        self._topic = pub.topic_name
        self._connected = False
        self._recorder = recorder
        counts.setdefault(self._topic, 0)
        early.setdefault(self._topic, 0)

    def publish(self, msg) -> None:
        if not self._connected:
            self._connected = self._all_matched()
        self._pub.publish(msg)
        if getattr(self._pub, "is_activated", True):
            self._counts[self._topic] += 1
            if not self._connected:
                self._early[self._topic] += 1

    def wanted(self) -> bool:
        """True while a subscriber is matched: a message of a topic nobody reads need not be
        built (about 0.2 ms of CPU per message and tick on the 2-core VM, build, conversion and
        write), and a VOLATILE subscriber that matches later would not get it anyway."""
        return self._pub.get_subscription_count() > 0

    def _all_matched(self) -> bool:
        if self._pub.get_subscription_count() == 0:     # no graph query: nothing matched yet
            return False
        if self._recorder is None:
            known = self._node.count_subscribers(self._topic)
        else:
            names = [i.node_name for i in self._node.get_subscriptions_info_by_topic(self._topic)]
            if self._recorder not in names:
                return False
            known = len(names)
        return known >= 1 and self._pub.get_subscription_count() >= known

    def __getattr__(self, name):
        return getattr(self._pub, name)


#: /diagnostics value key prefix of :func:`subscriber_report`.
SUBSCRIBERS_KEY = "subscribers "


def parse_subscriber_report(values: dict[str, str]) -> dict[str, tuple[int, list[str]]]:
    """Inverse of :func:`subscriber_report`: topic -> (matched, known subscriber node names)."""
    out = {}
    for k, v in values.items():
        if not k.startswith(SUBSCRIBERS_KEY) or " matched of " not in v:
            continue
        head, _, names = v.partition(": ")
        try:
            matched = int(head.split(" ", 1)[0])
        except ValueError:
            continue
        out[k[len(SUBSCRIBERS_KEY):]] = (matched, [n for n in names.split(",") if n])
    return out


class PublishCounts:
    """The counts of one node's publishers (see the module doc)."""

    def __init__(self) -> None:
        self.published: dict[str, int] = {}
        self.early: dict[str, int] = {}
        self.publishers: list[CountingPublisher] = []
        self._settled: dict[str, tuple[int, str]] = {}    # topic -> (matched, report) once all matched
        self._recorder = os.environ.get(RECORDER_ENV) or None

    def counted(self, node, pub) -> CountingPublisher:
        """Wrap ``pub`` (created on ``node``) so it counts here."""
        wrapped = CountingPublisher(pub, node, self.published, self.early, self._recorder)
        self.publishers.append(wrapped)
        return wrapped

    def subscriber_report(self, node) -> dict[str, str]:
        """Per counted publisher, ``"subscribers <topic>": "<matched> matched of <known>: a,b"``
        (matched: the writer's matched count; known: the subscriptions in the node's graph
        view, by node name).  In every node's /diagnostics, so ``fes-launch --record`` can see
        from the publishers' side that each of them has matched the recorder.

        The graph query (the costly part) is skipped while a publisher stays settled: its last
        report had every known subscriber matched, each by its node name (none still
        ``UNKNOWN_NODE``, and the ``$FES_RECORDER_NODE`` recorder among them when set), and its
        matched count has not changed since."""
        out: dict[str, str] = {}
        for pub in self.publishers:
            try:
                out[SUBSCRIBERS_KEY + pub.topic_name] = self._report(node, pub)
            except Exception:     # publisher destroyed (lifecycle cleanup) or context shut down
                continue
        return out

    def _report(self, node, pub: CountingPublisher) -> str:
        topic, matched = pub.topic_name, pub.get_subscription_count()
        settled = self._settled.get(topic)
        if settled is not None and settled[0] == matched:
            return settled[1]
        names = sorted(i.node_name for i in node.get_subscriptions_info_by_topic(topic))
        report = f"{matched} matched of {len(names)}: {','.join(names)}"
        named = UNKNOWN_NODE not in names and (self._recorder is None or self._recorder in names)
        if matched == len(names) >= 1 and named:
            self._settled[topic] = (matched, report)
        else:
            self._settled.pop(topic, None)
        return report

    def wait_for_all_acked(self, timeout_s: float = 0.5) -> bool:
        """At exit, before the node is destroyed: wait until every matched reliable subscriber
        has acknowledged what the counted publishers sent (the last messages - a final zero,
        the last /diagnostics - would otherwise die with the writer). True if all were acked."""
        deadline = time.monotonic() + timeout_s
        ok = True
        for pub in self.publishers:
            left = max(0.0, deadline - time.monotonic())
            try:
                ok = pub._pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and ok
            except Exception:     # publisher already destroyed (lifecycle cleanup)
                pass
        return ok

    def record(self) -> dict[str, dict[str, int]]:
        """``{"published": {topic: n}, "early": {topic: n}}`` for the exit record."""
        return {"published": dict(sorted(self.published.items())), "early": dict(sorted(self.early.items()))}
