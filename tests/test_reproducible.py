"""The same run gives the same bytes whatever the CPU picks at run time (docs/REPRODUCIBILITY.md).

A run is computed here, then again in subprocesses that change what a different x86-64 CPU
would change: BLAS's kernel (``OPENBLAS_CORETYPE``), numpy's SIMD dispatch
(``NPY_DISABLE_CPU_FEATURES``), the numba kernels compiled for the host CPU instead of the
project's fixed target (``FES_NUMBA_CPU=host``, its own cache: warmed by scripts/test.sh), and
glibc's libm without its FMA variants (``GLIBC_TUNABLES``): the first three must give the same
bytes; the last is the one difference the project cannot remove, bounded by NON_FMA_TOLERANCE_RAD.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproducible_run import NON_FMA_TOLERANCE_RAD, fingerprint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
WORKER = ROOT / "tests" / "reproducible_run.py"
STRATEGIES = ("open_loop", "pdmr", "chrelms")
#: numba's cache for the host-compiled kernels (scripts/test.sh fills it; else compiled here).
HOST_CACHE = Path(sys.prefix) / "numba-cache-host"


@pytest.fixture(scope="module")
def here() -> dict:
    return {s: fingerprint(s) for s in STRATEGIES}


def _elsewhere(**env: str) -> dict:
    full = {**os.environ, **env, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, str(WORKER), *STRATEGIES], env=full, capture_output=True,
                       text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.splitlines()[-1])


def _avx2_dispatched() -> bool:
    from numpy._core._multiarray_umath import __cpu_features__
    return bool(__cpu_features__.get("AVX2"))


@pytest.mark.parametrize("env", [
    {"OPENBLAS_CORETYPE": "Prescott"},              # an SSE3 BLAS kernel instead of the host's
    {"FES_NUMBA_CPU": "host", "NUMBA_CACHE_DIR": str(HOST_CACHE)},   # kernels for this CPU, not generic
], ids=["blas-kernel", "numba-host-target"])
def test_a_run_is_the_same_bytes_with_another_cpu_choice(here, env):
    there = _elsewhere(**env)
    for s in STRATEGIES:
        assert there[s]["sha256"] == here[s]["sha256"], \
            f"{s} differs under {env}: max |d angle| = {np.max(np.abs(np.subtract(there[s]['angles'], here[s]['angles'])))} rad"


def test_numpy_dispatch_changes_no_bit(here):
    if not _avx2_dispatched():
        pytest.fail("this test needs a CPU on which numpy dispatches AVX2 (x86-64-v3), to hide it")
    there = _elsewhere(NPY_DISABLE_CPU_FEATURES="X86_V3")
    assert {s: there[s]["sha256"] for s in STRATEGIES} == {s: here[s]["sha256"] for s in STRATEGIES}


def test_libm_without_fma_stays_within_the_stated_tolerance(here):
    there = _elsewhere(GLIBC_TUNABLES="glibc.cpu.hwcaps=-AVX2,-FMA,-AVX")
    worst = max(float(np.max(np.abs(np.subtract(there[s]["angles"], here[s]["angles"])))) for s in STRATEGIES)
    assert worst <= NON_FMA_TOLERANCE_RAD, f"without FMA a run moves {worst:.3g} rad"


def test_the_project_fixes_numba_target_before_anything_compiles():
    from numba.core import config
    from numba.core.registry import cpu_target
    import fes_plant_node.jit as jit
    assert (config.CPU_NAME, config.CPU_FEATURES) == (jit.CPU_NAME, jit.CPU_FEATURES) == ("generic", "")
    assert cpu_target.target_context.codegen().magic_tuple()[1:] == ("generic", "")
