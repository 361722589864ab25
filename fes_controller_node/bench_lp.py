"""Timing benchmark of the muscle-distribution LP (``python -m fes_controller_node.bench_lp``).

Prints microseconds per solve of :func:`fes_controller_node.lp.distribute_moments` (with input
validation), of its compiled core alone, and of ``scipy.optimize.linprog(method="highs")``
solving the same problems (one feasibility-form LP, and the two LPs the lexicographic
least-violation/least-activation answer needs).  Not a test: timings depend on the machine.
"""
from __future__ import annotations

import time

import numpy as np

from fes_controller_node.lp import FEAS_RTOL, distribute_moments, _solve_core


def _problems(n_problems: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Half feasible (b = A a0, a0 in the box), half arbitrary b [N m]; some degenerate A."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n_problems):
        A = rng.normal(0.0, 50.0, (3, 5)) * (rng.random((3, 5)) < 0.7)
        if k % 5 == 0:
            A[:, rng.integers(5)] = 0.0
        if k % 7 == 0:
            A[2] = 2.0 * A[0]
        if k % 2 == 0:
            b = A @ (rng.random(5) * (rng.random(5) < 0.7))
        else:
            b = rng.normal(0.0, 100.0, 3)
        out.append((A, b))
    return out


def _per_solve_us(fn, problems, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for A, b in problems:
            fn(A, b)
        best = min(best, time.perf_counter() - t0)
    return best / len(problems) * 1e6


def bench(n_problems: int = 400, repeats: int = 5, with_scipy: bool = True,
          seed: int = 0) -> dict[str, float]:
    """Print and return µs per solve (best of ``repeats`` passes over ``n_problems``)."""
    problems = _problems(n_problems, seed)
    ones5, ones3 = np.ones(5), np.ones(3)
    distribute_moments(*problems[0])  # compile / load cache outside the timing
    res = {
        "distribute_moments_us": _per_solve_us(distribute_moments, problems, repeats),
        "core_us": _per_solve_us(lambda A, b: _solve_core(A, b, ones5, ones5, ones3, FEAS_RTOL),
                                 problems, repeats),
    }
    if with_scipy:
        from scipy.optimize import linprog

        aeq_slack = np.hstack([np.zeros((3, 5)), np.eye(3), -np.eye(3)])
        bounds = [(0.0, 1.0)] * 5 + [(0.0, None)] * 6
        c_viol = np.r_[np.zeros(5), np.ones(6)]
        c_act = np.r_[np.ones(5), np.zeros(6)]

        def one_lp(A, b):
            aeq = aeq_slack.copy()
            aeq[:, :5] = A
            return linprog(c_viol, A_eq=aeq, b_eq=b, bounds=bounds, method="highs")

        def two_lps(A, b):
            aeq = aeq_slack.copy()
            aeq[:, :5] = A
            r1 = linprog(c_viol, A_eq=aeq, b_eq=b, bounds=bounds, method="highs")
            return linprog(c_act, A_eq=aeq, b_eq=b, A_ub=c_viol[None], b_ub=[r1.fun],
                           bounds=bounds, method="highs")

        sub = problems[: max(1, n_problems // 4)]
        res["linprog_one_lp_us"] = _per_solve_us(one_lp, sub, 1)
        res["linprog_lexicographic_us"] = _per_solve_us(two_lps, sub, 1)
    for name, val in res.items():
        print(f"{name:28s} {val:10.2f} us/solve")
    return res


if __name__ == "__main__":
    bench()
