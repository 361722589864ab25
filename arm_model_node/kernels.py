"""The arm model's per-tick arithmetic compiled (numba), for the in-process run kernel
(``fes_sim.loop_kernel``): the shoulder state from the segment state, the control plane's
bilinear look-up and the three controllers of ``arm.ArmModel.load_and_desired``.

The Python in ``arm.py``, ``fuzzy.ControlPlane.__call__`` and ``fes_plant_node.plant``
(``PlantOutput.shoulder_state``) is the oracle: these kernels do the same floating-point
operations in the same order (``tests/test_loop_kernel.py``: the runs agree bit for bit).
Signs and units as there: positions [m] in the ankle frame, theta3 [rad] (+ leaning forward),
forces [N], moment [N m].
"""
from __future__ import annotations

import math

import numpy as np

from arm_model_node.arm import ArmModel
from arm_model_node.fuzzy import lookup
from fes_plant_node.jit import njit

#: Rows of ArmModel.packed(): x, y, trunk controller; columns: 1 / deviation normaliser,
#: 1 / velocity normaliser, limit (as ArmModel._x, _y, _trunk).
A_DEV, A_VEL, A_LIMIT = range(3)


def packed(arm: ArmModel) -> tuple[np.ndarray, bool, np.ndarray, float, int]:
    """(controllers (3, 3) [A_DEV, A_VEL, A_LIMIT], plain velocity input, plane table, the
    plane's half grid and its interval count) of an ArmModel, for `arm_load`."""
    plane = arm.plane
    return (np.array([arm._x, arm._y, arm._trunk], dtype=np.float64), arm._plain,
            np.ascontiguousarray(plane.table), float(plane._half), int(plane.grid_intervals))


#: fuzzy.lookup compiled: ControlPlane.__call__'s look-up (the same source) on the table array.
plane_value = njit(cache=True, error_model="numpy")(lookup)


@njit(cache=True, error_model="numpy")
def shoulder_state(x, chain, shoulder) -> bool:
    """PlantOutput.shoulder_state into shoulder (6,): x, y [m], theta3 [rad], their rates, from the
    plant state x (theta then omega first) and chain (l_shank, l_thigh, l_hip->shoulder) [m];
    False when a value is not finite (ShoulderState would refuse it)."""
    px = py = vx = vy = 0.0
    for k in range(3):
        px += chain[k] * math.sin(x[k])
        py += chain[k] * math.cos(x[k])
    for k in range(3):
        vx += chain[k] * math.cos(x[k]) * x[3 + k]
        vy += chain[k] * math.sin(x[k]) * x[3 + k]
    shoulder[0] = px
    shoulder[1] = py
    shoulder[2] = x[2]
    shoulder[3] = vx
    shoulder[4] = -vy
    shoulder[5] = x[5]
    for k in range(6):
        if not math.isfinite(shoulder[k]):
            return False
    return True


@njit(cache=True, error_model="numpy")
def arm_load(shoulder, desired, ctl, plain: bool, table, half: float, n: int, load) -> bool:
    """ArmModel.load_and_desired's load into load (3,): F_x, F_y [N], M [N m], from the shoulder
    state (6,) and the desired one (6,: DesiredShoulder's order); ctl: `packed`'s controllers.
    False when a plane input is NaN (the Python raises ValueError)."""
    for c in range(3):
        if plain:
            vel = shoulder[3 + c]
        else:
            vel = shoulder[3 + c] - desired[3 + c]
        e = (shoulder[c] - desired[c]) * ctl[c, A_DEV]
        v = vel * ctl[c, A_VEL]
        if e != e or v != v:
            return False
        load[c] = ctl[c, A_LIMIT] * plane_value(table, half, n, e, v)
    return True
