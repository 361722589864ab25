"""numba, compiled for one fixed CPU target: the same kernels, and so the same bytes, on any x86-64.

numba compiles for the host CPU unless told otherwise (``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES``,
read when numba is imported).  The project fixes the target here, not the user: every module
with a kernel takes ``njit`` from this module, which sets the target before numba compiles or
loads anything.  Target: LLVM's ``generic`` x86-64 (SSE2, no AVX, no FMA), so a kernel compiled
anywhere runs anywhere, and numba's on-disk cache (keyed by the target) is valid on every x86-64.

What "the same result" means (docs/REPRODUCIBILITY.md, measured there): a run gives the same bytes
on every x86-64 CPU that has FMA (x86-64-v3: every CPU of the project's machines), with the pinned
wheels and the image's glibc.  The kernels' own arithmetic is IEEE without fast-math, so the
target changes no bit (measured: host-compiled and generic-compiled runs are bit-identical); the
controller's matrix products are loops (``fes_controller_node.small_linalg``), not BLAS, whose
kernels differ by CPU; transcendental functions are glibc's libm, which picks its FMA variants at
run time, so a CPU without FMA differs in the last bits (bounded in the docs and the tests).

``FES_NUMBA_CPU=host`` compiles for the host CPU instead: for the test that compares the two
targets (``tests/test_reproducible.py``), with its own ``NUMBA_CACHE_DIR``; not a user setting.
"""
from __future__ import annotations

import os

#: The CPU target every kernel is compiled for (LLVM CPU name, and its feature string).
CPU_NAME = "generic"
CPU_FEATURES = ""


def _fix_target() -> None:
    """Set numba's target before it builds its codegen; refuse one already built for another."""
    host = os.environ.get("FES_NUMBA_CPU") == "host"
    for name, value in (("NUMBA_CPU_NAME", CPU_NAME), ("NUMBA_CPU_FEATURES", CPU_FEATURES)):
        if host:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    from numba.core import config
    config.reload_config()
    from numba.core.registry import cpu_target
    if "target_context" in cpu_target.__dict__:       # numba compiled or loaded something already
        features = cpu_target.target_context.codegen()._tm_features
        if not host and features != CPU_FEATURES:
            raise RuntimeError(f"numba's codegen was built for the host CPU ({features[:40]}...) before "
                               "fes_plant_node.jit fixed the target: import a kernel module before "
                               "compiling anything else with numba")


_fix_target()

from numba import njit  # noqa: E402  (after the target is fixed)

__all__ = ["njit", "CPU_NAME", "CPU_FEATURES"]
