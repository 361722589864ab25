"""The only place where core values become ROS messages and back (mappings: ``topics``).

``*_msg(...)`` build messages from core values; ``*_from_msg(msg)`` decode and validate them,
raising ``validate.InputError`` (a ``ValueError``) naming the field and the value, with the
reason a node counts (``validate.REASONS``); :func:`decoded` turns that into a return value for
the nodes' input callbacks.  Times are int
nanoseconds everywhere (``stamp_ns``); :func:`seconds_to_ns` is the one float -> time step
(``round(t_s * 1e9)``), so a tick time never drifts.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence, TypeVar

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from fes_msgs_py.channels import MUSCLE_GROUPS
from fes_msgs_py.figure import FIGURE_FRAME_ID, Box, StickFigure
from fes_msgs_py.imu import ImuSample, sensor_frame_id
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_msgs_py.signed import run_start, sent, split_frame
from fes_msgs_py.stimulation import StimulationCommand, structural_problems

from . import validate as v
from .topics import FRAME_ID

SHOULDER_FRAME_ID = "shoulder"
NS_PER_S = 1_000_000_000

# ------------------------------------------------------------------------------------ time


def seconds_to_ns(t_s: float) -> int:
    """Sim time [s] -> int ns, exactly ``round(t_s * 1e9)`` (t_s finite, >= 0)."""
    t = v.finite("t_s", t_s)
    if t < 0:
        raise ValueError(f"t_s must be >= 0, got {t!r}")
    return v.stamp_ns("t_s as ns", round(t * 1e9))


def ns_to_seconds(t_ns: int) -> float:
    return v.stamp_ns("t_ns", t_ns) / 1e9


def ns_to_time(t_ns: int) -> Time:
    """int ns -> builtin_interfaces/Time (sec, nanosec), exact."""
    t_ns = v.stamp_ns("t_ns", t_ns)
    sec, nanosec = divmod(t_ns, NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def time_to_ns(msg: Time) -> int:
    """builtin_interfaces/Time -> int ns, exact; negative or malformed times raise."""
    if msg.sec < 0:
        raise v.InputError(f"stamp.sec must be >= 0, got {msg.sec!r}", "stamp")
    if not 0 <= msg.nanosec < NS_PER_S:
        raise v.InputError(f"stamp.nanosec must be in [0, 1e9), got {msg.nanosec!r}", "stamp")
    return int(msg.sec) * NS_PER_S + int(msg.nanosec)


def seconds_to_time(t_s: float) -> Time:
    return ns_to_time(seconds_to_ns(t_s))


def time_to_seconds(msg: Time) -> float:
    return time_to_ns(msg) / 1e9


def clock_msg(t_ns: int) -> Clock:
    return Clock(clock=ns_to_time(t_ns))


def clock_from_msg(msg: Clock) -> int:
    return time_to_ns(msg.clock)


# -------------------------------------------------------------------------------- decoding

_Decoded = TypeVar("_Decoded")


def decoded(decode: Callable[[Any], _Decoded], msg: Any) -> _Decoded | v.InputError:
    """``decode(msg)`` (a ``*_from_msg``), or the ``InputError`` it raised (reason ``invalid`` for
    any other ValueError): an input callback hands either to its node's core, which counts the
    rejection (never raises for message content)."""
    try:
        return decode(msg)
    except ValueError as exc:
        return v.as_input_error(exc)


# ---------------------------------------------------------------------------------- joints


@dataclass(frozen=True)
class JointSample:
    """Decoded joint_states: (ankle, knee, hip) in the paper's signs."""

    angles_rad: np.ndarray          # phi [rad], shape (3,)
    rates_rad_s: np.ndarray         # phi_dot [rad/s], shape (3,)
    stamp_ns: int
    moments_nm: np.ndarray | None = None  # joint moments [N m] if the message had effort
    run_start_ns: int | None = None       # the run's start its signed tag announces (run_start_of)
    sent_ns: int | None = None            # the sender's clock when it signed (sent_of), None: unsigned


