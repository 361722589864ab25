"""The controller's small matrix products as loops in a fixed order: no BLAS.

numpy's ``@`` and numba's ``@`` call BLAS (scipy's OpenBLAS), whose kernel is chosen for the CPU
at run time (``OPENBLAS_CORETYPE``): a Haswell kernel fuses multiply-adds, another sums in
another order, so the same 3 x 3 product gives other last bits on another CPU (measured:
PDMR's and CHRELMS' trajectories changed with ``OPENBLAS_CORETYPE=Prescott``, the plant's,
which has no BLAS, did not).  These loops give one rounding everywhere: each sum runs from its
first term to its last, one IEEE multiply and one add per term, no fused multiply-add
(numba compiles without fast-math).  The kernels and their Python oracle both call them.
docs/REPRODUCIBILITY.md.
"""
from __future__ import annotations

import numpy as np

from fes_plant_node.jit import njit


@njit(cache=True, error_model="numpy")
def matvec(a, x):
    """a x (a: n x m, x: m), each row summed from j = 0 to m - 1."""
    n, m = a.shape
    y = np.empty(n)
    for i in range(n):
        s = a[i, 0] * x[0]
        for j in range(1, m):
            s += a[i, j] * x[j]
        y[i] = s
    return y


@njit(cache=True, error_model="numpy")
def matvec_t(a, x):
    """a^T x (a: n x m, x: n), each column summed from i = 0 to n - 1."""
    n, m = a.shape
    y = np.empty(m)
    for j in range(m):
        s = a[0, j] * x[0]
        for i in range(1, n):
            s += a[i, j] * x[i]
        y[j] = s
    return y


@njit(cache=True, error_model="numpy")
def calcium_update(ad, bd, state, a) -> None:
    """state <- ad state + bd a^T in place (ad: 2 x 2, bd: 2, state: 2 x C, a: C)."""
    for c in range(state.shape[1]):
        s0, s1 = state[0, c], state[1, c]
        state[0, c] = (ad[0, 0] * s0 + ad[0, 1] * s1) + bd[0] * a[c]
        state[1, c] = (ad[1, 0] * s0 + ad[1, 1] * s1) + bd[1] * a[c]
