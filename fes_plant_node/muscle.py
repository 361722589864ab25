"""Muscle activation and contraction dynamics (Appendix I, (A1)-(A10)), compiled scalar kernels.

Each function is a small `numba.njit` kernel over floats, usable from Python too.  Units:
pulse width d [µs], frequency f [Hz], lengths [m], velocities [m/s] (v < 0 shortening),
joint angles phi [rad] in the paper's signs (see fes_msgs_py/joints.py).
"""
from __future__ import annotations

import math

import numpy as np
from fes_plant_node.jit import njit

from .layout import (M_C, M_EPS, M_FITMIN, M_FMAX, M_LOPT, M_TFAT, M_VM, MA_HOLD, MA_SPANS, P_ALPHA, P_BETA,
                     P_DSAT, P_DTHR, P_KSAT, P_KTHR, P_RC1, P_RC2, P_SF, P_TREC)

# 20-point Gauss-Legendre rule on [-1, 1] for the exp*sin moment-arm integral of groups 5, 6
# (|error| < 1e-15 for |phi| < 3 rad against adaptive quadrature).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(20)
# On the physiological knee range the integral is evaluated from a Chebyshev interpolant of the
# quadrature (degree 36, |error| < 1e-12 on [_CHEB_LO, _CHEB_HI] rad, tested); outside, quadrature.
_CHEB_LO, _CHEB_HI = -1.0, 3.0


@njit(cache=True, error_model="numpy")
def recruitment(d_us: float, pv: np.ndarray) -> float:
    """(A1) recruited fraction a_r(d) in [0, 1] (clipped; MODEL.md)."""
    x1 = d_us - pv[P_DTHR]
    x2 = d_us - pv[P_DSAT]
    ar = pv[P_RC1] * (x1 * math.atan(pv[P_KTHR] * x1) - x2 * math.atan(pv[P_KSAT] * x2)) + pv[P_RC2]
    return min(max(ar, 0.0), 1.0)


@njit(cache=True, error_model="numpy")
def frequency_activation(f_hz: float, pv: np.ndarray) -> float:
    """(A2) a_f(f) = (alpha f)^2 / (1 + (alpha f)^2)."""
    af = pv[P_ALPHA] * f_hz
    af *= af
    return af / (1.0 + af)


@njit(cache=True, error_model="numpy")
def fatigue_lambda(f_hz: float, pv: np.ndarray) -> float:
    """(A4) lambda(f) = 1 - beta + beta (f/100)^2 (defined for f < 100 Hz)."""
    r = f_hz / 100.0
    return 1.0 - pv[P_BETA] + pv[P_BETA] * r * r


@njit(cache=True, error_model="numpy")
def fitness_rate(fit: float, a: float, lam: float, i: int, mus: np.ndarray, pv: np.ndarray) -> float:
    """(A3) d fit / dt [1/s] of group i."""
    return ((mus[i, M_FITMIN] - fit) * a * lam / mus[i, M_TFAT]
            + (1.0 - fit) * (1.0 - a * lam) / pv[P_TREC])


@njit(cache=True, error_model="numpy")
def exp_sin(phi: float) -> float:
    """exp(-2 phi^2) sin(phi): the shape of the knee moment arms of groups 5, 6 (A10)."""
    return math.exp(-2.0 * phi * phi) * math.sin(phi)


@njit(cache=True, error_model="numpy")
def exp_sin_quadrature(phi: float) -> float:
    """int_0^phi exp(-2 s^2) sin(s) ds by 20-point Gauss-Legendre."""
    half = 0.5 * phi
    total = 0.0
    for k in range(_GL_X.size):
        s = half * (_GL_X[k] + 1.0)
        total += _GL_W[k] * math.exp(-2.0 * s * s) * math.sin(s)
    return half * total


def _chebyshev_fit(degree: int = 36) -> np.ndarray:
    nodes = np.cos(np.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))
    phis = 0.5 * (_CHEB_HI - _CHEB_LO) * nodes + 0.5 * (_CHEB_HI + _CHEB_LO)
    values = np.array([exp_sin_quadrature.py_func(p) for p in phis])
    return np.polynomial.chebyshev.chebfit(nodes, values, degree)


_CHEB = _chebyshev_fit()


@njit(cache=True, error_model="numpy")
def exp_sin_integral(phi: float) -> float:
    """int_0^phi exp(-2 s^2) sin(s) ds: Chebyshev fit (Clenshaw) in range, else quadrature."""
    if phi < _CHEB_LO or phi > _CHEB_HI:
        return exp_sin_quadrature(phi)
    t = (2.0 * phi - (_CHEB_HI + _CHEB_LO)) / (_CHEB_HI - _CHEB_LO)
    b1 = 0.0
    b2 = 0.0
    for k in range(_CHEB.size - 1, 0, -1):
        b1, b2 = 2.0 * t * b1 - b2 + _CHEB[k], b1
    return t * b1 - b2 + _CHEB[0]


