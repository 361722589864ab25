"""Worker of tests/test_reproducible.py: one in-process run per strategy, its bytes printed.

Run as ``python tests/reproducible_run.py STRATEGY ...``; prints one JSON line: strategy ->
{"sha256": digest of the trace's joint angles, shoulder position, applied pulse widths and arm
force as float64 bytes, "angles": the joint angles [rad] as a list of rows}.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from fes_controller_node.strategies import make_strategy  # noqa: E402
from fes_sim.metrics import RunArrays  # noqa: E402
from fes_sim.runner import RunConfig, run  # noqa: E402

#: The run each strategy makes: 2 s at 50 Hz (seat-off and the rise, where the LP works hardest).
CONFIG = RunConfig(duration_s=2.0, rate_hz=50.0)
FIELDS = ("joint_angle_rad", "shoulder_xy_m", "applied_pulse_width_us", "shoulder_force_y_n")


def fingerprint(strategy: str) -> dict:
    a = RunArrays.from_trace(run(make_strategy(strategy), CONFIG))
    h = hashlib.sha256()
    for name in FIELDS:
        h.update(np.ascontiguousarray(np.asarray(getattr(a, name), dtype=np.float64)).tobytes())
    return {"sha256": h.hexdigest(), "angles": np.asarray(a.joint_angle_rad).tolist()}


#: How far a run may move on a CPU without FMA, where glibc's libm takes its non-FMA variants
#: (exp, sin, cos, pow differ in the last bit): measured 8e-15 rad over 3 s with GLIBC_TUNABLES
#: hiding FMA (docs/REPRODUCIBILITY.md); the bound leaves room for longer runs.
NON_FMA_TOLERANCE_RAD = 1e-9


def host_has_fma() -> bool:
    """True on x86-64-v3 CPUs (AVX2 and FMA): there every run is the same bytes."""
    flags = set()
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            break
    return {"avx2", "fma"} <= flags


if __name__ == "__main__":
    print(json.dumps({s: fingerprint(s) for s in sys.argv[1:]}))
