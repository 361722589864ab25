"""Metrics input from the plant node's per-tick log (``fes_plant_node.loop.PlantLoop``)."""
from __future__ import annotations

import numpy as np

from arm_model_node.core import reference_from_seated_pose
from fes_msgs_py.timebase import tick_seconds
from fes_plant_node.params import PlantParams
from fes_plant_node.seated_pose import patient_seated_pose
from fes_plant_node.com import body_com_m
from fes_sim.metrics import RunArrays


def run_arrays_from_log(cols: dict[str, np.ndarray], plant_params: PlantParams, wall_s: float = 0.0) -> RunArrays:
    """RunArrays from a plant log of a run of the patient ``plant_params`` (desired shoulder
    path: the default reference from that patient's seated pose, as ``fes_sim.runner.run``;
    the pose from the solution cache, so no plant kernels are loaded for it)."""
    p = plant_params
    reference = reference_from_seated_pose(patient_seated_pose(p))
    t_s = np.array([tick_seconds(int(t)) for t in cols["t_ns"]])
    desired = np.array([reference.desired(float(t))[:2] for t in t_s]).reshape(-1, 2)
    return RunArrays(
        t_s=t_s, joint_angle_rad=cols["joint_angle_rad"], hip_y_m=cols["hip_xy_m"][:, 1],
        upright_hip_y_m=p.segments.length_m[0] + p.segments.length_m[1],
        seat_force_y_n=cols["seat_force_n"][:, 1], ground_force_y_n=cols["ground_force_n"][:, 1],
        shoulder_force_y_n=cols["load"][:, 1], shoulder_xy_m=cols["shoulder_xy_m"],
        desired_xy_m=desired, cop_ok=cols["cop_ok"],
        half_body_weight_n=sum(p.segments.mass_kg) * p.segments.gravity_m_s2, wall_s=wall_s,
        ground_force_x_n=cols["ground_force_n"][:, 0], applied_pulse_width_us=cols["applied_pw_us"],
        applied_frequency_hz=cols["applied_f_hz"],
        chain_m=(p.segments.length_m[0], p.segments.length_m[1], p.segments.shoulder_m),
        foot_m=(p.foot.heel_m, p.foot.toes_m),
        com_x_m=body_com_m(cols["theta_rad"], p.segments)[:, 0])
