"""Muscle-distribution linear program of the inverse dynamic model (paper Section II-D).

The paper distributes the required active joint moments over the five channels "by a linear
optimization algorithm [that] minimizes total muscle activation using a standard simplex
algorithm"; when the moments cannot be produced "the stimulation parameters are set to the
maximum values" (MODEL.md, "Inverse dynamic model").  This module solves that LP at the control
rate with a small, deterministic, tailored solver (no scipy in the loop).

Problem (channel order ``fes_msgs_py.channels.CHANNELS``, joint order ankle, knee, hip)::

    A  (3, 5) [N m]  moment_per_activation_nm: joint moment each channel produces at full
                     activation at the current state (moment arm x F_max x f_fl x f_fv)
    b  (3,)   [N m]  required_moment_nm: required active joint moments
    u  (5,)   [-]    upper_bound >= 0 (default 1): activation upper bound per channel
    c  (5,)   [-]    cost >= 0 (default 1): weight of each channel's activation
    w  (3,)   [1/(N m)] joint_weight > 0 (default 1): weight of each joint's moment violation

    stage 1:  V* = min  sum_j w_j |(A a - b)_j|   over 0 <= a <= u
    stage 2:  C* = min  sum_i c_i a_i             over those a with violation V*
    stage 3:  tie-break, lexicographically min a_4, then a_3, ..., a_0 (among stage-2 optima),
              i.e. when several channels are interchangeable the lower channel index is used.

If ``A a = b`` is attainable, V* = 0 and stage 2 is exactly the paper's "minimise total
activation subject to the moments being met".  Otherwise the result is the least-violation
solution, and among those the least total activation, so the channels that are needed saturate
at their bounds as the paper describes.  The ordering is *exact* lexicographic (no big-M, no
epsilon weighting): each stage is a simplex continuation in which only variables whose reduced
costs of all earlier stages are zero may enter, so an earlier objective is never traded for a
later one.  The stage-3 tie-break makes the optimal ``a`` unique, so the answer is a function of
the problem rather than of the pivoting path.

Method: dense bounded-variable primal simplex (Bland's smallest-index rule for entering and
leaving variables, bound flips preferred on ratio ties) on the slack-augmented problem
``[A_s, I, -I] [s; p; q] = b_s``, ``0 <= s <= 1``, ``p, q >= 0`` with ``a = u * s`` and
rows scaled by ``r_j = max(|b_j|, max_i |A_ji| u_i)`` (weights become ``w_j r_j``).  The slack
basis (``p_j`` or ``q_j`` by the sign of ``b_j``) is feasible from the start, so there is no
phase 1 and the problem is never infeasible or unbounded.  The basis inverse is refactorised
from scratch (Gauss-Jordan with partial pivoting) at the start of every stage and at the end; the
final basic values are clipped to their bounds (they can be off by rounding only), channels at
their upper bound get exactly ``u_i``, and the residual ``A a - b`` is recomputed in the
original units.  Channels with ``u_i = 0`` are fixed at 0 and take no part.  Everything runs in
one ``numba.njit(cache=True)`` function with fixed loop orders and no fastmath, so the same
input gives bit-identical output.

Tolerances (scaled problem, every quantity O(1)): pivot 1e-9, reduced cost 1e-9 (costs are
normalised to max 1 per stage), ratio ties 1e-12.  ``feasible`` means
``|(A a - b)_j| <= 1e-9 * S`` for every joint, with the problem's moment scale
``S = max_j max(|b_j|, max_i |A_ji| u_i)`` [N m].  Because the violation objective is normalised
by ``max_j w_j r_j``, a joint whose weighted scale ``w_j r_j`` is below ~1e-9 of the largest is
effectively ignored (a joint needing 1e-12 N m next to one needing 100 N m); keep joint-weight
ratios well below 1e6.
"""
from __future__ import annotations

from typing import NamedTuple

from fes_plant_node.jit import njit
import numpy as np

from fes_msgs_py.channels import CHANNELS
from fes_msgs_py.joints import JOINTS

N_CHANNELS = len(CHANNELS)
N_JOINTS = len(JOINTS)

#: Tolerance on every |(A a - b)_j| for ``feasible``, relative to the moment scale S (docstring).
FEAS_RTOL = 1e-9
_PIV_TOL = 1e-9
_DJ_TOL = 1e-9
_TIE_TOL = 1e-12
_MAX_ITER = 500

STATUS_OPTIMAL = 0
STATUS_ITERATION_LIMIT = 1
STATUS_NUMERICAL = 2
_STATUS_NAMES = {STATUS_OPTIMAL: "optimal", STATUS_ITERATION_LIMIT: "iteration_limit",
                 STATUS_NUMERICAL: "numerical_error"}


