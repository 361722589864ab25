"""The physiological patient (issue 9): feet placed back, (A10) held within its fit, the new
metrics on trajectories whose answers are known, and the rule of the pose sweep."""
from __future__ import annotations

from dataclasses import replace
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from fes_controller_node.inverse import InverseParams, MuscleModel
from fes_plant_node import layout as L
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.muscle import exp_sin_integral, moment_arm, moment_arm_integral, muscle_state
from fes_plant_node.params import MUSCLE_GROUPS, PlantParams, SeatParams
from fes_plant_node.plant import Plant
from fes_msgs_py.joints import joint_from_segment, segment_from_joint
from fes_plant_node.com import body_com_m
from fes_sim.metrics import RunArrays, compute_metrics
from fes_sim import pose_sweep

BASE = PlantParams()
EDGE = math.radians(BASE.hip_moment_arm_hold_deg)
HIP_GROUPS = [i for i in range(9) if any(BASE.moment_arms[i][2])]


def _plant_with_shank(deg: float) -> PlantParams:
    return BASE.with_(seat=replace(BASE.seat, seated_shank_deg=deg))


# ---- seated pose with the shank inclined forward ----------------------------------------------

@pytest.mark.parametrize("shank_deg", [10.0, 15.0, 20.0])
def test_seated_equilibrium_with_inclined_shank_is_static(shank_deg):
    params = _plant_with_shank(shank_deg)
    plant = Plant(params)
    out = plant.output()
    assert out.theta_rad[0] == pytest.approx(math.radians(shank_deg), abs=1e-15)
    assert np.abs(out.theta_ddot_rad_s2).max() < 1e-8
    assert params.seat_height_m == pytest.approx(0.45 * math.cos(math.radians(shank_deg)))
    assert 0.010 < out.seat_penetration_m < 0.020                  # MODEL.md: about 1.5 cm
    assert out.seat_contact and not out.hip_sliding
    weight = 9.81 * sum(params.segments.mass_kg)
    assert out.seat_force_n[1] + out.ground_reaction_n[1] == pytest.approx(weight, rel=1e-9)
    for _ in range(50):                                              # and it stays there
        out = plant.step(np.zeros(5), np.zeros(5), ShoulderLoad(), 0.01)
    assert np.abs(out.theta_rad - plant.output().theta_rad).max() == 0.0
    assert np.abs(out.theta_rad - Plant(params).output().theta_rad).max() < 1e-6


def test_default_patient_sits_with_feet_back():
    out = Plant().output()
    phi = np.degrees(out.joint_angle_rad)
    assert phi[0] == pytest.approx(-20.0)                 # ankle dorsiflexed: knee ahead of ankle
    assert 105.0 < phi[1] < 115.0 and -95.0 < phi[2] < -85.0
    assert out.knee_m[0] > 0.1 and out.hip_m[0] > -0.40


@pytest.mark.parametrize("bad", [-5.0, 31.0, math.nan])
def test_seated_shank_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="seated_shank_deg"):
        SeatParams(seated_shank_deg=bad)


@pytest.mark.parametrize("bad", [-80.0, -140.0, math.inf])
def test_hip_hold_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="hip_moment_arm_hold_deg"):
        PlantParams(hip_moment_arm_hold_deg=bad)


# ---- (A10) within its fit ---------------------------------------------------------------------

def _tables(params: PlantParams):
    _, mus, ma, _ = L.pack(params)
    return mus, ma


MUS, MA = _tables(BASE)
_, MA_FREE = _tables(PlantParams(hip_moment_arm_hold_deg=None))


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.6, -1.4))
def test_hip_moment_arm_held_below_the_edge_and_continuous(phi):
    for i in HIP_GROUPS:
        held = moment_arm(MA, i, 2, phi, 0.0)
        free = moment_arm(MA_FREE, i, 2, phi, 0.0)
        edge = moment_arm(MA_FREE, i, 2, EDGE, 0.0)
        assert held == (edge if phi < EDGE else free)
        # the length integral: continuous at the edge, its slope the held arm below it
        if phi < EDGE:
            expected = moment_arm_integral(MA_FREE, i, 2, EDGE, 0.0) + edge * (phi - EDGE)
            assert moment_arm_integral(MA, i, 2, phi, 0.0) == pytest.approx(expected, abs=1e-15)
        else:
            assert moment_arm_integral(MA, i, 2, phi, 0.0) == moment_arm_integral(MA_FREE, i, 2, phi, 0.0)


