"""Flat-array layout of the plant's parameters and state, for the compiled kernels.

The kernels (numba) take plain float64 arrays; this module is the single place that maps the
frozen dataclasses of `params.py` onto them, by the index constants below.

State vector x (N_STATE = 33):
    x[0:3]   theta  absolute segment angles (shank, thigh, HAT) [rad]
    x[3:6]   omega  their rates [rad/s]
    x[6:15]  calcium stage 1 per muscle group [-]
    x[15:24] calcium stage 2 = non-fatigued activation a per group [-]
    x[24:33] fitness per group [-]
"""
from __future__ import annotations

import numpy as np

from .params import GROUP_CHANNEL, N_MUSCLES, PlantParams

TH, OM, CA1, CA2, FIT = 0, 3, 6, 15, 24
N_STATE = 33

# --- scalar parameter vector indices --------------------------------------------------------
(P_L1, P_L2, P_LSH, P_D1, P_D2, P_D3, P_M1, P_M2, P_M3, P_I1, P_I2, P_I3, P_G,
 P_KA, P_KK, P_KH, P_ELA,
 P_SEAT_ON, P_SEAT_Y, P_SEAT_KY, P_SEAT_KX, P_SEAT_EXP, P_SEAT_C, P_SEAT_CG, P_SEAT_MU,
 P_DTHR, P_DSAT, P_KTHR, P_KSAT, P_RC1, P_RC2, P_ALPHA, P_BETA, P_TREC, P_SF,
 P_HEEL, P_TOES, P_HANKLE, P_MUGR) = range(39)
N_P = 39

# --- muscle table columns -------------------------------------------------------------------
M_TCA, M_TFAT, M_FITMIN, M_FMAX, M_LOPT, M_C, M_EPS, M_VM = range(8)

# --- moment-arm table ma[group, joint, :]: (p2, p1, p0, q) of (A10), then the hold angle
# phi_lo [rad] below which the moment arm is held at its value at phi_lo (-inf: no hold;
# PlantParams.hip_moment_arm_hold_deg for the hip), then MA_SPANS: 1 when group i spans joint
# j (some coefficient non-zero), 0 when its arm there is 0 at every angle, so the kernels skip
# it (the same bits: a zero arm adds exactly nothing; tests/test_plant_tick.py) --------------
MA_HOLD = 4
MA_SPANS = 5
MA_COLUMNS = 6


def recruitment_constants(d_thr: float, d_sat: float, k_thr: float, k_sat: float) -> tuple[float, float]:
    """c1, c2 of (A1) from a_r(0) = 0 and a_r(d -> inf) = 1.

    For d -> inf, (d - d0) arctan(k (d - d0)) -> (d - d0) pi/2 - 1/k, so the bracket of (A1)
    tends to (d_sat - d_thr) pi/2 - 1/k_thr + 1/k_sat.
    """
    at_zero = d_thr * np.arctan(k_thr * d_thr) - d_sat * np.arctan(k_sat * d_sat)
    at_inf = (d_sat - d_thr) * np.pi / 2 - 1.0 / k_thr + 1.0 / k_sat
    c1 = 1.0 / (at_inf - at_zero)
    return float(c1), float(-c1 * at_zero)


def pack(p: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pv, muscles[9, 8], moment_arms[9, 3, MA_COLUMNS], group_channel[9]) for the kernels."""
    s, a, seat, foot = p.segments, p.activation, p.seat, p.foot
    pv = np.zeros(N_P)
    pv[[P_L1, P_L2]] = s.length_m[:2]
    pv[P_LSH] = s.shoulder_m
    pv[[P_D1, P_D2, P_D3]] = s.com_m
    pv[[P_M1, P_M2, P_M3]] = s.mass_kg
    pv[[P_I1, P_I2, P_I3]] = s.inertia_kgm2
    pv[P_G] = s.gravity_m_s2
    pv[[P_KA, P_KK, P_KH]] = p.passive.damping_nms_rad
    pv[P_ELA] = p.passive.elastic_scale
    pv[P_SEAT_ON] = 1.0 if seat.enabled else 0.0
    pv[P_SEAT_Y], pv[P_SEAT_KY], pv[P_SEAT_KX] = p.seat_height_m, seat.k_y_n, seat.k_x_n
    pv[P_SEAT_EXP], pv[P_SEAT_C], pv[P_SEAT_CG] = seat.exponent_per_m, seat.damping_ns_m, seat.damping_growth_per_m
    pv[P_SEAT_MU] = seat.mu
    pv[P_DTHR], pv[P_DSAT] = a.d_thr_us, a.d_sat_us
    pv[P_KTHR], pv[P_KSAT] = a.kappa_thr_per_us, a.kappa_sat_per_us
    pv[P_RC1], pv[P_RC2] = recruitment_constants(a.d_thr_us, a.d_sat_us, a.kappa_thr_per_us, a.kappa_sat_per_us)
    pv[P_ALPHA], pv[P_BETA], pv[P_TREC] = a.alpha_s, a.beta, a.t_rec_s
    pv[P_SF] = p.force_scale
    pv[P_HEEL], pv[P_TOES], pv[P_HANKLE], pv[P_MUGR] = foot.heel_m, foot.toes_m, foot.ankle_height_m, foot.mu_ground
    mus = np.array([[m.t_ca_s, m.t_fat_s, m.fit_min, m.f_max_n, m.l_opt_m, m.c_m, m.epsilon, m.v_max_m_s]
                    for m in p.muscles], dtype=np.float64)
    ma = np.full((N_MUSCLES, 3, MA_COLUMNS), -np.inf)
    ma[:, :, :MA_HOLD] = np.array(p.moment_arms, dtype=np.float64).reshape(N_MUSCLES, 3, MA_HOLD)
    if p.hip_moment_arm_hold_deg is not None:
        ma[:, 2, MA_HOLD] = np.radians(p.hip_moment_arm_hold_deg)
    ma[:, :, MA_SPANS] = np.any(ma[:, :, :MA_HOLD] != 0.0, axis=2)
    return pv, mus, ma, np.array(GROUP_CHANNEL, dtype=np.int64)


# --- auxiliary output vector (filled by dynamics.rhs / dynamics.outputs) -------------------
AUX_A = 0          # non-fatigued activation a per group [-]
AUX_AFAT = 9       # fatigued activation a * fit per group [-]
AUX_LEN = 18       # muscle length [m]
AUX_VEL = 27       # muscle velocity [m/s], < 0 shortening
AUX_F = 36         # muscle force [N]
AUX_MACT = 45      # active joint moments (ankle, knee, hip) [N m]
AUX_MELA = 48      # passive elastic joint moments [N m]
AUX_MVIS = 51      # passive viscous joint moments [N m]
AUX_SEAT = 54      # seat force on the hip (x, y) [N]
AUX_PEN = 56       # seat penetration y_seat - y_hip [m] (> 0 in contact)
AUX_CONTACT = 57   # 1 in seat contact
AUX_SLIDE = 58     # 1 while the hip slides on the seat
AUX_ANCHOR = 59    # seat anchor x the friction limit asks for [m]
AUX_THDD = 60      # segment angular accelerations [rad/s^2]
AUX_GRF = 63       # ground reaction on the foot (x, y) [N]
AUX_COP = 65       # centre of pressure x from the ankle [m] (NaN without vertical load)
AUX_ROLL_OK = 66   # 1 when the COP lies under the foot (A14)
AUX_SLIP_OK = 67   # 1 when |F_gr^x| <= mu_gr F_gr^y (A15)
N_AUX = 68