def joint_state_msg(angles_rad: Sequence[float], rates_rad_s: Sequence[float], stamp_ns: int,
                    moments_nm: Sequence[float] | None = None) -> JointState:
    """joint_states message: name JOINTS, position phi [rad], velocity phi_dot [rad/s]."""
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.name = list(JOINTS)
    msg.position = list(v.array("angles_rad", angles_rad, 3, JOINTS,
                                lo=-v.JOINT_ANGLE_MAX_RAD, hi=v.JOINT_ANGLE_MAX_RAD, unit="rad"))
    msg.velocity = list(v.array("rates_rad_s", rates_rad_s, 3, JOINTS,
                                lo=-v.JOINT_RATE_MAX_RAD_S, hi=v.JOINT_RATE_MAX_RAD_S, unit="rad/s"))
    if moments_nm is not None:
        msg.effort = list(v.array("moments_nm", moments_nm, 3, JOINTS,
                                  lo=-v.JOINT_MOMENT_MAX_NM, hi=v.JOINT_MOMENT_MAX_NM, unit="N m"))
    return msg


def joint_state_from_msg(msg: JointState) -> JointSample:
    """Decode joint_states; names must be exactly ('ankle', 'knee', 'hip') in this order (no
    unknown, missing or duplicated name), position and velocity 3 values each, effort empty or
    3 values, every value finite, |phi| <= pi, |phi_dot| <= 100 rad/s, |moment| <= 2000 N m,
    stamp sec >= 0 and nanosec < 1e9."""
    v.names_equal("joint_states.name", msg.name, JOINTS)
    ang = v.array("joint_states.position", msg.position, 3, JOINTS,
                  lo=-v.JOINT_ANGLE_MAX_RAD, hi=v.JOINT_ANGLE_MAX_RAD, unit="rad")
    rate = v.array("joint_states.velocity", msg.velocity, 3, JOINTS,
                   lo=-v.JOINT_RATE_MAX_RAD_S, hi=v.JOINT_RATE_MAX_RAD_S, unit="rad/s")
    mom = None
    if len(msg.effort):
        mom = np.array(v.array("joint_states.effort", msg.effort, 3, JOINTS,
                               lo=-v.JOINT_MOMENT_MAX_NM, hi=v.JOINT_MOMENT_MAX_NM, unit="N m"))
    return JointSample(np.array(ang), np.array(rate), time_to_ns(msg.header.stamp), mom, run_start_of(msg),
                       sent_of(msg))


def run_start_of(msg: Any) -> int | None:
    """The run's start [ns] the message's signed tag announces (``fes_msgs_py.signed.run_start``:
    the plant's tick-0 stamp), None without one; trusted once the tag is verified."""
    return run_start(msg.header.frame_id)


def sent_of(msg: Any) -> int | None:
    """The sender's clock [ns] when it signed, from the message's tag (``fes_msgs_py.signed.sent``),
    None without one; trusted once the tag is verified (or its publisher is trusted by name)."""
    return sent(msg.header.frame_id)


def with_tag_times(decode: Callable[[Any], tuple[Any, int]]
                   ) -> Callable[[Any], tuple[Any, int, int | None, int | None]]:
    """A decoder of (value, stamp_ns) made one of (value, stamp_ns, :func:`run_start_of`,
    :func:`sent_of`)."""
    return lambda msg: (*decode(msg), run_start_of(msg), sent_of(msg))


# -------------------------------------------------------------------------------- shoulder


def _wrap_pi(a: float) -> float:
    """a in [-pi, pi], unchanged (bit for bit) when it already is; else reduced mod 2 pi."""
    if -math.pi <= a <= math.pi:
        return a
    return math.remainder(a, 2.0 * math.pi)


def _trunk_from_quaternion(qz: float, qw: float) -> float:
    """theta3 [rad] of a rotation about +z by yaw = -theta3 given as (0, 0, qz, qw)."""
    return _wrap_pi(-2.0 * math.atan2(qz, qw))