def test_hip_hold_is_continuous_in_moment_arm_and_length_at_the_edge():
    h = 1e-9
    for i in HIP_GROUPS:
        left, right = moment_arm(MA, i, 2, EDGE - h, 0.0), moment_arm(MA, i, 2, EDGE + h, 0.0)
        assert left == pytest.approx(right, abs=1e-10)
        l_left = moment_arm_integral(MA, i, 2, EDGE - h, 0.0)
        l_right = moment_arm_integral(MA, i, 2, EDGE + h, 0.0)
        assert l_left == pytest.approx(l_right, abs=1e-10)
        # length derivative is minus the held moment arm below the edge (A8/A9)
        phi = np.array([0.0, 1.9, EDGE - 0.3])
        d = 1e-6
        up, dn = phi.copy(), phi.copy()
        up[2] += d
        dn[2] -= d
        es = tuple(math.exp(-2 * p * p) * math.sin(p) for p in phi)
        l_up = muscle_state(i, up, (0, 0, 0), es, tuple(exp_sin_integral(p) for p in up), MUS, MA)[0]
        l_dn = muscle_state(i, dn, (0, 0, 0), es, tuple(exp_sin_integral(p) for p in dn), MUS, MA)[0]
        assert (l_up - l_dn) / (2 * d) == pytest.approx(-moment_arm(MA, i, 2, EDGE, 0.0), abs=1e-8)


def test_hip_extensors_keep_their_sign_where_the_polynomials_flip():
    """Beyond -134.5 deg the printed gluteus polynomial turns flexor; the held one does not."""
    glut = MUSCLE_GROUPS.index("gluteus_maximus")
    phi = math.radians(-140.0)
    assert moment_arm(MA_FREE, glut, 2, phi, 0.0) < 0.0 < moment_arm(MA, glut, 2, phi, 0.0)


def test_inverse_model_uses_the_same_hold():
    phi, phid = (0.26, 1.85, math.radians(-138.0)), (0.0, 0.0, 0.0)
    held = MuscleModel(BASE, InverseParams()).moment_matrix(phi, phid)
    free = MuscleModel(PlantParams(hip_moment_arm_hold_deg=None), InverseParams()).moment_matrix(phi, phid)
    gluteal = 0                                    # channel order: gluteal first
    assert held[2, gluteal] > 0.0 > free[2, gluteal]


# ---- new metrics on constructed trajectories ----------------------------------------------

def _run(knee_deg, *, com_x=None, t_end=5.0, seat_off_s=1.0, upright_s=3.0) -> RunArrays:
    """A stand-up whose every answer is known: seat until seat_off_s, hip rising linearly to
    upright by upright_s, shoulder at upright from upright_s; ankle 0 -> -20 deg ramp; hip
    -100 deg seated -> 0 at upright; knee as given."""
    t = np.round(np.arange(0.0, t_end, 0.01), 10)
    n = t.size
    upright_hip, chain = 0.95, (0.45, 0.50, 0.50)
    frac = np.clip((t - seat_off_s) / (upright_s - seat_off_s), 0.0, 1.0)
    hip_y = 0.45 + frac * (upright_hip - 0.45)
    shoulder = np.stack([np.where(frac < 1.0, -0.3, 0.0), hip_y + 0.5], axis=1)
    ankle = np.radians(-20.0 * frac)
    hip = np.radians(-100.0 * (1 - frac))
    phi = np.stack([ankle, np.radians(knee_deg(t)), hip], axis=1)
    seat = np.where(t < seat_off_s, 200.0, 0.0)
    return RunArrays(t_s=t, joint_angle_rad=phi, hip_y_m=hip_y, upright_hip_y_m=upright_hip,
                     seat_force_y_n=seat, ground_force_y_n=np.full(n, 300.0), shoulder_force_y_n=np.zeros(n),
                     shoulder_xy_m=shoulder, desired_xy_m=shoulder, cop_ok=np.ones(n, bool),
                     half_body_weight_n=365.0, wall_s=0.0, chain_m=chain, foot_m=(0.05, 0.15),
                     com_x_m=np.full(n, 0.0) if com_x is None else com_x(t))


