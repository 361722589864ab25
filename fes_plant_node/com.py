"""Centre of mass of the half body from the joint angles: plain numpy for analysis (metrics,
reports), apart from segments.py's kernels so that reading a run needs no numba."""
from __future__ import annotations

import numpy as np


def body_com_m(theta_rad: np.ndarray, segments) -> np.ndarray:
    """Centre of mass of the half body (x, y) [m] from the ankle, per row of theta_rad (n, 3).

    COM of segment i at d_i u(theta_i) from its lower joint, u = (sin, cos) (Table IV, MODEL.md
    "Segments"); `segments` is a params.SegmentParams.
    """
    th = np.atleast_2d(np.asarray(theta_rad, dtype=float))
    l1, l2 = segments.length_m[:2]
    joints = (np.zeros_like(th[:, 0]), l1 * np.sin(th[:, 0]), l1 * np.sin(th[:, 0]) + l2 * np.sin(th[:, 1]))
    joints_y = (np.zeros_like(th[:, 0]), l1 * np.cos(th[:, 0]), l1 * np.cos(th[:, 0]) + l2 * np.cos(th[:, 1]))
    mass = np.asarray(segments.mass_kg, dtype=float)
    x = sum(m * (jx + d * np.sin(th[:, i])) for i, (m, d, jx) in enumerate(zip(mass, segments.com_m, joints)))
    y = sum(m * (jy + d * np.cos(th[:, i])) for i, (m, d, jy) in enumerate(zip(mass, segments.com_m, joints_y)))
    return np.stack([x, y], axis=1) / mass.sum()
