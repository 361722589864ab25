"""Three-segment body dynamics in absolute angles (MODEL.md "Segments"), compiled kernels.

theta = (shank, thigh, HAT) from the vertical, + when the distal end tilts forward (+x);
u(theta) = (sin theta, cos theta).  K = l1 u1, H = K + l2 u2, S = H + l_sh u3, COMs at
d_i u_i from each segment's lower joint.  With a_ij the coefficients below, Lagrange's
equations of this chain are

    sum_j a_ij cos(th_i - th_j) thdd_j + sum_j a_ij sin(th_i - th_j) thd_j^2 = Q_i,

gravity Q_i = g b_i sin th_i, and a point force F at P adds J_P^T F (J_P = dP/dtheta).
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from .layout import (P_D1, P_D2, P_D3, P_I1, P_I2, P_I3, P_L1, P_L2, P_LSH, P_M1, P_M2,
                     P_M3)


@njit(cache=True, error_model="numpy")
def inertia_coefficients(pv: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """a[3, 3]: M_ij = a_ij cos(th_i - th_j) [kg m^2]; b[3]: gravity moments g b_i sin th_i [kg m]."""
    l1, l2 = pv[P_L1], pv[P_L2]
    m1, m2, m3 = pv[P_M1], pv[P_M2], pv[P_M3]
    d1, d2, d3 = pv[P_D1], pv[P_D2], pv[P_D3]
    a[0, 0] = pv[P_I1] + m1 * d1 * d1 + (m2 + m3) * l1 * l1
    a[1, 1] = pv[P_I2] + m2 * d2 * d2 + m3 * l2 * l2
    a[2, 2] = pv[P_I3] + m3 * d3 * d3
    a[0, 1] = a[1, 0] = (m2 * d2 + m3 * l2) * l1
    a[0, 2] = a[2, 0] = m3 * d3 * l1
    a[1, 2] = a[2, 1] = m3 * d3 * l2
    b[0] = m1 * d1 + (m2 + m3) * l1
    b[1] = m2 * d2 + m3 * l2
    b[2] = m3 * d3


@njit(cache=True, error_model="numpy")
def mass_matrix(th: np.ndarray, a: np.ndarray, out: np.ndarray) -> None:
    """M(theta) [kg m^2] into out[3, 3]."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, j] * math.cos(th[i] - th[j])


@njit(cache=True, error_model="numpy")
def bias_and_gravity(sn, cs, om, a: np.ndarray, b: np.ndarray, g: float):
    """Q_gravity - h(theta, omega) [N m] (3-tuple); sn, cs = sin, cos of theta (3-tuples).

    sin(th_i - th_j) = sn_i cs_j - cs_i sn_j.
    """
    w0, w1, w2 = om[0] * om[0], om[1] * om[1], om[2] * om[2]
    s01 = sn[0] * cs[1] - cs[0] * sn[1]
    s02 = sn[0] * cs[2] - cs[0] * sn[2]
    s12 = sn[1] * cs[2] - cs[1] * sn[2]
    q0 = g * b[0] * sn[0] - a[0, 1] * s01 * w1 - a[0, 2] * s02 * w2
    q1 = g * b[1] * sn[1] + a[1, 0] * s01 * w0 - a[1, 2] * s12 * w2
    q2 = g * b[2] * sn[2] + a[2, 0] * s02 * w0 + a[2, 1] * s12 * w1
    return q0, q1, q2


@njit(cache=True, error_model="numpy")
def chain_lengths(pv: np.ndarray) -> np.ndarray:
    """(l1, l2, l_sh) [m]: the chain ankle -> knee -> hip -> shoulder."""
    return np.array([pv[P_L1], pv[P_L2], pv[P_LSH]])


@njit(cache=True, error_model="numpy")
def point(th: np.ndarray, lengths: np.ndarray, n: int) -> tuple[float, float]:
    """Position [m] of the chain point after n segments (1 knee, 2 hip, 3 shoulder)."""
    x = 0.0
    y = 0.0
    for k in range(n):
        x += lengths[k] * math.sin(th[k])
        y += lengths[k] * math.cos(th[k])
    return x, y


@njit(cache=True, error_model="numpy")
def point_velocity(th: np.ndarray, om: np.ndarray, lengths: np.ndarray, n: int) -> tuple[float, float]:
    """Velocity [m/s] of the chain point after n segments."""
    vx = 0.0
    vy = 0.0
    for k in range(n):
        vx += lengths[k] * math.cos(th[k]) * om[k]
        vy -= lengths[k] * math.sin(th[k]) * om[k]
    return vx, vy


@njit(cache=True, error_model="numpy")
def solve_mass(sn, cs, a: np.ndarray, q0: float, q1: float, q2: float):
    """theta_ddot = M(theta)^-1 Q by an inline Cholesky of the SPD mass matrix (no allocation).

    sn, cs: sin, cos of theta; cos(th_i - th_j) = cs_i cs_j + sn_i sn_j.
    """
    m10 = a[1, 0] * (cs[1] * cs[0] + sn[1] * sn[0])
    m20 = a[2, 0] * (cs[2] * cs[0] + sn[2] * sn[0])
    m21 = a[2, 1] * (cs[2] * cs[1] + sn[2] * sn[1])
    l00 = math.sqrt(a[0, 0])
    l10 = m10 / l00
    l20 = m20 / l00
    l11 = math.sqrt(a[1, 1] - l10 * l10)
    l21 = (m21 - l20 * l10) / l11
    l22 = math.sqrt(a[2, 2] - l20 * l20 - l21 * l21)
    y0 = q0 / l00
    y1 = (q1 - l10 * y0) / l11
    y2 = (q2 - l20 * y0 - l21 * y1) / l22
    t2 = y2 / l22
    t1 = (y1 - l21 * t2) / l11
    t0 = (y0 - l10 * t1 - l20 * t2) / l00
    return t0, t1, t2