def _buckle_then_sway(t):
    """90 deg until 1 s, extend to 5 deg at 2 s, buckle to 20 deg at 2.3 s, extend to 0 at 2.8
    s; from 3.5 s a +-3 deg sway (6 deg peak to peak)."""
    knee = np.interp(t, [0.0, 1.0, 2.0, 2.3, 2.8, 5.0], [90.0, 90.0, 5.0, 20.0, 0.0, 0.0])
    return knee + np.where(t >= 3.5, 3.0 * np.sin(2 * np.pi * (t - 3.5)), 0.0)


def test_buckle_while_rising_is_told_from_standing_sway():
    m = compute_metrics(_run(_buckle_then_sway), "constructed")
    assert m["seat_off_s"] == 1.0 and m["upright_reached_s"] == pytest.approx(3.0)
    assert m["knee_buckle_rising_deg"] == pytest.approx(15.0, abs=1e-9)
    assert m["knee_buckle_rising_s"] == pytest.approx(2.3)
    assert m["standing_sway_deg"] == pytest.approx(6.0, abs=0.01)   # the knee's +-3 deg, from 3 s
    assert m["ankle_range_deg"] == pytest.approx({"min": -20.0, "max": 0.0})
    assert m["hip_flexion_max_deg"] == pytest.approx(100.0)


def test_sway_alone_is_not_a_rising_buckle():
    sway_only = lambda t: np.interp(t, [0.0, 1.0, 2.8], [90.0, 90.0, 0.0]) + np.where(  # noqa: E731
        t >= 3.5, 3.0 * np.sin(2 * np.pi * (t - 3.5)), 0.0)
    m = compute_metrics(_run(sway_only), "constructed")
    assert m["knee_buckle_rising_deg"] == 0.0 and m["knee_buckle_rising_s"] is None
    assert m["knee_buckle_deg"] == pytest.approx(6.0, abs=0.01)     # the old whole-run figure counts sway
    assert m["standing_sway_deg"] == pytest.approx(6.0, abs=0.01)


def test_com_behind_heel_counts_only_after_seat_off():
    com = lambda t: np.where(t < 1.0, -0.40, np.interp(t, [1.0, 1.5, 2.5], [-0.05, -0.13, 0.02]))  # noqa: E731
    m = compute_metrics(_run(lambda t: np.full_like(t, 0.0), com_x=com), "constructed")
    assert m["com_behind_heel_max_m"] == pytest.approx(0.08)        # -0.05 heel - (-0.13)
    never = compute_metrics(_run(lambda t: np.zeros_like(t), com_x=lambda t: np.full_like(t, 0.03)), "c")
    assert never["com_behind_heel_max_m"] == 0.0


def test_never_upright_has_no_sway_and_rises_to_the_end():
    late = lambda t: _buckle_then_sway(t) + np.interp(t, [0.0, 4.0, 4.3, 5.0], [0.0, 0.0, 25.0, 25.0])  # noqa: E731
    upright = compute_metrics(_run(late), "constructed")
    assert upright["knee_buckle_rising_deg"] == pytest.approx(15.0)   # 4.3 s is standing: not counted
    never = compute_metrics(_run(late, upright_s=9.0), "constructed")
    assert never["upright_reached_s"] is None and never["standing_sway_deg"] is None
    assert never["knee_buckle_rising_deg"] > 25.0                     # the window runs to the end
    assert never["knee_buckle_rising_s"] > 4.0


