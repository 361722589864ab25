"""Passive joint moments: elastic (A12, angles in degrees as stated) and viscous (A11).

Moments [N m] are positive in the joint-angle directions (fes_msgs_py/joints.py): ankle plantarflexion,
knee flexion, hip extension.
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from .layout import P_ELA, P_KA, P_KH, P_KK

_DEG = 180.0 / math.pi


@njit(cache=True, error_model="numpy")
def elastic_moments(phi, pv: np.ndarray):
    """(A12): (ankle, knee, hip) [N m] from phi [rad] (converted to degrees)."""
    a, k, h = phi[0] * _DEG, phi[1] * _DEG, phi[2] * _DEG
    s = pv[P_ELA]
    m_a = s * (math.exp(2.0111 - 0.0833 * a - 0.0090 * k) - math.exp(-9.9250 + 0.2132 * a) - 2.970)
    m_k = s * (math.exp(1.0372 + 0.0040 * a - 0.0494 * k - 0.0250 * h)
                  - math.exp(-1.1561 - 0.0020 * a + 0.0254 * k + 0.0030 * h)
                  + math.exp(2.5 - 0.25 * k) + 1.0)
    m_h = s * (math.exp(2.1080 - 0.0160 * k - 0.0195 * h) - math.exp(-2.1784 + 0.070 * k + 0.1349 * h) - 15.24)
    return m_a, m_k, m_h


@njit(cache=True, error_model="numpy")
def viscous_moments(phid, pv: np.ndarray):
    """(A11) with MODEL.md's [resolved] sign: M_vis = -k phid [N m], phid in rad/s."""
    return -pv[P_KA] * phid[0], -pv[P_KK] * phid[1], -pv[P_KH] * phid[2]