def _same_float(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def trunk_quaternion(trunk_rad: float) -> tuple[float, float]:
    """(qz, qw) of yaw = -theta3 that decodes back to trunk_rad *exactly*.

    (sin(yaw/2), cos(yaw/2)) decodes through atan2 to within an ulp only (a quarter of all
    angles differ), which would make a graph run differ from the in-process runner.  So qz is
    moved by up to 3 ulps (norm error < 1e-15, far inside QUATERNION_TOL) to the neighbour
    whose decoding is bit-identical; if none is (subnormal angles), the plain value is kept.
    """
    yaw = -trunk_rad
    qz, qw = math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    for step in (0, 1, -1, 2, -2, 3, -3):
        cand = qz
        for _ in range(abs(step)):
            cand = math.nextafter(cand, math.inf if step > 0 else -math.inf)
        if _same_float(_trunk_from_quaternion(cand, qw), trunk_rad):
            return cand, qw
    return qz, qw


def shoulder_state_msg(state: ShoulderState, stamp_ns: int) -> Odometry:
    """shoulder_state: position x,y [m]; orientation yaw = -theta3; angular.z = -theta3_dot.

    frame_id "ankle", child_frame_id "shoulder".  Note: the twist is given in the *ankle*
    frame's axes (nav_msgs' convention would be the child frame; documented deviation).
    """
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = FRAME_ID
    msg.child_frame_id = SHOULDER_FRAME_ID
    msg.pose.pose.position.x = v.abs_max("x_m", state.x_m, v.SHOULDER_POSITION_MAX_M, "m")
    msg.pose.pose.position.y = v.abs_max("y_m", state.y_m, v.SHOULDER_POSITION_MAX_M, "m")
    qz, qw = trunk_quaternion(v.abs_max("trunk_rad", state.trunk_rad, math.pi, "rad"))
    msg.pose.pose.orientation.z = qz
    msg.pose.pose.orientation.w = qw
    msg.twist.twist.linear.x = v.abs_max("x_dot_m_s", state.x_dot_m_s, v.SHOULDER_SPEED_MAX_M_S, "m/s")
    msg.twist.twist.linear.y = v.abs_max("y_dot_m_s", state.y_dot_m_s, v.SHOULDER_SPEED_MAX_M_S, "m/s")
    msg.twist.twist.angular.z = -v.abs_max("trunk_dot_rad_s", state.trunk_dot_rad_s,
                                           v.TRUNK_RATE_MAX_RAD_S, "rad/s")
    return msg


def shoulder_state_from_msg(msg: Odometry) -> tuple[ShoulderState, int]:
    """Decode shoulder_state -> (ShoulderState, stamp_ns); the rotation must be about z only."""
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    qx, qy, qz, qw = (v.finite(f"shoulder_state.pose.orientation.{n}", getattr(q, n)) for n in "xyzw")
    if abs(qx) > v.QUATERNION_TOL or abs(qy) > v.QUATERNION_TOL:
        raise v.InputError(f"shoulder_state.pose.orientation must be a rotation about z only, "
                           f"got x={qx!r}, y={qy!r}", "orientation")
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > v.QUATERNION_TOL:
        raise v.InputError(f"shoulder_state.pose.orientation must be a unit quaternion, got norm {norm!r}",
                           "orientation")
    theta3 = _trunk_from_quaternion(qz, qw)
    state = ShoulderState(
        x_m=v.abs_max("shoulder_state.pose.position.x", p.x, v.SHOULDER_POSITION_MAX_M, "m"),
        y_m=v.abs_max("shoulder_state.pose.position.y", p.y, v.SHOULDER_POSITION_MAX_M, "m"),
        trunk_rad=theta3,
        x_dot_m_s=v.abs_max("shoulder_state.twist.linear.x", tw.linear.x, v.SHOULDER_SPEED_MAX_M_S, "m/s"),
        y_dot_m_s=v.abs_max("shoulder_state.twist.linear.y", tw.linear.y, v.SHOULDER_SPEED_MAX_M_S, "m/s"),
        trunk_dot_rad_s=-v.abs_max("shoulder_state.twist.angular.z", tw.angular.z,
                                   v.TRUNK_RATE_MAX_RAD_S, "rad/s"),
    )
    return state, time_to_ns(msg.header.stamp)


# --------------------------------------------------------------------------------- wrenches


def _wrench(force_x_n: float, force_y_n: float, torque_z_nm: float, stamp_ns: int, frame_id: str,
            owner: str) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench.force.x = v.abs_max(f"{owner}.force_x_n", force_x_n, v.FORCE_MAX_N, "N")
    msg.wrench.force.y = v.abs_max(f"{owner}.force_y_n", force_y_n, v.FORCE_MAX_N, "N")
    msg.wrench.torque.z = v.abs_max(f"{owner}.torque_z_nm", torque_z_nm, v.MOMENT_MAX_NM, "N m")
    return msg


def _wrench_in(msg: WrenchStamped, owner: str) -> tuple[float, float, float, int]:
    w = msg.wrench
    for name, val in (("force.z", w.force.z), ("torque.x", w.torque.x), ("torque.y", w.torque.y)):
        v.finite(f"{owner}.wrench.{name}", val)  # out-of-plane parts: must be finite, are ignored
    return (v.abs_max(f"{owner}.wrench.force.x", w.force.x, v.FORCE_MAX_N, "N"),
            v.abs_max(f"{owner}.wrench.force.y", w.force.y, v.FORCE_MAX_N, "N"),
            v.abs_max(f"{owner}.wrench.torque.z", w.torque.z, v.MOMENT_MAX_NM, "N m"),
            time_to_ns(msg.header.stamp))


def shoulder_load_msg(load: ShoulderLoad, stamp_ns: int) -> WrenchStamped:
    """handle_wrench: force.x = F_x, force.y = F_y [N], torque.z = -M [N m] (frame 'shoulder')."""
    return _wrench(load.force_x_n, load.force_y_n, -load.moment_nm, stamp_ns, SHOULDER_FRAME_ID,
                   "ShoulderLoad")


def shoulder_load_from_msg(msg: WrenchStamped) -> tuple[ShoulderLoad, int]:
    """Decode handle_wrench -> (ShoulderLoad, stamp_ns); out-of-plane parts are ignored."""
    fx, fy, tz, stamp = _wrench_in(msg, "handle_wrench")
    return ShoulderLoad(force_x_n=fx, force_y_n=fy, moment_nm=-tz), stamp


def reaction_msg(force_x_n: float, force_y_n: float, stamp_ns: int, *,
                 torque_z_nm: float | None = None, cop_x_m: float | None = None) -> WrenchStamped:
    """plant/ground_reaction or plant/seat_reaction: force on the body [N] in the ankle frame.

    torque_z_nm: moment about the ankle (frame origin) about +z (counter-clockwise seen with
    x right, y up) [N m]; or give cop_x_m, the point of application on the floor (y = 0) [m],
    giving torque_z = cop_x_m * force_y_n.  Exactly one of the two, or neither (torque 0).
    """
    if torque_z_nm is not None and cop_x_m is not None:
        raise ValueError("give torque_z_nm or cop_x_m, not both")
    if cop_x_m is not None:
        torque_z_nm = v.finite("cop_x_m", cop_x_m) * v.finite("force_y_n", force_y_n)
    return _wrench(force_x_n, force_y_n, 0.0 if torque_z_nm is None else torque_z_nm, stamp_ns,
                   FRAME_ID, "reaction")


@dataclass(frozen=True)
class Reaction:
    force_x_n: float
    force_y_n: float
    torque_z_nm: float   # about the ankle, +z (counter-clockwise)
    stamp_ns: int

    @property
    def cop_x_m(self) -> float:
        """Centre of pressure x [m] for a floor reaction (nan when force_y_n == 0)."""
        return self.torque_z_nm / self.force_y_n if self.force_y_n != 0.0 else math.nan


def reaction_from_msg(msg: WrenchStamped) -> Reaction:
    return Reaction(*_wrench_in(msg, "reaction"))


# ------------------------------------------------------------------------------------- imu

#: Largest |angular rate| [rad/s] and |specific force| [m/s^2] an IMU message may carry (a
#: MEMS IMU's full scale: 2000 deg/s, 16 g).
IMU_RATE_MAX_RAD_S = 2000.0 * math.pi / 180.0
IMU_ACCEL_MAX_M_S2 = 16.0 * 9.80665


def _diag3(var: float) -> list[float]:
    return [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]


def imu_msg(sample: ImuSample, stamp_ns: int, *, orientation_std_rad: float = 0.0,
            gyro_std_rad_s: float = 0.0, accel_std_m_s2: float = 0.0) -> Imu:
    """imu/<segment>: frame ``imu_<segment>``; orientation sensor -> world (REP 103), angular
    velocity [rad/s] and specific force [m/s^2] in the sensor frame (``fes_msgs_py/imu.py``);
    covariances diagonal, the given noise stds squared."""
    msg = Imu()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = sensor_frame_id(sample.segment)
    q = msg.orientation
    q.x, q.y, q.z, q.w = sample.orientation_xyzw
    for vec, values, lim, name, unit in (
            (msg.angular_velocity, sample.angular_velocity_rad_s, IMU_RATE_MAX_RAD_S, "angular_velocity", "rad/s"),
            (msg.linear_acceleration, sample.linear_acceleration_m_s2, IMU_ACCEL_MAX_M_S2, "linear_acceleration",
             "m/s^2")):
        vec.x, vec.y, vec.z = (v.abs_max(f"ImuSample.{name}.{n}", x, lim, unit) for n, x in zip("xyz", values))
    msg.orientation_covariance = _diag3(orientation_std_rad ** 2)
    msg.angular_velocity_covariance = _diag3(gyro_std_rad_s ** 2)
    msg.linear_acceleration_covariance = _diag3(accel_std_m_s2 ** 2)
    return msg


def imu_from_msg(msg: Imu, segment: str) -> tuple[ImuSample, int]:
    """Decode imu/<segment> -> (ImuSample, stamp_ns): frame_id must be ``imu_<segment>``, the
    orientation a unit quaternion, every value finite and within an IMU's full scale."""
    expected = sensor_frame_id(segment)
    frame = split_frame(msg.header.frame_id)[0]        # a signed IMU's frame_id ends with its tag
    if frame != expected:
        raise v.InputError(f"imu/{segment}.header.frame_id must be {expected!r}, got {frame!r}", "names")
    q = tuple(v.finite(f"imu/{segment}.orientation.{n}", getattr(msg.orientation, n)) for n in "xyzw")
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > v.QUATERNION_TOL:
        raise v.InputError(f"imu/{segment}.orientation must be a unit quaternion, got norm {norm!r}", "orientation")
    w = tuple(v.abs_max(f"imu/{segment}.angular_velocity.{n}", getattr(msg.angular_velocity, n),
                        IMU_RATE_MAX_RAD_S, "rad/s") for n in "xyz")
    a = tuple(v.abs_max(f"imu/{segment}.linear_acceleration.{n}", getattr(msg.linear_acceleration, n),
                        IMU_ACCEL_MAX_M_S2, "m/s^2") for n in "xyz")
    return ImuSample(segment, q, w, a), time_to_ns(msg.header.stamp)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- stimulation


def stim_command_msg(cmd: StimulationCommand, tag: str = "") -> JointState:
    """stimulation/command or /applied: name CHANNELS, position pulse width [us],
    velocity frequency [Hz], effort current [mA], stamp = the tick answered,
    ``header.frame_id`` = the authentication tag (``fes_msgs_py.auth``; '' = unsigned).

    Raises ValueError if cmd is not well formed (names, lengths, finite, stamp); device limits
    are the SafetyGate's business, not the message's.
    """
    problems = structural_problems(cmd)
    if problems:
        raise ValueError("StimulationCommand: " + "; ".join(problems))
    msg = JointState()
    msg.header.stamp = ns_to_time(cmd.stamp_ns)
    msg.header.frame_id = tag
    msg.name = list(cmd.channels)
    msg.position = list(cmd.pulse_width_us)
    msg.velocity = list(cmd.frequency_hz)
    msg.effort = list(cmd.current_ma)
    return msg


def stim_command_from_msg(msg: JointState, *, check: bool = True,
                          extra_check: Callable[[StimulationCommand], list[str]] | None = None
                          ) -> StimulationCommand:
    """Decode a stimulation JointState.

    check=True: raise ValueError listing every problem (shape; and ``extra_check``'s, e.g. the
    device limits: ``lambda c: fes_stimulator.safety.limit_problems(c, limits)``).
    check=False: return the message's content as is (a malformed stamp becomes -1), for the
    SafetyGate to judge and count - this never raises for message content.
    """
    try:
        stamp = time_to_ns(msg.header.stamp)
    except ValueError:
        if check:
            raise
        stamp = -1
    cmd = StimulationCommand(tuple(msg.position), tuple(msg.velocity), tuple(msg.effort), stamp,
                             tuple(msg.name))
    if check:
        problems = structural_problems(cmd)
        if extra_check is not None:
            problems += extra_check(cmd)
        if problems:
            raise ValueError("stimulation command: " + "; ".join(problems))
    return cmd


def auth_tag(msg) -> str:
    """The authentication tag a stimulation JointState carries (``header.frame_id``)."""
    tag = msg.header.frame_id
    return tag if isinstance(tag, str) else ""


#: The CDR little-endian encapsulation header Fast DDS writes before a serialized message.
_CDR_LE = b"\x00\x01"


def raw_header(raw: bytes) -> tuple[int, bool] | None:
    """(stamp [ns], whether ``header.frame_id`` is empty) of a serialized message that starts with a
    ``std_msgs/Header`` (JointState, WrenchStamped), read from its CDR bytes without deserializing
    it (a flood's messages are sorted out for a few microseconds each: ``docs/SAFETY.md``, "Floods").
    None when the bytes are not little-endian CDR with a well-formed stamp (then deserialize it and
    let the decoder say why)."""
    if len(raw) < 17 or raw[:2] != _CDR_LE:
        return None
    sec, nanosec, frame_len = struct.unpack_from("<iII", raw, 4)
    if sec < 0 or nanosec >= 1_000_000_000 or frame_len < 1 or 16 + frame_len > len(raw):
        return None
    return sec * 1_000_000_000 + nanosec, frame_len == 1


def from_raw(raw: bytes, msg_type: Any) -> Any:
    """The message of a raw subscription (``create_subscription(..., raw=True)``)."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(raw, msg_type)


def control_msg(text: str) -> String:
    """fes/stimulator_control: ``"<op> <nonce> <tag>"`` (``fes_msgs_py.auth.control_text``)."""
    return String(data=text)


# --------------------------------------------------------------------------------- muscles


@dataclass(frozen=True)
class MuscleSample:
    names: tuple[str, ...]
    activation: np.ndarray   # [0..1]
    fitness: np.ndarray      # [0..1], 1 = unfatigued
    force_n: np.ndarray      # [N] >= 0
    stamp_ns: int


def muscles_msg(activation: Sequence[float], fitness: Sequence[float], force_n: Sequence[float],
                stamp_ns: int, names: Sequence[str] = MUSCLE_GROUPS) -> JointState:
    """plant/muscles: name = muscle group (default the plant's nine ``MUSCLE_GROUPS``), position = activation, velocity = fitness, effort = force [N]."""
    n = len(names)
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.name = list(names)
    msg.position = list(v.array("activation", activation, n, names, lo=0.0, hi=1.0))
    msg.velocity = list(v.array("fitness", fitness, n, names, lo=0.0, hi=1.0))
    msg.effort = list(v.array("force_n", force_n, n, names, lo=0.0, hi=v.MUSCLE_FORCE_MAX_N, unit="N"))
    return msg


def muscles_from_msg(msg: JointState, names: Sequence[str] = MUSCLE_GROUPS) -> MuscleSample:
    """plant/muscles -> MuscleSample; ``names`` must match (default the nine ``MUSCLE_GROUPS``)."""
    v.names_equal("plant/muscles.name", msg.name, names)
    n = len(names)
    return MuscleSample(tuple(names),
                        np.array(v.array("plant/muscles.position", msg.position, n, names, lo=0.0, hi=1.0)),
                        np.array(v.array("plant/muscles.velocity", msg.velocity, n, names, lo=0.0, hi=1.0)),
                        np.array(v.array("plant/muscles.effort", msg.effort, n, names, lo=0.0,
                                         hi=v.MUSCLE_FORCE_MAX_N, unit="N")),
                        time_to_ns(msg.header.stamp))


# ---------------------------------------------------------------------------- stick figure

STICK_NS = "patient"
#: Marker ids of plant/stick_figure (namespace STICK_NS, frame figure.FIGURE_FRAME_ID).
MARKER_BODY, MARKER_JOINTS, MARKER_FOOT, MARKER_SEAT, MARKER_FLOOR = range(5)
_BODY_RGBA = ColorRGBA(r=0.1, g=0.3, b=0.9, a=1.0)
_JOINT_RGBA = ColorRGBA(r=0.9, g=0.2, b=0.1, a=1.0)
_FOOT_RGBA = ColorRGBA(r=0.2, g=0.2, b=0.2, a=1.0)
_SEAT_RGBA = ColorRGBA(r=0.55, g=0.35, b=0.2, a=0.6)
_FLOOR_RGBA = ColorRGBA(r=0.6, g=0.6, b=0.6, a=1.0)


def _points(what: str, points_m) -> list[Point]:
    return [Point(x=v.abs_max(f"{what}[{k}].x", p[0], v.SHOULDER_POSITION_MAX_M, "m"),
                  y=v.abs_max(f"{what}[{k}].y", p[1], v.SHOULDER_POSITION_MAX_M, "m"),
                  z=v.abs_max(f"{what}[{k}].z", p[2], v.SHOULDER_POSITION_MAX_M, "m"))
            for k, p in enumerate(np.asarray(points_m, dtype=float).tolist())]


def stick_figure_msg(fig: StickFigure, stamp_ns: int, *, line_width_m: float = 0.03,
                     joint_diameter_m: float = 0.06) -> MarkerArray:
    """plant/stick_figure in the ground frame (``fes_msgs_py.figure``: REP 103, x forward,
    z up, floor z = 0) [m]: MARKER_BODY a LINE_STRIP ankle, knee, hip, shoulder; MARKER_JOINTS a
    SPHERE_LIST at the same points; MARKER_FOOT a LINE_STRIP heel, ankle, toes, heel;
    MARKER_SEAT a CUBE (left out when the figure has no seat); MARKER_FLOOR a CUBE whose top is z = 0."""
    stamp = ns_to_time(stamp_ns)

    def marker(mid: int, mtype: int, color: ColorRGBA) -> Marker:
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = FIGURE_FRAME_ID
        m.ns = STICK_NS
        m.id = mid
        m.type = mtype
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.color = color
        return m

    def line(mid: int, mtype: int, color: ColorRGBA, points: list[Point], scale_m: float) -> Marker:
        m = marker(mid, mtype, color)
        m.scale.x = m.scale.y = m.scale.z = float(scale_m)
        m.points = points
        return m

    def box(mid: int, color: ColorRGBA, b: Box) -> Marker:
        m = marker(mid, Marker.CUBE, color)
        m.pose.position = _points("box.center_m", [b.center_m])[0]
        m.scale.x, m.scale.y, m.scale.z = (v.abs_max("box.size_m", x, v.SHOULDER_POSITION_MAX_M, "m") for x in b.size_m)
        return m

    body = _points("body_m", fig.body_m)
    markers = [line(MARKER_BODY, Marker.LINE_STRIP, _BODY_RGBA, body, line_width_m),
               line(MARKER_JOINTS, Marker.SPHERE_LIST, _JOINT_RGBA, list(body), joint_diameter_m),
               line(MARKER_FOOT, Marker.LINE_STRIP, _FOOT_RGBA, _points("foot_m", fig.foot_m), line_width_m)]
    if fig.seat is not None:
        markers.append(box(MARKER_SEAT, _SEAT_RGBA, fig.seat))
    markers.append(box(MARKER_FLOOR, _FLOOR_RGBA, fig.floor))
    return MarkerArray(markers=markers)


def stick_figure_update(msg: MarkerArray, fig: StickFigure, stamp_ns: int) -> MarkerArray:
    """msg, a :func:`stick_figure_msg` of a figure with the same ``FigureDims``, moved in place to
    fig's pose at stamp_ns: every marker's stamp and the body points (MARKER_BODY, MARKER_JOINTS);
    the foot, seat and floor depend on the dims only (``figure.stick_figure``) and are kept.
    Cheaper than building the five markers again (the plant publishes a figure every few ticks)."""
    stamp = ns_to_time(stamp_ns)
    body = _points("body_m", fig.body_m)
    for m in msg.markers:
        m.header.stamp = stamp
        if m.id in (MARKER_BODY, MARKER_JOINTS):
            m.points = list(body)
    return msg


def stick_figure_from_msg(msg: MarkerArray) -> tuple[np.ndarray, int]:
    """Body points (N, 3) [m, ground frame] of the MARKER_BODY line strip, and its stamp_ns."""
    for m in msg.markers:
        if m.id == MARKER_BODY and m.type == Marker.LINE_STRIP:
            pts = np.array([[v.finite(f"stick_figure.points.{a}", getattr(p, a)) for a in "xyz"]
                            for p in m.points]).reshape(-1, 3)
            return pts, time_to_ns(m.header.stamp)
    raise ValueError(f"plant/stick_figure has no LINE_STRIP marker with id {MARKER_BODY}")


# ----------------------------------------------------------------------------- diagnostics

DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3


def diagnostic_status(name: str, level: int, message: str, values: Mapping[str, object] | None = None,
                      hardware_id: str = "") -> DiagnosticStatus:
    """One DiagnosticStatus; level 0 OK, 1 WARN, 2 ERROR, 3 STALE; values become strings."""
    if level not in (0, 1, 2, 3):
        raise ValueError(f"level must be 0..3 (OK, WARN, ERROR, STALE), got {level!r}")
    return DiagnosticStatus(level=bytes([level]), name=str(name), message=str(message),
                            hardware_id=str(hardware_id),
                            values=[KeyValue(key=str(k), value=str(x)) for k, x in (values or {}).items()])


def health_status(name: str, health, hardware_id: str = "") -> DiagnosticStatus:
    """DiagnosticStatus from any object with ``level``, ``message``, ``values`` (e.g. Health)."""
    return diagnostic_status(name, health.level, health.message, health.values, hardware_id)


def diagnostic_array(stamp_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.status = list(statuses)
    return msg


@dataclass(frozen=True)
class DiagnosticSummary:
    name: str
    level: int
    message: str
    values: dict[str, str]
    hardware_id: str = ""


def _level_int(level) -> int:
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def diagnostics_from_msg(msg: DiagnosticArray) -> list[DiagnosticSummary]:
    return [DiagnosticSummary(s.name, _level_int(s.level), s.message, {kv.key: kv.value for kv in s.values},
                              s.hardware_id) for s in msg.status]


# ---------------------------------------------------------------------------------- estop


def estop_msg(asserted: bool) -> Bool:
    return Bool(data=bool(asserted))


def estop_from_msg(msg: Bool) -> bool:
    return bool(msg.data)
