"""Seat contact at the hip (A13) with sliding (mu_ch), compiled kernel.

Penetration dy = y_seat - y_H (> 0 in contact), offset dx = x_H - x_anchor.  In contact
    F^y = 50 N (10^(60 dy) - 1) - 2500 N s/m ydot_H (1 - e^(-1000 dy)),   F^y >= 0
    F^x = -sign(dx) 500 N (10^(60 |dx|) - 1) - 2500 N s/m xdot_H (1 - e^(-1000 dy)).
When |F^x| > mu_ch F^y the hip slides: F^x is limited to mu_ch F^y and the anchor moves so
that the elastic part gives exactly that (MODEL.md "Seat").  Out of contact every force is
zero and the anchor follows the hip, so both components vanish together at lift-off.
A penetrating hip that rises so fast that damping cancels the spring (F^y <= 0) is out of
contact too.
"""
from __future__ import annotations

import math

from fes_plant_node.jit import njit
import numpy as np

from .layout import (P_SEAT_C, P_SEAT_CG, P_SEAT_EXP, P_SEAT_KX, P_SEAT_KY, P_SEAT_MU,
                     P_SEAT_ON, P_SEAT_Y)


@njit(cache=True, error_model="numpy")
def seat_force(xh: float, yh: float, vxh: float, vyh: float, anchor_x: float, pv: np.ndarray):
    """(fx, fy, penetration, sliding, anchor_target) with forces [N] on the hip."""
    pen = pv[P_SEAT_Y] - yh
    if pv[P_SEAT_ON] == 0.0 or pen <= 0.0:
        return 0.0, 0.0, pen, False, xh
    growth = 1.0 - math.exp(-pv[P_SEAT_CG] * pen)
    fy = pv[P_SEAT_KY] * (10.0 ** (pv[P_SEAT_EXP] * pen) - 1.0) - pv[P_SEAT_C] * vyh * growth
    if fy <= 0.0:                       # lifting faster than the seat springs back: no contact force
        return 0.0, 0.0, pen, False, xh
    dx = xh - anchor_x
    f_ela = -math.copysign(1.0, dx) * pv[P_SEAT_KX] * (10.0 ** (pv[P_SEAT_EXP] * abs(dx)) - 1.0)
    f_dam = -pv[P_SEAT_C] * vxh * growth
    fx = f_ela + f_dam
    limit = pv[P_SEAT_MU] * fy
    if abs(fx) <= limit:
        return fx, fy, pen, False, anchor_x
    fx = math.copysign(limit, fx)
    target = fx - f_dam
    dx_new = -math.copysign(1.0, target) * math.log10(1.0 + abs(target) / pv[P_SEAT_KX]) / pv[P_SEAT_EXP]
    return fx, fy, pen, True, xh - dx_new