class LPResult(NamedTuple):
    """Solution of :func:`distribute_moments`.

    activation: (5,) channel activations [-], ``0 <= a_i <= u_i`` exactly (channel order
        ``CHANNELS``); saturated channels are exactly ``u_i``.
    residual_nm: (3,) ``A a - b`` [N m] (ankle, knee, hip), recomputed in the original units.
    feasible: ``A a = b`` met within ``FEAS_RTOL`` relative to the problem's moment scale.
    status: ``"optimal"``; ``"iteration_limit"`` or ``"numerical_error"`` should not occur
        (the returned point is then the simplex's current vertex, within bounds).
    violation: ``sum_j w_j |residual_j|`` (weighted by ``joint_weight``).
    total_activation: ``sum_i c_i a_i`` (weighted by ``cost``).
    iterations: simplex iterations (pivots plus bound flips) over all stages.
    """

    activation: np.ndarray
    residual_nm: np.ndarray
    feasible: bool
    status: str
    violation: float
    total_activation: float
    iterations: int


@njit(cache=True)
def _refactor(Mat, basis, upper, nonbasic_at_upper, bs, m, ntot, T, xb_out):
    """T = B^-1 Mat, xb = B^-1 (bs - sum_{j at upper} Mat_j U_j).  Returns False if singular."""
    # augmented [B | I] Gauss-Jordan, partial pivoting (fixed, deterministic order)
    G = np.zeros((m, 2 * m))
    for r in range(m):
        for k in range(m):
            G[r, k] = Mat[r, basis[k]]
        G[r, m + r] = 1.0
    for k in range(m):
        piv = k
        best = abs(G[k, k])
        for r in range(k + 1, m):
            if abs(G[r, k]) > best:
                best = abs(G[r, k])
                piv = r
        if best < 1e-13:
            return False
        if piv != k:
            for cidx in range(2 * m):
                tmp = G[k, cidx]
                G[k, cidx] = G[piv, cidx]
                G[piv, cidx] = tmp
        inv = 1.0 / G[k, k]
        for cidx in range(2 * m):
            G[k, cidx] *= inv
        for r in range(m):
            if r != k:
                f = G[r, k]
                if f != 0.0:
                    for cidx in range(2 * m):
                        G[r, cidx] -= f * G[k, cidx]
    rhs = bs.copy()
    for j in range(ntot):
        if nonbasic_at_upper[j]:
            for r in range(m):
                rhs[r] -= Mat[r, j] * upper[j]
    for r in range(m):
        acc = 0.0
        for k in range(m):
            acc += G[r, m + k] * rhs[k]
        xb_out[r] = acc
        for j in range(ntot):
            acc = 0.0
            for k in range(m):
                acc += G[r, m + k] * Mat[k, j]
            T[r, j] = acc
    return True


