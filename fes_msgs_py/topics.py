"""Topic names and message types of the node graph: the contract, written once.

Names are *relative* (except ``/clock`` and ``/diagnostics``, which ROS tools expect at
the root), so a whole graph can be pushed into a namespace (``--ros-args -r __ns:=/run1``).

Type strings are the ROS 2 form ``pkg/msg/Type``; :func:`msg_type` imports the class.

Mappings (SI units; the paper's sign conventions, see ``fes_msgs_py/joints.py``):

``joint_states`` (sensor_msgs/JointState)
    ``name`` = ("ankle", "knee", "hip") in that order (``JOINTS``); ``position`` = joint
    angle phi [rad] (ankle + plantarflexion, knee + flexion, hip + extension);
    ``velocity`` = phi_dot [rad/s]; ``effort`` empty (or joint moments [N m], same signs).

``shoulder_state`` (nav_msgs/Odometry), frame ``header.frame_id = "ankle"``
    (x anterior, y up, z = x cross y, pointing out of the sagittal plane to the side
    seen with x right / y up; REP 103 right-handed).
    ``pose.pose.position.x/y`` = shoulder position [m]; ``z`` = 0.
    ``pose.pose.orientation`` = rotation about +z by yaw = **-theta3** [rad]:
    theta3 > 0 (trunk leaning forward) is a clockwise rotation when seen with x right and
    y up, i.e. a negative rotation about +z.  Quaternion (0, 0, sin(yaw/2), cos(yaw/2)).
    ``twist.twist.linear.x/y`` = shoulder velocity [m/s];
    ``twist.twist.angular.z`` = **-theta3_dot** [rad/s].

``handle_wrench`` (geometry_msgs/WrenchStamped), frame ``"shoulder"`` (origin at the
    shoulder joint, axes parallel to "ankle"): the load the arms apply at the shoulder.
    ``wrench.force.x`` = F_x [N] (> 0 pushes the shoulder forward),
    ``wrench.force.y`` = F_y [N] (> 0 lifts it), ``force.z`` = 0;
    ``wrench.torque.z`` = **-M** [N m]: the paper's M > 0 turns the HAT towards +theta3,
    which is a negative rotation about +z (same mapping as the yaw above).  torque.x/y = 0.
    **Rule for every WrenchStamped of the graph: torque.z is the physical moment about +z
    (REP 103, counter-clockwise seen with x right, y up).**  Out-of-plane parts are ignored
    on decoding (must be finite).

``stimulation/command``, ``stimulation/applied`` (sensor_msgs/JointState)
    ``name`` = channels in ``CHANNELS`` order; ``position`` = pulse width [us];
    ``velocity`` = frequency [Hz]; ``effort`` = current [mA];
    ``header.stamp`` = the tick t_k the command answers (applied keeps the same stamp).

``plant/ground_reaction``, ``plant/seat_reaction`` (geometry_msgs/WrenchStamped), frame "ankle"
    ``force.x/y`` = reaction force on the body [N] (x anterior, y up); ``torque.z`` = its moment
    about the ankle (frame origin) about +z [N m].  For the ground reaction acting at the
    centre of pressure (x_cop, 0): torque.z = x_cop * force.y, so x_cop = torque.z / force.y
    (``convert.reaction_msg(..., cop_x_m=...)``, ``Reaction.cop_x_m``).

``plant/muscles`` (sensor_msgs/JointState)
    ``name`` = the nine muscle groups (``fes_plant_node.params.MUSCLE_GROUPS``, not the
    five stimulation ``CHANNELS``); ``position`` = activation [0..1];
    ``velocity`` = fitness [0..1] (1 = unfatigued); ``effort`` = muscle force [N].

``plant/stick_figure`` (visualization_msgs/MarkerArray), frame ``"ground"`` (REP 103: x forward,
    y left, z up; origin on the floor under the ankle; ``fes_msgs_py.figure``), namespace
    ``patient``: id 0 LINE_STRIP ankle, knee, hip, shoulder; 1 SPHERE_LIST at those joints;
    2 LINE_STRIP the foot (heel, ankle, toes, heel); 3 CUBE the seat (absent without seat);
    4 CUBE the floor (top at z = 0) [m] (``convert.stick_figure_msg``).  At a viewer rate, not
    every tick (the plant's ``stick_figure_period_s``, 25 Hz; stamp = the tick drawn).

``imu/shank``, ``imu/thigh``, ``imu/trunk`` (sensor_msgs/Imu; best-effort sensor QoS): one IMU per
    segment (``fes_msgs_py/imu.py``): ``header.frame_id`` = ``imu_<segment>`` (the sensor frame:
    z along the segment from its lower joint, y = world left); ``orientation`` = sensor -> REP 103
    world (X forward, Y left, Z up) = rotation about +Y by theta_i; ``angular_velocity`` [rad/s]
    and ``linear_acceleration`` = specific force [m/s^2] in the sensor frame; covariances: the
    diagonal of the model's noise variances.  Published by the plant (``--sensors imu``) or IMU
    drivers, read by ``fes-imu-estimator``.

``plant/true_joint_states``, ``plant/true_shoulder_state``: with ``--sensors imu`` the plant's exact
    states (as ``joint_states`` / ``shoulder_state``), for the record; the contract topics then
    come from ``fes-imu-estimator``.

``/diagnostics`` (diagnostic_msgs/DiagnosticArray): every node's health.

``fes/estop`` (std_msgs/Bool): ``data = true`` latches zero stimulation output until an
    explicit reset (``data = false`` does *not* reset; see fes_stimulator.safety).  Anyone may
    stop; only an authorised ``reset_estop`` on ``fes/stimulator_control`` resumes.

``fes/stimulator_control`` (std_msgs/String, not recorded): ``"<op> <nonce> <tag>"`` with op one
    of ``reset_estop``, ``activate``, ``deactivate``, the driver instance's nonce (its
    /diagnostics ``control_nonce``) and an authentication tag over both
    (``fes_msgs_py.auth.control_text``; command ``fes-stim-control``).  Unauthorised: ignored,
    counted.

Authentication: ``stimulation/command`` (signed by the controller) and ``stimulation/applied``
(signed by the driver) carry an HMAC tag in ``header.frame_id`` (``fes_msgs_py.auth``).
"""
from __future__ import annotations

