"""Loading numba's CPU target without its BLAS probe: part of the plant node's start-up.

The first compiled kernel a process loads (from numba's cache, too) makes numba load its
implementation registries; one of them (``numba.np.arraymath``) probes for BLAS by importing
``scipy.linalg.cython_blas``, which imports most of ``scipy.linalg``: about 0.5 s on the 2-core
VM, of about 3 s from the plant process's start to its first /diagnostics.  The plant's kernels
use no BLAS (every product is a loop), so the plant node loads the registries with that module
hidden.  What it changes: ``numba.np.arraymath._HAVE_BLAS`` is False in that process, which
only makes a jitted ``np.convolve`` / ``np.correlate`` use a loop instead of BLAS (neither is
used here); ``scipy.linalg`` itself imports normally afterwards (a solution-cache miss needs it).
A process that has already loaded the registries, or scipy's BLAS, is left as it is.
"""
from __future__ import annotations

import sys

_BLAS_MODULE = "scipy.linalg.cython_blas"


def load_cpu_target_without_blas_probe() -> bool:
    """Load numba's CPU-target registries with scipy's BLAS hidden; True when it did (False:
    already loaded, or scipy's BLAS already imported, so the probe costs nothing)."""
    if "numba.np.arraymath" in sys.modules or _BLAS_MODULE in sys.modules:
        return False
    import fes_plant_node.jit  # noqa: F401  (the fixed CPU target first: jit.py)
    from numba.core.registry import cpu_target

    sys.modules[_BLAS_MODULE] = None        # type: ignore[assignment]  # `import` raises ImportError
    try:
        cpu_target.target_context.refresh()
    finally:
        if sys.modules.get(_BLAS_MODULE, 0) is None:
            del sys.modules[_BLAS_MODULE]
    return True