@njit(cache=True)
def _solve_core(A, b, u, c, w, feas_rtol):
    """Lexicographic bounded simplex; see module docstring.

    Returns (a, resid, feasible, violation, total_activation, status, iterations).
    """
    m = A.shape[0]
    n = A.shape[1]
    a_out = np.zeros(n)
    resid = np.empty(m)

    # active channels (u_i > 0), in channel order
    chan = np.empty(n, dtype=np.int64)
    na = 0
    for i in range(n):
        if u[i] > 0.0:
            chan[na] = i
            na += 1

    # row scales r_j = max(|b_j|, max_i |A_ji| u_i)
    rs = np.empty(m)
    for j in range(m):
        s = abs(b[j])
        for i in range(n):
            v = abs(A[j, i]) * u[i]
            if v > s:
                s = v
        rs[j] = s if s > 0.0 else 1.0

    # variables: s_0..s_{na-1} (channels), p_0..p_{m-1}, q_0..q_{m-1}
    ntot = na + 2 * m
    Mat = np.zeros((m, ntot))
    upper = np.full(ntot, np.inf)
    bs = np.empty(m)
    for j in range(m):
        bs[j] = b[j] / rs[j]
        for k in range(na):
            Mat[j, k] = A[j, chan[k]] * u[chan[k]] / rs[j]
        Mat[j, na + j] = 1.0
        Mat[j, na + m + j] = -1.0
    for k in range(na):
        upper[k] = 1.0

    # objectives: 0 violation, 1 cost, 2.. tie-break (highest channel index first)
    K = 2 + na
    C = np.zeros((K, ntot))
    cmax = 0.0
    for j in range(m):
        v = w[j] * rs[j]
        C[0, na + j] = v
        C[0, na + m + j] = v
        if v > cmax:
            cmax = v
    for j in range(2 * m):
        C[0, na + j] /= cmax
    cmax = 0.0
    for k in range(na):
        v = c[chan[k]] * u[chan[k]]
        C[1, k] = v
        if v > cmax:
            cmax = v
    if cmax > 0.0:
        for k in range(na):
            C[1, k] /= cmax
    for t in range(na):
        C[2 + t, na - 1 - t] = 1.0

    # initial slack basis: p_j if b_j >= 0 else q_j; channels at lower bound 0
    basis = np.empty(m, dtype=np.int64)
    isbasic = np.zeros(ntot, dtype=np.bool_)
    atup = np.zeros(ntot, dtype=np.bool_)
    x = np.zeros(ntot)
    for j in range(m):
        if bs[j] >= 0.0:
            basis[j] = na + j
        else:
            basis[j] = na + m + j
        isbasic[basis[j]] = True

    T = np.empty((m, ntot))
    xb = np.empty(m)
    D = np.empty((K, ntot))
    status = 0
    iters = 0

    dirty = True  # basis changed since the last refactorisation
    for stage in range(K):
        if dirty:
            if not _refactor(Mat, basis, upper, atup, bs, m, ntot, T, xb):
                status = 2
                break
            dirty = False
            for r in range(m):
                x[basis[r]] = xb[r]
            # reduced costs of every objective from scratch: D = C - C_B T
            for k in range(K):
                for j in range(ntot):
                    acc = C[k, j]
                    for r in range(m):
                        acc -= C[k, basis[r]] * T[r, j]
                    D[k, j] = acc
                for r in range(m):
                    D[k, basis[r]] = 0.0
        while True:
            # entering: smallest index with improving reduced cost, zero in earlier stages
            e = -1
            dirn = 0.0
            for j in range(ntot):
                if isbasic[j]:
                    continue
                ok = True
                for k in range(stage):
                    if abs(D[k, j]) > _DJ_TOL:
                        ok = False
                        break
                if not ok:
                    continue
                dj = D[stage, j]
                if atup[j]:
                    if dj > _DJ_TOL:
                        e = j
                        dirn = -1.0
                        break
                elif dj < -_DJ_TOL:
                    e = j
                    dirn = 1.0
                    break
            if e < 0:
                break
            if iters >= _MAX_ITER:
                status = 1
                break
            iters += 1
            # ratio test; ties -> smallest variable index (Bland)
            tmin = np.inf
            rleave = -1
            for r in range(m):
                delta = -dirn * T[r, e]
                bv = basis[r]
                if delta < -_PIV_TOL:
                    lim = x[bv] / (-delta)
                elif delta > _PIV_TOL and upper[bv] < np.inf:
                    lim = (upper[bv] - x[bv]) / delta
                else:
                    continue
                if lim < 0.0:
                    lim = 0.0
                if rleave < 0 or lim < tmin - _TIE_TOL:
                    tmin = lim
                    rleave = r
                elif lim <= tmin + _TIE_TOL and bv < basis[rleave]:
                    tmin = min(tmin, lim)
                    rleave = r
            tflip = upper[e]
            if tflip <= tmin + _TIE_TOL:
                # bound flip (strictly improving, no basis change)
                if tflip == np.inf:
                    status = 2
                    break
                for r in range(m):
                    x[basis[r]] -= dirn * T[r, e] * tflip
                if dirn > 0.0:
                    x[e] = upper[e]
                    atup[e] = True
                else:
                    x[e] = 0.0
                    atup[e] = False
                continue
            # pivot on (rleave, e)
            dirty = True
            t = tmin
            for r in range(m):
                x[basis[r]] -= dirn * T[r, e] * t
            x[e] += dirn * t
            lv = basis[rleave]
            if -dirn * T[rleave, e] < 0.0:
                x[lv] = 0.0
                atup[lv] = False
            else:
                x[lv] = upper[lv]
                atup[lv] = True
            atup[e] = False
            isbasic[lv] = False
            isbasic[e] = True
            basis[rleave] = e
            inv = 1.0 / T[rleave, e]
            for j in range(ntot):
                T[rleave, j] *= inv
            for r in range(m):
                if r != rleave:
                    f = T[r, e]
                    if f != 0.0:
                        for j in range(ntot):
                            T[r, j] -= f * T[rleave, j]
                    T[r, e] = 0.0
            T[rleave, e] = 1.0
            for k in range(K):
                f = D[k, e]
                if f != 0.0:
                    for j in range(ntot):
                        D[k, j] -= f * T[rleave, j]
                D[k, e] = 0.0
        if status != 0:
            break

    # final basic values from a fresh factorisation, clipped to bounds (rounding only)
    if status != 2 and _refactor(Mat, basis, upper, atup, bs, m, ntot, T, xb):
        for r in range(m):
            x[basis[r]] = xb[r]
    for k in range(na):
        i = chan[k]
        if atup[k] and not isbasic[k]:
            a_out[i] = u[i]
        else:
            v = x[k]
            if v <= 0.0:
                a_out[i] = 0.0
            elif v >= 1.0:
                a_out[i] = u[i]
            else:
                a_out[i] = v * u[i]
                if a_out[i] > u[i]:
                    a_out[i] = u[i]
    # feasible: every |residual_j| <= feas_rtol * max_j r_j (the problem's moment scale)
    scale = 0.0
    for j in range(m):
        s = abs(b[j])
        for i in range(n):
            v = abs(A[j, i]) * u[i]
            if v > s:
                s = v
        if s > scale:
            scale = s
    feasible = True
    violation = 0.0
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[j, i] * a_out[i]
        resid[j] = acc - b[j]
        violation += w[j] * abs(resid[j])
        if abs(resid[j]) > feas_rtol * scale:
            feasible = False
    total = 0.0
    for i in range(n):
        total += c[i] * a_out[i]
    return a_out, resid, feasible, violation, total, status, iters