@njit(cache=True, error_model="numpy")
def _polynomial_arm(ma: np.ndarray, i: int, j: int, phi: float) -> float:
    """p2 phi^2 + p1 phi + p0 [m]: the polynomial part of (A10)."""
    return (ma[i, j, 0] * phi + ma[i, j, 1]) * phi + ma[i, j, 2]


@njit(cache=True, error_model="numpy")
def _polynomial_integral(ma: np.ndarray, i: int, j: int, phi: float) -> float:
    """int_0^phi of the polynomial part of (A10) [m]."""
    return ((ma[i, j, 0] / 3.0 * phi + ma[i, j, 1] / 2.0) * phi + ma[i, j, 2]) * phi


@njit(cache=True, error_model="numpy")
def moment_arm(ma: np.ndarray, i: int, j: int, phi: float, es: float) -> float:
    """(A10) moment arm [m] of group i at joint j, angle phi [rad]; es = exp_sin(phi).

    ma[i, j] = (p2, p1, p0, q, phi_lo): ma = p2 phi^2 + p1 phi + p0 + q exp(-2 phi^2) sin(phi);
    below phi_lo (the edge of the fitted range, MODEL.md "Range of validity of (A10)") the
    polynomial is held at its value at phi_lo (layout.MA_HOLD; only terms with q = 0 are held,
    PlantParams checks it).
    """
    return _polynomial_arm(ma, i, j, max(phi, ma[i, j, MA_HOLD])) + ma[i, j, 3] * es


@njit(cache=True, error_model="numpy")
def moment_arm_integral(ma: np.ndarray, i: int, j: int, phi: float, es_int: float) -> float:
    """int_0^phi ma_ij(s) ds [m] of the (held) moment arm; es_int = exp_sin_integral(phi).

    Polynomial part analytically; below phi_lo the held arm integrates linearly, so the length
    (A8) and its slope stay continuous at phi_lo.
    """
    lo = ma[i, j, MA_HOLD]
    if phi >= lo:
        poly = _polynomial_integral(ma, i, j, phi)
    else:
        poly = _polynomial_integral(ma, i, j, lo) + _polynomial_arm(ma, i, j, lo) * (phi - lo)
    return poly + ma[i, j, 3] * es_int


@njit(cache=True, error_model="numpy")
def force_length(l_norm: float, eps: float) -> float:
    """(A6) f_fl = exp(-((l/l_opt - 1)/eps)^2)."""
    z = (l_norm - 1.0) / eps
    return math.exp(-z * z)


@njit(cache=True, error_model="numpy")
def force_velocity(v_norm: float) -> float:
    """(A7) f_fv = 0.54 atan(5.69 v/v_m + 0.51) + 0.745, clipped at 0 (MODEL.md)."""
    return max(0.54 * math.atan(5.69 * v_norm + 0.51) + 0.745, 0.0)


@njit(cache=True, error_model="numpy")
def muscle_state(i: int, phi, phid, es, es_int, mus: np.ndarray, ma: np.ndarray):
    """(A8), (A9) with MODEL.md's [resolved] sign: length [m] and velocity [m/s] of group i.

    l_i = C_i - sum_j int_0^phi_j ma_ij,  v_i = -sum_j ma_ij(phi_j) phid_j.  phi, phid, es,
    es_int: per-joint angle [rad], rate [rad/s], exp_sin and its integral (3-tuples).  Joints
    the group does not span (layout.MA_SPANS) are skipped: their terms are exactly zero.
    """
    length = mus[i, M_C]
    vel = 0.0
    for j in range(3):
        if ma[i, j, MA_SPANS] == 0.0:
            continue
        length -= moment_arm_integral(ma, i, j, phi[j], es_int[j])
        vel -= moment_arm(ma, i, j, phi[j], es[j]) * phid[j]
    return length, vel


@njit(cache=True, error_model="numpy")
def muscle_force(i: int, a_fat: float, length: float, vel: float, mus: np.ndarray, pv: np.ndarray) -> float:
    """F_i = F_max s_F a_fat f_fl f_fv >= 0 [N] (MODEL.md "Muscles" 7)."""
    f = (mus[i, M_FMAX] * pv[P_SF] * a_fat * force_length(length / mus[i, M_LOPT], mus[i, M_EPS])
         * force_velocity(vel / mus[i, M_VM]))
    return max(f, 0.0)