def test_body_com_of_known_poses():
    seg = BASE.segments
    upright = body_com_m(np.zeros((1, 3)), seg)[0]
    masses, com, lengths = np.array(seg.mass_kg), np.array(seg.com_m), seg.length_m
    heights = np.array([com[0], lengths[0] + com[1], lengths[0] + lengths[1] + com[2]])
    assert upright == pytest.approx((0.0, float(masses @ heights / masses.sum())))
    phi = np.array([[0.1, 0.5, -0.3], [-0.2, 1.2, -1.4]])
    th = segment_from_joint(phi)
    assert np.allclose(-th[:, 0], phi[:, 0]) and np.allclose(th[:, 0] - th[:, 1], phi[:, 1])
    assert np.allclose(th[:, 1] - th[:, 2], phi[:, 2])
    assert np.array_equal(joint_from_segment(th), phi)
    assert np.array_equal(segment_from_joint(phi[0]), th[0])          # one row or many


# ---- the pose sweep's rule ----------------------------------------------------------------

def _row(shank, lean, x_vel, trunk_vel, met, hip_flexion=(120.0, 124.0), arm_only_knee=35.0, rise=1.4):
    point = {"seated_shank_deg": shank, "lean_deg": lean, "x_velocity_norm_m_s": x_vel,
             "trunk_velocity_norm_rad_s": trunk_vel, "rise_duration_s": rise}
    pdmr = {"hip_flexion_max_deg": hip_flexion[0]}
    none = {"hip_flexion_max_deg": hip_flexion[1], "stood_up": True, "final_angles_deg": {"knee": arm_only_knee}}
    return {"point": point, "admissible": pose_sweep.admissible(pdmr, none), "met": met}


def test_sweep_rule_judges_the_achieved_hip_flexion_then_most_targets_then_the_earlier_defaults():
    rows = [_row(20.0, 35.0, 0.3, 1.0, 8, hip_flexion=(132.0, 136.0)),   # most targets, flexion achieved 136: out
            _row(15.0, 25.0, 0.1, 1.0, 7, arm_only_knee=12.0),            # arm-only stands too straight: out
            _row(15.0, 25.0, 0.1, 0.5, 7), _row(20.0, 25.0, 0.15, 1.0, 7), _row(20.0, 25.0, 0.3, 1.0, 6),
            _row(20.0, 25.0, 0.15, 1.0, 7, rise=2.0)]
    assert [r["admissible"] for r in rows] == [False, False, True, True, True, True]
    assert pose_sweep.choose(rows) is rows[3]            # 7 targets, nearest (15, 35, 0.30, 1.0, 1.4 s)
    with pytest.raises(ValueError):
        pose_sweep.choose(rows[:2])


def test_sweep_grid_stays_within_the_documented_ranges_and_the_defaults_are_its_choice():
    grid = pose_sweep.points()
    assert len(grid) == np.prod([len(v) for v in pose_sweep.GRID.values()])
    assert all(10.0 <= p["seated_shank_deg"] <= 20.0 and 25.0 <= p["lean_deg"] <= 40.0
               and 0.10 <= p["x_velocity_norm_m_s"] <= 0.30 and 0.5 <= p["trunk_velocity_norm_rad_s"] <= 1.0
               and 1.4 <= p["rise_duration_s"] <= 2.0 for p in grid)
    from arm_model_node.arm import ArmParams
    from arm_model_node.reference import ReferenceParams
    chosen = {"seated_shank_deg": 20.0, "lean_deg": 25.0, "x_velocity_norm_m_s": 0.15,
              "trunk_velocity_norm_rad_s": 1.0, "rise_duration_s": 1.7}           # docs/POSE.md
    assert chosen in grid
    defaults = pose_sweep.case_for(chosen, "pdmr")
    ref, arm = ReferenceParams(), ArmParams()
    assert defaults["reference"]["rise_end_s"] == pytest.approx(ref.rise_end_s)
    assert defaults["reference"]["trunk_return_start_s"] == pytest.approx(ref.trunk_return_start_s)
    assert defaults["reference"]["trunk_return_end_s"] == pytest.approx(ref.trunk_return_end_s)
    assert math.radians(defaults["reference"]["lean_deg"]) == pytest.approx(ref.lean_angle_rad)
    assert defaults["seated_shank_deg"] == SeatParams().seated_shank_deg
    assert defaults["arm"] == {"x_velocity_norm_m_s": arm.x_velocity_norm_m_s,
                               "trunk_velocity_norm_rad_s": arm.trunk_velocity_norm_rad_s}