import re

import importlib

CLOCK = "/clock"
JOINT_STATES = "joint_states"
SHOULDER_STATE = "shoulder_state"
HANDLE_WRENCH = "handle_wrench"
STIM_COMMAND = "stimulation/command"
STIM_APPLIED = "stimulation/applied"
GROUND_REACTION = "plant/ground_reaction"
SEAT_REACTION = "plant/seat_reaction"
MUSCLES = "plant/muscles"
STICK_FIGURE = "plant/stick_figure"
DIAGNOSTICS = "/diagnostics"
IMU_SHANK = "imu/shank"
IMU_THIGH = "imu/thigh"
IMU_TRUNK = "imu/trunk"
#: segment (fes_msgs_py.imu.SEGMENTS order) -> its IMU topic.
IMU_TOPICS: dict[str, str] = {"shank": IMU_SHANK, "thigh": IMU_THIGH, "trunk": IMU_TRUNK}
#: Not "truth/joint_states": the bag tools read a topic ending in "/joint_states" as the
#: contract topic in a namespace.
TRUTH_JOINT_STATES = "plant/true_joint_states"
TRUTH_SHOULDER_STATE = "plant/true_shoulder_state"
ESTOP = "fes/estop"
#: The stimulator driver's authorised control input (not a GRAPH_TOPICS member: never recorded).
STIM_CONTROL = "fes/stimulator_control"
STIM_CONTROL_TYPE = "std_msgs/msg/String"

#: Hidden topic (not in GRAPH_TOPICS, never recorded) on which ``fes-launch --record`` creates
#: a subscription once the recording is connected both ways: the recorder has matched every
#: publisher (``fes-record --ready-when-matched``, reader side) and every node reports in
#: /diagnostics that each of its publishers has matched the recorder (writer side).  A plant
#: started with ``wait_for_recorder:=true`` waits for it before tick 0.  Type
#: std_msgs/msg/Empty; nothing is ever published.  Each run uses its own topic below it,
#: :func:`recording_ready_topic` of a token fes-launch draws, so that a launcher of an earlier
#: run on the same ROS_DOMAIN_ID that DDS still lists (a killed participant stays until its
#: lease runs out) cannot open this run's gate.
RECORDING_READY = "/_fes_launch/recording_ready"
_TOKEN = re.compile(r"[a-z][a-z0-9_]{0,62}")


def recording_ready_topic(token: str) -> str:
    """This run's handshake topic, ``RECORDING_READY/<token>``; token: a lower-case letter, then
    up to 62 of ``[a-z0-9_]`` (ValueError otherwise: a bad token must not open any gate)."""
    if not isinstance(token, str) or not _TOKEN.fullmatch(token):
        raise ValueError(f"recording token must match {_TOKEN.pattern}, got {token!r}")
    return f"{RECORDING_READY}/{token}"

#: Frame of every planar quantity: the ankle, x anterior, y up.
FRAME_ID = "ankle"

#: topic -> ROS type string.
GRAPH_TOPICS: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    SHOULDER_STATE: "nav_msgs/msg/Odometry",
    HANDLE_WRENCH: "geometry_msgs/msg/WrenchStamped",
    STIM_COMMAND: "sensor_msgs/msg/JointState",
    STIM_APPLIED: "sensor_msgs/msg/JointState",
    GROUND_REACTION: "geometry_msgs/msg/WrenchStamped",
    SEAT_REACTION: "geometry_msgs/msg/WrenchStamped",
    MUSCLES: "sensor_msgs/msg/JointState",
    STICK_FIGURE: "visualization_msgs/msg/MarkerArray",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    ESTOP: "std_msgs/msg/Bool",
    IMU_SHANK: "sensor_msgs/msg/Imu",
    IMU_THIGH: "sensor_msgs/msg/Imu",
    IMU_TRUNK: "sensor_msgs/msg/Imu",
    TRUTH_JOINT_STATES: "sensor_msgs/msg/JointState",
    TRUTH_SHOULDER_STATE: "nav_msgs/msg/Odometry",
}


def msg_type(topic_or_type: str):
    """Return the message class for a topic name in GRAPH_TOPICS or a 'pkg/msg/Type' string."""
    type_str = GRAPH_TOPICS.get(topic_or_type, topic_or_type)
    try:
        pkg, kind, name = type_str.split("/")
    except ValueError:
        raise ValueError(f"topic_or_type must be a graph topic or 'pkg/msg/Type', "
                         f"got {topic_or_type!r}") from None
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
