"""QoS profiles of the graph's topics (one place; every node and tool uses these).

* Tick data (joint_states, shoulder_state, handle_wrench, stimulation/*, plant/*):
  RELIABLE, KEEP_LAST depth 10, VOLATILE (what every publisher of the graph offers).
  Lockstep needs every tick delivered; depth 10 absorbs short bursts without unbounded memory.
* Sensor inputs (``SENSOR_TOPICS``: joint_states, shoulder_state, handle_wrench) are
  *subscribed* with :func:`subscription_qos`: RELIABLE in lockstep (sim time: the plant waits
  for every answer, and a lost sample would stall the tick for ``republish_s``; replaying a bag
  into a controller needs every tick), BEST_EFFORT in realtime, so a sensor driver publishing
  with ``qos_profile_sensor_data`` (BEST_EFFORT) is received as well as the graph's RELIABLE
  publishers (a best-effort reader matches both; a reliable one matches no best-effort
  writer).  A realtime loop wants the newest sample, not a retransmitted old one.
  Stimulation (command, applied) is RELIABLE everywhere.
* ``/clock``: RELIABLE, KEEP_LAST depth 1, VOLATILE - only the newest time matters; reliable
  so a lockstep graph never misses a step.  (rclpy's own /clock subscription uses the
  ``qos_profile_clock`` = BEST_EFFORT depth 1, which is compatible with a reliable publisher.)
* ``fes/stimulator_control``: as tick data (RELIABLE, depth 10, VOLATILE).
* ``fes/estop``: RELIABLE, KEEP_LAST depth 1, TRANSIENT_LOCAL - a latched stop is seen by a
  driver that (re)starts after it was sent.
* ``/diagnostics``: RELIABLE, KEEP_LAST depth 10, VOLATILE (as diagnostic_updater).
* ``plant/stick_figure``: RELIABLE, KEEP_LAST depth 1 (viewers want only the newest).
* ``imu/*``: rclpy's ``qos_profile_sensor_data`` (BEST_EFFORT, KEEP_LAST depth 5, VOLATILE), as
  IMU drivers publish; a best-effort subscription also takes a reliable publisher.  In lockstep a
  lost sample is made good by the plant's republish of the unanswered tick.
"""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from . import topics as t

TICK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
ESTOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
VIEWER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
SENSOR_QOS = qos_profile_sensor_data

_SPECIAL = {
    t.STIM_CONTROL: TICK_QOS,
    t.CLOCK: CLOCK_QOS,
    t.ESTOP: ESTOP_QOS,
    t.DIAGNOSTICS: DIAGNOSTICS_QOS,
    t.STICK_FIGURE: VIEWER_QOS,
    **{topic: SENSOR_QOS for topic in t.IMU_TOPICS.values()},
}


#: What a typical sensor driver offers: rclpy's ``qos_profile_sensor_data`` (BEST_EFFORT,
#: KEEP_LAST depth 5, VOLATILE); ``fes-fake-sensors`` publishes with it.
SENSOR_DRIVER_QOS: QoSProfile = qos_profile_sensor_data

#: Topics a sensor driver may publish instead of the plant / arm model (best-effort accepted).
SENSOR_TOPICS: tuple[str, ...] = (t.JOINT_STATES, t.SHOULDER_STATE, t.HANDLE_WRENCH)


#: History depth of the inputs a stranger can flood (the plant's handle_wrench and
#: stimulation/applied, the driver's stimulation/command): the reader keeps this many samples, so
#: a genuine one is not pushed out by the flood while the node is not scheduled (at the ~20,000
#: messages/s one Python publisher sends here, 1000 samples are 50 ms); a few hundred kB per reader.
#: Depth is the reader's own choice (not part of QoS matching).  docs/SAFETY.md, "Floods".
FLOOD_DEPTH = 1000


def flood_qos(topic: str, sim_time: bool = True) -> QoSProfile:
    """The subscription QoS of a floodable input: :func:`subscription_qos` at :data:`FLOOD_DEPTH`."""
    return subscription_qos(topic, sim_time, FLOOD_DEPTH)


def subscription_qos(topic: str, sim_time: bool, depth: int | None = None) -> QoSProfile:
    """QoS a subscriber of a graph topic requests: a sensor topic (``SENSOR_TOPICS``, relative or
    namespaced) BEST_EFFORT unless sim_time (lockstep: RELIABLE), every other topic ``qos_for``;
    depth: the history depth (default the profile's)."""
    base = qos_for(topic)
    sensor = any(topic == name or topic.endswith("/" + name) for name in SENSOR_TOPICS)
    reliability = base.reliability if sim_time or not sensor else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=base.history, depth=base.depth if depth is None else depth,
                      reliability=reliability, durability=base.durability)


def qos_for(topic: str) -> QoSProfile:
    """QoS profile for a graph topic (relative or namespaced name; the last part decides).

    Unknown topics raise ValueError naming the topic.
    """
    if topic in _SPECIAL:
        return _SPECIAL[topic]
    if topic in t.GRAPH_TOPICS:
        return TICK_QOS
    # namespaced form, e.g. '/run1/stimulation/command'
    for name in sorted(list(t.GRAPH_TOPICS) + [t.STIM_CONTROL], key=len, reverse=True):
        rel = name.lstrip("/")
        if topic.endswith("/" + rel):
            return _SPECIAL.get(name, TICK_QOS)
    raise ValueError(f"topic {topic!r} is not a graph topic (see fes_msgs_py.topics.GRAPH_TOPICS)")
