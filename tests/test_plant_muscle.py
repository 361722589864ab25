"""Muscle activation/contraction curves at their defining points (A1)-(A10), Table II."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import quad, solve_ivp

from fes_plant_node import layout as L
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.muscle import (exp_sin_integral, force_length, force_velocity,
                                   frequency_activation, moment_arm, muscle_state, recruitment)
from fes_plant_node.params import MUSCLE_GROUPS, PlantParams
from fes_plant_node.passive import elastic_moments
from fes_plant_node.plant import Plant

PV, MUS, MA, GCH = L.pack(PlantParams())
NO_FORCE = PlantParams(force_scale=0.0)   # muscles run, the body stays seated


def test_recruitment_defining_points():
    assert recruitment(0.0, PV) == pytest.approx(0.0, abs=1e-12)            # a_r(0) = 0
    assert recruitment(1e6, PV) == pytest.approx(1.0, abs=1e-4)             # a_r(inf) = 1
    assert recruitment((122.0 + 487.0) / 2, PV) == pytest.approx(0.5, abs=0.01)
    assert recruitment(100.0, PV) < 0.01 and recruitment(510.0, PV) > 0.99
    ds = np.linspace(0, 800, 801)
    assert np.all(np.diff([recruitment(d, PV) for d in ds]) >= 0)


def test_frequency_activation_defining_points():
    assert frequency_activation(0.0, PV) == 0.0
    assert frequency_activation(10.0, PV) == pytest.approx(0.5)             # alpha f = 1
    assert frequency_activation(30.0, PV) == pytest.approx(0.9)


def test_force_length_and_velocity():
    assert force_length(1.0, 0.4) == 1.0
    assert force_length(1.4, 0.4) == pytest.approx(math.exp(-1))
    assert force_velocity(0.0) == pytest.approx(1.0, abs=1e-3)              # isometric
    assert force_velocity(10.0) == pytest.approx(0.745 + 0.54 * math.pi / 2, abs=0.01)
    assert force_velocity(-1.0) == 0.0                                       # clipped at 0


def test_passive_moments_worked_values():
    upright = elastic_moments((0.0, 0.0, 0.0), PV)
    assert upright == pytest.approx((4.5, 15.7, -7.1), abs=0.05)            # MODEL.md
    seated = elastic_moments((0.0, math.pi / 2, -math.pi / 2), PV)
    assert seated[0] == pytest.approx(0.35, abs=0.01)
    assert seated[2] == pytest.approx(-3.96, abs=0.01)
    # MODEL.md quotes -2.1 for the knee; (A12) as printed (with its "+ 1.0") gives -1.05:
    # MODEL.md's seated figure leaves out the constant that its upright figure (15.7) includes.
    assert seated[1] == pytest.approx(-1.05, abs=0.01)


def test_exp_sin_integral_matches_adaptive_quadrature():
    for phi in np.linspace(-1.5, 3.5, 41):
        ref = quad(lambda s: math.exp(-2 * s * s) * math.sin(s), 0.0, phi, epsabs=1e-14)[0]
        assert exp_sin_integral(phi) == pytest.approx(ref, abs=1e-12)


@settings(max_examples=80, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.2, 2.0), st.floats(-2.0, 0.4), st.integers(0, 2))
def test_length_derivative_is_minus_moment_arm(ankle, knee, hip, joint):
    """(A8)/(A9) with the [resolved] sign: dl_i/dphi_j = -ma_ij, so a muscle shortens when its
    joint turns the way its own moment turns it."""
    phi = np.array([ankle, knee, hip])
    h = 1e-6
    es = tuple(math.exp(-2 * p * p) * math.sin(p) for p in phi)
    for i in range(9):
        up, dn = phi.copy(), phi.copy()
        up[joint] += h
        dn[joint] -= h
        l_up = muscle_state(i, up, (0, 0, 0), es, tuple(exp_sin_integral(p) for p in up), MUS, MA)[0]
        l_dn = muscle_state(i, dn, (0, 0, 0), es, tuple(exp_sin_integral(p) for p in dn), MUS, MA)[0]
        arm = moment_arm(MA, i, joint, phi[joint], es[joint])
        assert (l_up - l_dn) / (2 * h) == pytest.approx(-arm, abs=1e-7)
        rate = np.zeros(3)
        rate[joint] = math.copysign(1.0, arm) if arm != 0 else 0.0
        vel = muscle_state(i, phi, rate, es, tuple(exp_sin_integral(p) for p in phi), MUS, MA)[1]
        assert vel <= 0.0, f"{MUSCLE_GROUPS[i]} lengthens while its joint moves its own way"


def test_seated_lengths_near_optimum():
    out = Plant().output()
    ratio = out.muscle_length_m / MUS[:, L.M_LOPT]
    assert np.all((ratio > 0.5) & (ratio < 1.6)), ratio


def _stimulate(plant, channel, seconds, pw=500.0, f=30.0):
    pws, frs = np.zeros(5), np.zeros(5)
    pws[channel], frs[channel] = pw, f
    for _ in range(round(seconds / 0.01)):
        out = plant.step(pws, frs, ShoulderLoad(), 0.01)
    return out


def test_fatigue_follows_A3_and_recovers_with_T_rec():
    plant = Plant(NO_FORCE)
    vasti = MUSCLE_GROUPS.index("vasti")
    out = _stimulate(plant, 1, 20.0)
    # the same ODE (A3) integrated by scipy from the plant's own activation is reproduced
    row = MUS[vasti]
    lam = 1 - 0.6 + 0.6 * 0.3 ** 2
    drive = recruitment(500.0, PV) * 0.9
    t_ca = row[L.M_TCA]

    def f(t, y):
        u = drive if t >= 0.025 else 0.0
        ca1, a, fit = y
        return [(u - ca1) / t_ca, (ca1 - a) / t_ca,
                (row[L.M_FITMIN] - fit) * a * lam / row[L.M_TFAT] + (1 - fit) * (1 - a * lam) / 30.0]
    sol = solve_ivp(f, (0, 20.0), [0, 0, 1], rtol=1e-10, atol=1e-12, max_step=0.005)
    assert out.fitness[vasti] == pytest.approx(sol.y[2, -1], abs=1e-5)
    assert out.fitness[vasti] < 0.75            # T_fat = 18 s at a lambda = 0.41: fit 0.70 at 20 s
    deficit0 = 1 - out.fitness[vasti]
    out = _stimulate(plant, 1, 30.0, pw=0.0, f=0.0)                         # rest for T_rec
    assert (1 - out.fitness[vasti]) / deficit0 == pytest.approx(math.exp(-1), rel=0.02)
    assert out.fitness[MUSCLE_GROUPS.index("iliopsoas")] == 1.0             # never stimulated


def test_delay_is_exactly_25_ms():
    plant = Plant(NO_FORCE, dt_s=0.001)         # 1 ms steps to see the delay to the step
    _stimulate(plant, 0, 0.1, pw=0.0, f=0.0)
    pws, frs = np.array([400.0, 0, 0, 0, 0]), np.array([30.0, 0, 0, 0, 0])
    glut = MUSCLE_GROUPS.index("gluteus_maximus")
    seen = []
    for _ in range(40):
        plant.step(pws, frs, ShoulderLoad(), 0.001)
        seen.append((round(plant.t_s - 0.1, 6), plant.state[L.CA1 + glut]))
    first = next(t for t, ca in seen if ca > 0)
    assert all(ca == 0.0 for t, ca in seen if t <= 0.025)
    assert first == pytest.approx(0.026)        # the first step that integrates the new input
