"""The arm node's logic without ROS: the arm model answering a valid shoulder state with a load
of the same stamp (bad ones rejected: ``fes_msgs_py.inputs``), and the arm model built from the
seated pose it is given."""
from __future__ import annotations

from dataclasses import replace
from typing import Any

from arm_model_node.arm import ArmModel
from arm_model_node.reference import MinJerkReference, ReferenceParams
from fes_msgs_py.inputs import InputGuard, InputPolicy, StampCheck, combined_status, tagged_sent
from fes_msgs_py.seated import SeatedPose
from fes_msgs_py.shoulder import ShoulderLoad, ShoulderState
from fes_msgs_py.timebase import RunStart


def reference_from_seated_pose(pose: SeatedPose, params: ReferenceParams | None = None) -> MinJerkReference:
    """The default reference: minimum jerk from ``pose`` to upright standing of the pose's own
    segment lengths (shoulder above the ankle at shank + thigh + l_sh); `params` (default
    ReferenceParams()) gives the timing and the lean, its pose and geometry fields replaced."""
    geometry = replace(params or ReferenceParams(), l_sh_m=pose.shoulder_m,
                       standing_shoulder_y_m=pose.standing_shoulder_y_m)
    return MinJerkReference.from_initial_pose(pose.hip_x_m, pose.hip_y_m, pose.trunk_rad, geometry)


class ArmCore:
    """The arm node's logic: ShoulderState stamped t -> ShoulderLoad stamped t.

    Messages come through :meth:`on_shoulder_input`: a malformed or implausible shoulder_state
    (also a stamp more than ``policy.max_stamp_skew_s`` behind the node clock or ahead of it:
    ``fes_msgs_py.inputs``; in lockstep one just ahead is held, :meth:`on_clock`) is counted per
    reason and never reaches the arm model, so no handle_wrench answers it; :meth:`status` is
    ERROR after ``policy.sensor_timeout_s`` without a valid one.  The arm model's time is the
    run time of the stamp (``fes_msgs_py.timebase.RunStart``: from the start the plant's tag
    announces, else the first stamp answered); the arm model is stateless, so a restamped copy of
    tick 0 is answered again at run time 0.
    """

    def __init__(self, arm: ArmModel, policy: InputPolicy | None = None, start_steady_ns: int = 0) -> None:
        self.arm = arm
        self.answered = 0
        self.last_stamp_ns: int | None = None
        self.run = RunStart()           # the reference's time counts from the first stamp answered
        policy = policy or InputPolicy()
        self.shoulder_in = InputGuard("shoulder_state", _stamp, StampCheck.of(policy),
                                      policy, start_steady_ns, sent_of=tagged_sent)

    def on_shoulder_input(self, item: Any, clock_ns: int, steady_ns: int) -> tuple[ShoulderLoad, int] | None:
        """item: a decoded shoulder_state ((ShoulderState, stamp_ns, announced run start [ns] or
        None, the tag's sent time [ns] or None): ``convert.with_tag_times``) or its InputError; clock_ns:
        the node clock [ns], steady_ns: the steady clock [ns].  The load to publish, or None."""
        return self.on_shoulder(*item[:3]) if self.shoulder_in.admit(item, clock_ns, steady_ns) else None

    def on_clock(self, clock_ns: int, steady_ns: int) -> list[tuple[ShoulderLoad, int]]:
        """The sim clock reached clock_ns [ns] (lockstep ``/clock``): the shoulder states held
        ahead of it (``InputGuard.release``) answered; the loads to publish."""
        return [self.on_shoulder(*item[:3]) for item in self.shoulder_in.release(clock_ns, steady_ns)]

    def status(self, steady_ns: int) -> tuple[int, str, dict[str, object]]:
        """/diagnostics (level, message, values): the input guard's and the answer counts."""
        level, message, values = combined_status([self.shoulder_in.status(steady_ns)],
                                                 f"{self.answered} shoulder states answered")
        return level, message, {"answered": self.answered,
                                "last_stamp_ns": "-" if self.last_stamp_ns is None else self.last_stamp_ns,
                                **values}

    def on_shoulder(self, state: ShoulderState, stamp_ns: int,
                    start_ns: int | None = None) -> tuple[ShoulderLoad, int]:
        self.answered += 1
        self.last_stamp_ns = stamp_ns
        return self.arm.load(self.run.seconds(stamp_ns, start_ns), state), stamp_ns


def _stamp(item: tuple[Any, ...]) -> int:
    return int(item[1])
