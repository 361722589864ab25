"""Joint order and the sign conventions every joint and segment array follows (no ROS).

Sign conventions (drawn once; see ../shared/spec/MODEL.md "Frames, angles, signs"):

    y (up)
    ^            S  shoulder
    |           /   HAT: theta3 from vertical, + when the shoulder tilts forward (+x)
    |          H    hip (seat contact point)
    |   thigh /     theta2 from vertical (knee -> hip), seated = -90 deg
    |        K      knee
    |  shank |      theta1 from vertical (ankle -> knee), + when the knee is forward
    +--------A------> x (anterior)     A = ankle = origin, foot flat and fixed

* Absolute segment angles theta [rad]; joint angles phi = T theta [rad]:
  ankle phi_A = -theta1 (+ plantarflexion), knee phi_K = theta1 - theta2 (+ flexion),
  hip phi_H = theta2 - theta3 (+ extension).  Upright standing is phi = 0; seated
  upright is (0, +90 deg, -90 deg).
* Joint moments [N m] are positive in the same directions as the joint angles.
* Shoulder load: F_x [N] > 0 pushes the shoulder forward, F_y [N] > 0 lifts it,
  M [N m] > 0 turns the HAT towards +theta3 (leaning forward).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Joint names in the order of every joint array (ankle, knee, hip).
JOINTS: tuple[str, ...] = ("ankle", "knee", "hip")


def joint_from_segment(theta: ArrayLike) -> NDArray[np.float64]:
    """phi = T theta: (ankle, knee, hip) = (-th1, th1 - th2, th2 - th3), for one (3,) or many
    (n, 3) rows of segment angles [rad] (or rates [rad/s]).  The compiled kernels have their own
    scalar copy (fes_plant_node/dynamics.py, fes_controller_node/kernels.py)."""
    th = np.asarray(theta, dtype=np.float64)
    if th.ndim == 1:                       # one row: the per-tick hot path, no stacking
        return np.array(joint_row_from_segment(*th.tolist()))
    return np.stack([-th[..., 0], th[..., 0] - th[..., 1], th[..., 1] - th[..., 2]], axis=-1)


def joint_row_from_segment(th1: float, th2: float, th3: float) -> tuple[float, float, float]:
    """phi = T theta of one row of floats, as floats: (-th1, th1 - th2, th2 - th3)."""
    return -th1, th1 - th2, th2 - th3


def segment_from_joint(phi: ArrayLike) -> NDArray[np.float64]:
    """theta = T^-1 phi: th1 = -phi_A, th2 = th1 - phi_K, th3 = th2 - phi_H, for one (3,) or many
    (n, 3) rows of joint angles [rad] (or rates [rad/s])."""
    p = np.asarray(phi, dtype=np.float64)
    if p.ndim == 1:                        # one row: the per-tick hot path, no stacking
        a, k, h = p.tolist()
        return np.array([-a, -a - k, -a - k - h])
    th1 = -p[..., 0]
    th2 = th1 - p[..., 1]
    return np.stack([th1, th2, th2 - p[..., 2]], axis=-1)
