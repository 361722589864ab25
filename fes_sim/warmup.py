"""`python -m fes_sim.warmup`: compile every numba kernel once, into the on-disk cache.

numba compiles on first use and caches the machine code in `__pycache__` beside each module
(`cache=True`).  On a fresh checkout the first node process that needs a kernel would pay the
compile (tens of seconds on 2 cores) while the graph waits for it; `scripts/setup.sh` runs this
once instead, so every node, test and study after it loads the cache.  It also fills
``fes_plant_node.solution_cache`` with the default patient's start-up solutions (seated
equilibrium and pose, the PDMR low-pass, the fuzzy plane), so no node imports scipy to start.
Idempotent: with a warm cache it only loads (about 2 s).  Prints the wall time it took.
"""
from __future__ import annotations

import sys
import time

import numpy as np


def warm_up_all() -> float:
    """Run the plant one tick, ask every registered strategy once, run the compiled closed loop
    (``fes_sim.loop_kernel``) a few ticks and solve the arm model's seated pose and fuzzy plane
    (``fes_plant_node.solution_cache``); returns wall seconds."""
    from arm_model_node.fuzzy import default_plane
    from fes_controller_node.strategies import make_strategy, strategy_names, warm_up
    from fes_msgs_py.shoulder import ShoulderLoad
    from fes_plant_node.params import PlantParams
    from fes_plant_node.plant import Plant
    from fes_plant_node.seated_pose import patient_seated_pose
    from fes_sim.runner import RunConfig, run

    start = time.perf_counter()
    Plant().step(np.full(5, 300.0), np.full(5, 30.0), ShoulderLoad(0.0, 100.0, 0.0), 0.01)
    for name in strategy_names():
        warm_up(name, plant_params=PlantParams())
    patient_seated_pose(PlantParams())
    default_plane()
    run(make_strategy("pdmr"), RunConfig(0.03))
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    if argv if argv is not None else sys.argv[1:]:
        print("usage: python -m fes_sim.warmup  (no arguments; see the module docstring)", file=sys.stderr)
        return 2
    print(f"fes warm-up: compiled kernels ready in {warm_up_all():.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
