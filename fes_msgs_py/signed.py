"""Signed sensor inputs: the tag of ``fes_msgs_py.auth`` on ``joint_states``, ``shoulder_state``,
``handle_wrench`` and ``imu/<segment>`` (no ROS import: messages are read by their fields).

In the emulated graph the plant, the arm model, the IMU estimator and the fake sensor driver
sign what they publish with the run's key, exactly as the controller signs
``stimulation/command`` (``docs/SAFETY.md``, "Signed inputs"):

* **where**: ``header.frame_id`` = the contract's frame, one space, the tag
  (``"ankle fes-auth1 seq=<n> sent=<ns> [start=<ns> ]mac=<hex>"``); a topic without a frame (``joint_states``)
  carries the tag alone.  :func:`split_frame` gives (frame, tag) back; an unsigned message's
  frame_id is its frame.
* **what**: the MAC (purpose = the topic, its own derived key) covers the header stamp (sec and
  nanosec as sent, ``sec * 1e9 + nanosec``), the frame names and every float the decoder reads,
  as IEEE-754 float64 (:func:`content`), so a changed value, stamp or frame fails the check.
* **the run's start**: the plant's tag also carries ``start=<ns>``, the stamp of its tick 0 (0 in
  lockstep; in realtime the wall clock of the newest copy of tick 0, :func:`run_start`), so a
  node counts the run from the copy of tick 0 the plant went on from.
* **replay**: one :class:`~fes_msgs_py.auth.Verifier` per topic (strictly increasing seq, the
  age of ``sent`` on the receiver's clock): a sniffed message sent again is ``replayed``, an old
  one ``stale``.  The lockstep plant's republished tick is signed anew (a new seq).
"""
from __future__ import annotations

from typing import Any, Sequence

from fes_msgs_py import auth

#: The signed input topics (each its own purpose: a tag made for one is worthless on another).
JOINT_STATES = "joint_states"
SHOULDER_STATE = "shoulder_state"
HANDLE_WRENCH = "handle_wrench"
IMU_PREFIX = "imu/"
_TAG_START = auth.TAG_PREFIX + " "


def split_frame(frame_id: Any) -> tuple[str, str]:
    """(frame, tag) of a header.frame_id: ``"ankle fes-auth1 ..."`` -> ("ankle", "fes-auth1 ..."),
    ``"fes-auth1 ..."`` -> ("", "fes-auth1 ..."), ``"ankle"`` -> ("ankle", "")."""
    if not isinstance(frame_id, str):
        return "", ""
    if frame_id.startswith(_TAG_START):
        return "", frame_id
    i = frame_id.find(" " + _TAG_START)
    return (frame_id, "") if i < 0 else (frame_id[:i], frame_id[i + 1:])


def _vec(v: Any, names: str) -> tuple[float, ...]:
    return tuple(getattr(v, n) for n in names)


def _stamp_raw(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def content(topic: str, msg: Any, frame: str) -> tuple[int, tuple[str, ...], tuple[Sequence[float], ...]]:
    """(stamp [ns, as sent], names, arrays) a tag covers for a message of ``topic``: joint_states
    (JointState: names; position, velocity, effort), shoulder_state (Odometry: frame, child frame;
    position, orientation, linear and angular twist), handle_wrench (WrenchStamped: frame; force,
    torque), imu/<segment> (Imu: frame; orientation, angular velocity, linear acceleration)."""
    stamp = _stamp_raw(msg)
    if topic == JOINT_STATES:
        return stamp, (frame, *msg.name), (tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
    if topic == SHOULDER_STATE:
        p, tw = msg.pose.pose, msg.twist.twist
        return stamp, (frame, msg.child_frame_id), (_vec(p.position, "xyz"), _vec(p.orientation, "xyzw"),
                                                    _vec(tw.linear, "xyz"), _vec(tw.angular, "xyz"))
    if topic == HANDLE_WRENCH:
        w = msg.wrench
        return stamp, (frame,), (_vec(w.force, "xyz"), _vec(w.torque, "xyz"))
    if topic.startswith(IMU_PREFIX):
        return stamp, (frame,), (_vec(msg.orientation, "xyzw"), _vec(msg.angular_velocity, "xyz"),
                                 _vec(msg.linear_acceleration, "xyz"))
    raise ValueError(f"{topic!r} is not a signed input topic")


def sign(signer: auth.Signer, msg: Any, sent_ns: int, start_ns: int | None = None) -> Any:
    """msg (built by ``fes_msgs_py.convert``) signed for ``signer.purpose`` (its topic) at the
    sender's clock sent_ns [ns], announcing the run's start start_ns [ns] when given (the plant:
    its tick-0 stamp; ``auth``'s ``start``): the tag appended to header.frame_id; returns msg."""
    frame = msg.header.frame_id
    stamp, names, arrays = content(signer.purpose, msg, frame)
    tag = signer.sign(stamp, names, arrays, sent_ns, start_ns)
    msg.header.frame_id = f"{frame} {tag}" if frame else tag
    return msg


def sent(frame_id: Any) -> int | None:
    """The sender's clock [ns] when it signed, as a message's tag says (``auth.tag_sent``), None
    for an unsigned message; trusted as :func:`run_start` is."""
    return auth.tag_sent(split_frame(frame_id)[1])


def run_start(frame_id: Any) -> int | None:
    """The run's start [ns] a signed message's tag announces (``auth.tag_start``), None for an
    unsigned message or a tag without one.  Trust it only once the message passed :func:`problem`
    (the MAC covers it); a sensor driver that cannot sign leaves the start to the receiver."""
    return auth.tag_start(split_frame(frame_id)[1])


def problem(verifier: auth.Verifier, msg: Any, now_ns: int) -> str | None:
    """Why msg is not an authorised input of ``verifier.purpose`` now (None: it is); counted by
    the verifier (its seq consumed when accepted)."""
    frame, tag = split_frame(msg.header.frame_id)
    try:
        stamp, names, arrays = content(verifier.purpose, msg, frame)
    except (TypeError, ValueError, AttributeError) as exc:
        return verifier.reject(f"malformed: content cannot be authenticated ({exc})", now_ns)
    return verifier.problem(tag, stamp, names, arrays, now_ns)
