"""The plant's observability topics (plant/ground_reaction, plant/seat_reaction, plant/muscles,
plant/stick_figure) are built and published only while a subscriber is matched
(``CountingPublisher.wanted``); the tick topics always.  A plant node in the test process, over
DDS on the test's isolated domain (conftest's ``rclpy_context``)."""
from __future__ import annotations

import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from fes_msgs_py import topics as T
from fes_msgs_py.auth import new_key_file
from fes_msgs_py.channels import MUSCLE_GROUPS
from fes_plant_node.node import PlantNode

OBSERVABLES = (T.GROUND_REACTION, T.SEAT_REACTION, T.MUSCLES)


def test_observables_go_out_only_to_a_matched_subscriber(rclpy_context, tmp_path):
    node = PlantNode(context=rclpy_context, parameter_overrides=[
        Parameter("auth_key_file", value=str(new_key_file(tmp_path / "k")))])
    viewer = Node("viewer", context=rclpy_context)
    got: list = []
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(viewer)
    ex.add_node(node)
    pubs, counts = node._pubs, node.publish_counts.published
    try:
        assert not any(pubs[t].wanted() for t in OBSERVABLES)
        node._publish_observables(object(), 0)     # nothing read from the output: nothing built
        assert [counts[pubs[t].topic_name] for t in OBSERVABLES] == [0, 0, 0]

        viewer.create_subscription(T.msg_type(T.MUSCLES), T.MUSCLES, got.append, 10)
        end = time.monotonic() + 10.0
        while not pubs[T.MUSCLES].wanted() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        assert pubs[T.MUSCLES].wanted(), "the viewer's subscription never matched"
        assert not pubs[T.GROUND_REACTION].wanted() and not pubs[T.SEAT_REACTION].wanted()

        node._publish_observables(node.loop.out, 7_000_000)
        assert [counts[pubs[t].topic_name] for t in OBSERVABLES] == [0, 0, 1]
        end = time.monotonic() + 5.0
        while not got and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        assert len(got) == 1
        msg = got[0]
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 7_000_000)
        assert list(msg.name) == list(MUSCLE_GROUPS)
        assert list(msg.effort) == list(node.loop.out.muscle_force_n)
    finally:
        ex.shutdown()
        viewer.destroy_node()
        node.destroy_node()
