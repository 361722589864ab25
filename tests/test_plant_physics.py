"""Physics checks of the direct dynamic model (Appendix I; MODEL.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fes_plant_node import layout as L
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.params import PassiveParams, PlantParams, SeatParams
from fes_plant_node.plant import Plant
from fes_plant_node.segments import inertia_coefficients, mass_matrix

ZERO = np.zeros(5)
CONSERVATIVE = PlantParams(force_scale=0.0, passive=PassiveParams(damping_nms_rad=(0, 0, 0), elastic_scale=0.0),
                           seat=SeatParams(enabled=False))


def energy(plant: Plant) -> float:
    """Kinetic + potential energy [J] of the segment chain (ankle at y = 0)."""
    pv = plant._pv
    a, b = np.zeros((3, 3)), np.zeros(3)
    inertia_coefficients(pv, a, b)
    th, om = plant.state[0:3], plant.state[3:6]
    mm = np.zeros((3, 3))
    mass_matrix(th, a, mm)
    return 0.5 * om @ mm @ om + pv[L.P_G] * float(b @ np.cos(th))


def test_energy_conserved_without_muscles_damping_and_seat():
    # a test of the right-hand side: RK4 at 1 ms keeps the integration error below the bound on
    # this free swing (segments at > 3 rad/s; the default rk3 at 2.5 ms drifts 1.9e-4 here, while
    # standing up it is within the convergence study's bounds, docs/INTEGRATOR.md)
    plant = Plant(CONSERVATIVE, initial_theta_rad=(0.2, -0.4, 0.6), dt_s=0.001, scheme="rk4")
    e0 = energy(plant)
    energies = []
    for _ in range(200):                      # 2 s of free triple-pendulum motion
        plant.step(ZERO, ZERO, ShoulderLoad(), 0.01)
        energies.append(energy(plant))
    assert np.abs(plant.state[3:6]).max() > 3.0, "the chain hardly moved: a weak test"
    drift = max(abs(e - e0) for e in energies)
    # scale: the potential energy swing between this pose and hanging straight down
    swing = abs(e0 - energy(Plant(CONSERVATIVE, initial_theta_rad=(math.pi, math.pi, math.pi))))
    print(f"relative energy drift over 2 s: {drift / swing:.2e}")
    assert drift / swing < 1e-5, f"relative energy drift {drift / swing:.2e}"


def test_seated_pose_is_static_equilibrium_without_spike():
    plant = Plant()
    out0 = plant.output()
    assert 0.010 < out0.seat_penetration_m < 0.020        # MODEL.md: about 1.5 cm
    assert abs(out0.theta_ddot_rad_s2).max() < 1e-8
    seat_y = []
    for _ in range(100):
        out = plant.step(ZERO, ZERO, ShoulderLoad(), 0.01)
        seat_y.append(out.seat_force_n[1])
    assert np.abs(out.theta_rad - out0.theta_rad).max() < 1e-6
    assert max(abs(f - out0.seat_force_n[1]) for f in seat_y) < 1e-3 * out0.seat_force_n[1]


def test_seated_vertical_balance():
    """Seat + ground carry the body weight of the half body at rest."""
    out = Plant().output()
    weight = 9.81 * (3.5 + 10.0 + 23.7)
    assert out.seat_force_n[1] + out.ground_reaction_n[1] == pytest.approx(weight, rel=1e-9)
    assert out.seat_force_n[0] + out.ground_reaction_n[0] == pytest.approx(0.0, abs=1e-8)


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.floats(-3.0, 3.0)] * 3))
def test_mass_matrix_spd_and_equals_jacobian_derivation(theta):
    pv = L.pack(PlantParams())[0]
    a, b = np.zeros((3, 3)), np.zeros(3)
    inertia_coefficients(pv, a, b)
    th = np.array(theta)
    mm = np.zeros((3, 3))
    mass_matrix(th, a, mm)
    assert np.allclose(mm, mm.T)
    assert np.linalg.eigvalsh(mm).min() > 0
    # independent: M = sum_i m_i Jc_i^T Jc_i + diag(I), Jc by central finite differences
    l1, l2 = pv[L.P_L1], pv[L.P_L2]
    d = pv[[L.P_D1, L.P_D2, L.P_D3]]
    m = pv[[L.P_M1, L.P_M2, L.P_M3]]
    inertia = pv[[L.P_I1, L.P_I2, L.P_I3]]

    def coms(t):
        u = np.stack([np.sin(t), np.cos(t)], axis=1)
        return np.array([d[0] * u[0], l1 * u[0] + d[1] * u[1], l1 * u[0] + l2 * u[1] + d[2] * u[2]])

    h = 1e-6
    jac = np.zeros((3, 2, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        jac[:, :, k] = (coms(th + e) - coms(th - e)) / (2 * h)
    reference = sum(m[i] * jac[i].T @ jac[i] for i in range(3)) + np.diag(inertia)
    assert np.allclose(mm, reference, atol=1e-7)


def test_seat_force_and_hip_slide_vanish_together_at_lift_off():
    plant = Plant(dt_s=0.001)
    lifted, history = None, []
    for k in range(1500):                      # 1 ms ticks to see the last contact steps
        # the arms lift and pull forward, the moment keeps the trunk upright
        out = plant.step(ZERO, ZERO, ShoulderLoad(60.0, 380.0, -1000.0 * plant.output().theta_rad[2]), 0.001)
        fx, fy = out.seat_force_n
        history.append((fx, fy, out.hip_sliding))
        assert abs(fx) <= 1.0 * fy + 1e-9              # friction cone mu_ch = 1 while in contact
        if not out.seat_contact and lifted is None:
            lifted = k
    assert lifted is not None, "the body never left the seat"
    assert any(s for _, _, s in history[:lifted]), "the hip never slid before lift-off"
    fx, fy, sliding = history[lifted]
    assert fx == 0.0 and fy == 0.0 and not sliding
    # just before lift-off both components are small together
    fx_b, fy_b, _ = history[lifted - 1]
    assert abs(fx_b) <= fy_b


def test_same_inputs_same_bytes():
    def run():
        plant = Plant()
        outs = []
        for k in range(60):
            pw = np.array([200.0, 300.0 + k, 0.0, 250.0, 150.0])
            o = plant.step(pw, np.full(5, 30.0), ShoulderLoad(10.0, 200.0, 1.0), 0.01)
            outs.append(o.state.tobytes() + o.aux.tobytes())
        return b"".join(outs)
    assert run() == run()
