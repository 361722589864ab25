"""Muscle-distribution LP (fes_controller_node.lp) against scipy's HiGHS and its own contract."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from fes_controller_node.lp import FEAS_RTOL, LPResult, distribute_moments

SETTINGS = settings(max_examples=250, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------- problem generator

# magnitudes kept >= 1e-2 (or exactly 0): HiGHS's own 1e-7 tolerances cannot referee smaller
_mag = st.floats(1e-2, 200.0)
_entry = st.one_of(st.just(0.0), _mag, _mag.map(lambda x: -x),
                   st.integers(-3, 3).map(lambda k: 40.0 * k))  # integers: ties, degeneracy
_bound = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.05, 1.5))
_frac = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.01, 1.0))


@st.composite
def problems(draw, feasible: bool):
    A = np.array(draw(st.lists(_entry, min_size=15, max_size=15))).reshape(3, 5)
    kind = draw(st.sampled_from(["none", "zero_col", "dup_col", "neg_col", "dep_row", "zero_row",
                                 "all_zero"]))
    i, k = draw(st.integers(0, 4)), draw(st.integers(0, 4))
    j, l = draw(st.integers(0, 2)), draw(st.integers(0, 2))
    if kind == "zero_col":
        A[:, i] = 0.0
    elif kind == "dup_col":
        A[:, i] = A[:, k]
    elif kind == "neg_col":
        A[:, i] = -A[:, k]
    elif kind == "dep_row":
        A[j] = draw(st.sampled_from([-2.0, 0.5, 1.0])) * A[l]
    elif kind == "zero_row":  # a joint no channel reaches
        A[j] = 0.0
    elif kind == "all_zero":
        A[:] = 0.0
    u = np.array(draw(st.lists(_bound, min_size=5, max_size=5)))
    if feasible:
        b = A @ (u * np.array(draw(st.lists(_frac, min_size=5, max_size=5))))
    else:
        b = np.array(draw(st.lists(st.one_of(st.just(0.0), _mag, _mag.map(lambda x: -x),
                                             st.integers(-4, 4).map(lambda q: 50.0 * q)),
                                   min_size=3, max_size=3)))
    c = np.array(draw(st.one_of(st.just([1.0] * 5), st.lists(
        st.one_of(st.just(0.0), st.floats(0.1, 2.0)), min_size=5, max_size=5))))
    w = np.array(draw(st.one_of(st.just([1.0] * 3), st.lists(st.floats(0.1, 10.0),
                                                             min_size=3, max_size=3))))
    return A, b, u, c, w


def _scale(A, b, u):
    return max(1.0, float(np.abs(b).max()), float((np.abs(A) * u).max()))


def _reference(A, b, u, c, w):
    """Lexicographic reference with HiGHS: (min violation V*, min activation C* given V*).

    Stage 2 runs on the optimal face of stage 1, found from stage 1's duals (complementary
    slackness: with any optimal dual, x is optimal iff every variable with a nonzero reduced
    cost sits at the bound that sign demands).  Constraining ``violation <= V* + eps`` instead
    lets HiGHS trade eps of violation for up to (activation/violation exchange rate) * eps of
    activation, which on ill-conditioned A exceeds any usable tolerance.
    """
    aeq = np.hstack([A, np.eye(3), -np.eye(3)])
    bounds = [(0.0, float(ui)) for ui in u] + [(0.0, None)] * 6
    c_viol = np.r_[np.zeros(5), w, w]
    tight = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
    r1 = linprog(c_viol, A_eq=aeq, b_eq=b, bounds=bounds, method="highs", options=tight)
    assert r1.status == 0, r1.message
    reduced = c_viol - aeq.T @ r1.eqlin.marginals
    face = [(lo, lo) if d > 1e-8 else (hi, hi) if d < -1e-8 else (lo, hi)
            for d, (lo, hi) in zip(reduced, bounds)]
    r2 = linprog(np.r_[c, np.zeros(6)], A_eq=aeq, b_eq=b, bounds=face, method="highs",
                 options=tight)
    assert r2.status == 0, r2.message
    return r1.fun, r2.fun


def _check_contract(res: LPResult, A, b, u, c, w):
    a = res.activation
    assert res.status == "optimal"
    assert a.shape == (5,) and res.residual_nm.shape == (3,)
    assert np.all(a >= 0.0) and np.all(a <= u)  # exactly, no tolerance
    assert np.array_equal(res.residual_nm, A @ a - b) or np.allclose(
        res.residual_nm, A @ a - b, rtol=0, atol=1e-12 * _scale(A, b, u))
    assert res.violation == pytest.approx(float(w @ np.abs(res.residual_nm)), rel=1e-12, abs=1e-12)
    assert res.total_activation == pytest.approx(float(c @ a), rel=1e-12, abs=1e-12)


# ---------------------------------------------------------------- agreement with HiGHS

@SETTINGS
@given(problems(feasible=True))
def test_feasible_problems_meet_moments_and_match_linprog(prob):
    A, b, u, c, w = prob
    res = distribute_moments(A, b, u, c, w)
    _check_contract(res, A, b, u, c, w)
    assert res.feasible
    moment_scale = max(float(np.abs(b).max()), float((np.abs(A) * u).max()))
    assert np.all(np.abs(res.residual_nm) <= FEAS_RTOL * moment_scale)
    ref = linprog(c, A_eq=A, b_eq=b, bounds=[(0.0, float(ui)) for ui in u], method="highs")
    assert ref.status == 0, ref.message
    assert res.total_activation == pytest.approx(ref.fun, rel=1e-6, abs=1e-7)


#: Found by hypothesis (2026-12-16): an exchange rate of 0.5 activation for 1.2e-7 N m of
#: violation (column 2's 1.6e-2 beside column 1's 124).
_TRADE = (np.array([[0.0, -124.0, -1.5625e-2, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0, 1.0],
                    [0.0, -1.171875e-2, 0.0, 0.0, 6.0]]),
          np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.5, 0.0, 1.0]), np.ones(5), np.ones(3))


@SETTINGS
@given(problems(feasible=False))
@example(_TRADE)
def test_general_problems_match_lexicographic_linprog(prob):
    """Lexicographic optimum to within the violation tolerance: the violation matches HiGHS's
    V*; the activation matches its C*, except that it may be lower when the violation paid
    for it (still within the tolerance) - on an ill-conditioned A the exact second stage can
    cost orders of magnitude more activation for a violation below any usable tolerance (see
    _reference).  More activation than C* is never accepted."""
    A, b, u, c, w = prob
    res = distribute_moments(A, b, u, c, w)
    _check_contract(res, A, b, u, c, w)
    v_ref, c_ref = _reference(A, b, u, c, w)
    s = _scale(A, b, u)
    assert res.violation == pytest.approx(v_ref, rel=1e-7, abs=1e-7 * s * w.max())
    if res.violation - v_ref > 1e-12 * s * w.max():            # traded within the tolerance
        assert res.total_activation <= c_ref * (1 + 1e-5) + 1e-6
    else:
        assert res.total_activation == pytest.approx(c_ref, rel=1e-5, abs=1e-6)
    if v_ref > 1e-6 * s * w.max():
        assert not res.feasible
    if res.feasible:
        assert v_ref <= 1e-6 * s * w.max()


# ---------------------------------------------------------------- determinism, invariances

def _bytes(res: LPResult) -> bytes:
    return res.activation.tobytes() + res.residual_nm.tobytes() + repr(res[2:]).encode()


@settings(max_examples=100, deadline=None)
@given(problems(feasible=False))
def test_same_input_gives_bit_identical_output(prob):
    A, b, u, c, w = prob
    first = distribute_moments(A, b, u, c, w)
    distribute_moments(np.ones((3, 5)), -b, None, None, None)  # no state carried over
    second = distribute_moments(np.asfortranarray(A.copy()), list(b), u.copy(), c, w)
    assert _bytes(first) == _bytes(second)


@settings(max_examples=100, deadline=None)
@given(problems(feasible=False), st.sampled_from([2.0 ** -10, 0.5, 4.0, 2.0 ** 12]),
       st.sampled_from([0.25, 1.0, 8.0]), st.sampled_from([0.125, 1.0, 2.0]))
def test_power_of_two_rescaling_leaves_activations_bit_identical(prob, k_moment, k_cost, k_w):
    """Scaling moments, costs, or joint weights by a power of two cannot change the answer."""
    A, b, u, c, w = prob
    ref = distribute_moments(A, b, u, c, w)
    res = distribute_moments(k_moment * A, k_moment * b, u, k_cost * c, k_w * w)
    assert res.activation.tobytes() == ref.activation.tobytes()
    assert np.array_equal(res.residual_nm, k_moment * ref.residual_nm)


# ---------------------------------------------------------------- ties and saturation

def test_identical_channels_prefer_lower_index():
    A = np.zeros((3, 5))
    A[1, 1] = A[1, 3] = 100.0  # two identical knee extensors
    res = distribute_moments(A, [0.0, 60.0, 0.0])
    assert res.activation.tolist() == [0.0, 0.6, 0.0, 0.0, 0.0]
    res = distribute_moments(A, [0.0, 150.0, 0.0])  # the lower one saturates first
    assert res.activation.tolist() == [0.0, 1.0, 0.0, 0.5, 0.0]


@SETTINGS
@given(problems(feasible=False), st.integers(0, 4), st.integers(0, 4))
def test_duplicate_channel_used_only_when_lower_duplicate_saturated(prob, i, k):
    A, b, u, c, w = prob
    lo, hi = min(i, k), max(i, k)
    if lo == hi:
        return
    A[:, hi] = A[:, lo]
    u[hi] = u[lo]
    c[hi] = c[lo]
    res = distribute_moments(A, b, u, c, w)
    if res.activation[hi] > 0.0:
        assert res.activation[lo] == u[lo]


def test_unreachable_moment_saturates_the_needed_channel():
    """Paper II-D: if the moments cannot be produced the stimulation is set to maximum."""
    A = np.array([[0.0, 0.0, 0.0, -80.0, 30.0],       # ankle
                  [0.0, 120.0, -60.0, -10.0, 0.0],    # knee (+ flexion; quadriceps extends)
                  [90.0, -20.0, 50.0, 0.0, 0.0]])     # hip
    b = np.array([0.0, 400.0, 0.0])  # more knee moment than any channel combination gives
    res = distribute_moments(A, b)
    assert not res.feasible and res.status == "optimal"
    assert res.activation[1] == 1.0
    assert res.activation[2] == 0.0 and res.activation[3] == 0.0


def test_joint_no_channel_reaches_still_meets_the_others():
    A = np.array([[0.0] * 5, [0.0, 120.0, -60.0, 0.0, 0.0], [90.0, -20.0, 50.0, 0.0, 0.0]])
    b = np.array([25.0, 30.0, 40.0])
    res = distribute_moments(A, b)
    assert not res.feasible
    assert res.residual_nm[0] == -25.0
    assert np.allclose(res.residual_nm[1:], 0.0, atol=1e-12)


def test_zero_matrix_and_zero_bounds():
    res = distribute_moments(np.zeros((3, 5)), [1.0, -2.0, 3.0])
    assert res.activation.tolist() == [0.0] * 5
    assert res.residual_nm.tolist() == [-1.0, 2.0, -3.0] and not res.feasible
    assert distribute_moments(np.zeros((3, 5)), np.zeros(3)).feasible
    A = np.full((3, 5), 10.0)
    res = distribute_moments(A, [10.0, 10.0, 10.0], upper_bound=[0.0, 0.0, 0.5, 0.0, 0.0])
    assert res.activation.tolist() == [0.0, 0.0, 0.5, 0.0, 0.0] and not res.feasible


def test_joint_weights_decide_which_joint_is_met():
    A = np.zeros((3, 5))
    A[1, 0] = 100.0   # one channel drives knee and hip in opposite directions
    A[2, 0] = -100.0
    b = np.array([0.0, 100.0, 100.0])
    knee = distribute_moments(A, b, joint_weight=[1.0, 2.0, 1.0])
    hip = distribute_moments(A, b, joint_weight=[1.0, 1.0, 2.0])
    assert knee.activation[0] == 1.0 and knee.residual_nm[1] == 0.0
    assert hip.activation[0] == 0.0 and hip.residual_nm[2] == -100.0


def test_minimises_weighted_activation_when_feasible():
    A = np.zeros((3, 5))
    A[1, 1], A[1, 2] = 100.0, 50.0
    res = distribute_moments(A, [0.0, 50.0, 0.0], cost=[1.0, 3.0, 1.0, 1.0, 1.0])
    assert res.activation.tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]  # 1.0 < 3 * 0.5
    res = distribute_moments(A, [0.0, 50.0, 0.0])
    assert res.activation.tolist() == [0.0, 0.5, 0.0, 0.0, 0.0]


def test_tie_between_optimal_vertices_is_resolved_towards_lower_channels():
    """Two optimal vertices (violation 50 N m, activation 1): the one without channel 2."""
    A = np.array([[-100.0, 100.0, 50.0, 100.0, 100.0],
                  [-100.0, -100.0, 50.0, 100.0, 50.0],
                  [100.0, 0.0, 100.0, -100.0, -100.0]])
    res = distribute_moments(A, [-100.0, -50.0, 100.0])
    assert res.violation == 50.0 and res.total_activation == 1.0
    assert res.activation.tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]


_grid = st.integers(-2, 2).map(lambda k: 50.0 * k)


@settings(max_examples=150, deadline=None)
@given(st.lists(_grid, min_size=15, max_size=15), st.lists(_grid, min_size=3, max_size=3),
       st.lists(st.sampled_from([0.0, 0.5, 1.0]), min_size=5, max_size=5))
def test_activation_is_the_lexicographic_optimum(a_entries, b_entries, u_entries):
    """On grid problems (many ties) the answer equals HiGHS run stage by stage: violation,
    activation, then min a_4, a_3, ..., a_0 -- so it does not depend on the pivoting path."""
    A, b, u = np.array(a_entries).reshape(3, 5), np.array(b_entries), np.array(u_entries)
    res = distribute_moments(A, b, u)
    aeq = np.hstack([A, np.eye(3), -np.eye(3)])
    bounds = [(0.0, float(ui)) for ui in u] + [(0.0, None)] * 6
    objectives = [np.r_[np.zeros(5), np.ones(6)], np.r_[np.ones(5), np.zeros(6)]]
    objectives += [np.eye(11)[i] for i in (4, 3, 2, 1, 0)]
    a_ub, b_ub = np.zeros((0, 11)), np.zeros(0)
    for obj in objectives:
        r = linprog(obj, A_eq=aeq, b_eq=b, A_ub=a_ub if len(b_ub) else None,
                    b_ub=b_ub if len(b_ub) else None, bounds=bounds, method="highs",
                    options={"presolve": False})  # presolve misjudges the chain as infeasible
        assert r.status == 0, r.message
        a_ub, b_ub = np.vstack([a_ub, obj]), np.r_[b_ub, r.fun + 1e-9]
    assert np.allclose(res.activation, r.x[:5], rtol=0.0, atol=1e-6)


# ---------------------------------------------------------------- validation

GOOD = dict(moment_per_activation_nm=np.ones((3, 5)), required_moment_nm=np.zeros(3))


@pytest.mark.parametrize("field, value", [
    ("moment_per_activation_nm", np.ones((5, 3))),
    ("moment_per_activation_nm", np.ones(15)),
    ("required_moment_nm", np.zeros(5)),
    ("required_moment_nm", [0.0, np.nan, 0.0]),
    ("moment_per_activation_nm", np.where(np.eye(3, 5) > 0, np.inf, 1.0)),
    ("upper_bound", [1.0, 1.0, -0.1, 1.0, 1.0]),
    ("upper_bound", [1.0, 1.0, np.inf, 1.0, 1.0]),
    ("upper_bound", np.ones(4)),
    ("cost", [1.0, -1.0, 1.0, 1.0, 1.0]),
    ("cost", [1.0, np.nan, 1.0, 1.0, 1.0]),
    ("joint_weight", [1.0, 0.0, 1.0]),
    ("joint_weight", [1.0, 1.0]),
])
def test_bad_input_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        distribute_moments(**{**GOOD, field: value})


# ---------------------------------------------------------------- benchmark (not timed)

def test_benchmark_runs(capsys):
    from fes_controller_node.bench_lp import bench

    res = bench(n_problems=20, repeats=1, with_scipy=False)
    assert res["distribute_moments_us"] > 0.0
    assert "us/solve" in capsys.readouterr().out
