"""The plant node's per-tick log (NPZ): its columns and its reader.

Written by ``PlantLoop.write_log``; read here without loading the plant (so ``fes-launch``'s
summary does not import numba or the kernels).
"""
from __future__ import annotations

import json

import numpy as np

#: Per-tick log columns written by PlantLoop.write_log (arrays over ticks k = 0..n-1).
LOG_COLUMNS = ("t_ns", "joint_angle_rad", "joint_rate_rad_s", "theta_rad", "hip_xy_m", "shoulder_xy_m",
               "seat_force_n", "ground_force_n", "cop_m", "cop_ok", "load", "applied_pw_us",
               "applied_f_hz", "missed_load", "missed_applied", "latency_ns", "input_stamp_ns")


def read_plant_log(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """(columns, stats) of a log written by PlantLoop.write_log."""
    with np.load(path) as z:
        cols = {k: z[k] for k in z.files if k != "stats_json"}
        stats = json.loads(str(z["stats_json"]))
    return cols, stats