@njit(cache=True)
def _check(A, b, u, c, w):
    """First offending entry: (code, flat index) with code 0 ok, 1 A, 2 b, 3 u, 4 c, 5 w."""
    for j in range(A.shape[0]):
        for i in range(A.shape[1]):
            if not np.isfinite(A[j, i]):
                return 1, j * A.shape[1] + i
    for j in range(b.shape[0]):
        if not np.isfinite(b[j]):
            return 2, j
    for i in range(u.shape[0]):
        if not (np.isfinite(u[i]) and u[i] >= 0.0):
            return 3, i
    for i in range(c.shape[0]):
        if not (np.isfinite(c[i]) and c[i] >= 0.0):
            return 4, i
    for j in range(w.shape[0]):
        if not (np.isfinite(w[j]) and w[j] > 0.0):
            return 5, j
    return 0, 0


_ONES_C = np.ones(N_CHANNELS)
_ONES_J = np.ones(N_JOINTS)
_FIELDS = {1: ("moment_per_activation_nm", "finite"), 2: ("required_moment_nm", "finite"),
           3: ("upper_bound", "finite and >= 0"), 4: ("cost", "finite and >= 0"),
           5: ("joint_weight", "finite and > 0")}


def _as_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}: {value!r}")
    return arr


def distribute_moments(moment_per_activation_nm, required_moment_nm, upper_bound=None,
                       cost=None, joint_weight=None) -> LPResult:
    """Distribute required active joint moments over the five channels (Section II-D LP).

    moment_per_activation_nm: (3, 5) [N m] joint moment (rows ankle, knee, hip; positive in the
        joint-angle directions of ``fes_msgs_py.joints``) of each channel at activation 1.
    required_moment_nm: (3,) [N m] required active joint moments (ankle already COP-truncated,
        (A14), by the caller).
    upper_bound: (5,) [-] activation upper bound per channel, >= 0 (default 1; MODEL.md
        "activations in [0, 1]").
    cost: (5,) [-] weights of the total activation ``sum c_i a_i``, >= 0 (default 1).
    joint_weight: (3,) [1/(N m)] weights of the L1 moment violation, > 0 (default 1).

    Returns :class:`LPResult`.  Raises ``ValueError`` naming the field for a wrong shape, a
    non-finite entry, a negative bound or cost, or a non-positive joint weight.
    """
    A = _as_array("moment_per_activation_nm", moment_per_activation_nm, (N_JOINTS, N_CHANNELS))
    b = _as_array("required_moment_nm", required_moment_nm, (N_JOINTS,))
    u = _ONES_C if upper_bound is None else _as_array("upper_bound", upper_bound, (N_CHANNELS,))
    c = _ONES_C if cost is None else _as_array("cost", cost, (N_CHANNELS,))
    w = _ONES_J if joint_weight is None else _as_array("joint_weight", joint_weight, (N_JOINTS,))
    code, idx = _check(A, b, u, c, w)
    if code:
        name, need = _FIELDS[code]
        arr = (A, b, u, c, w)[code - 1]
        where = tuple(int(k) for k in np.unravel_index(idx, arr.shape))
        raise ValueError(f"{name} must be {need}; entry {where} is {float(arr.flat[idx])!r}")
    a, resid, feasible, violation, total, status, iters = _solve_core(A, b, u, c, w, FEAS_RTOL)
    return LPResult(a, resid, feasible, _STATUS_NAMES[status], violation, total, iters)
