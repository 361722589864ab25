"""fes_plant_node.numba_start: the plant process loads numba's registries without scipy's
BLAS, its kernels give the same numbers, and scipy.linalg still imports afterwards."""
from __future__ import annotations

import subprocess
import sys
import textwrap


def test_plant_kernels_load_without_the_blas_probe_and_give_the_same_state():
    code = textwrap.dedent("""
        import sys
        import numpy as np
        import fes_plant_node.node                       # what the plant process imports
        from fes_plant_node.numba_start import load_cpu_target_without_blas_probe
        assert load_cpu_target_without_blas_probe() is True
        assert "scipy.linalg" not in sys.modules, "the probe imported scipy.linalg"
        assert load_cpu_target_without_blas_probe() is False        # once per process
        from fes_msgs_py.shoulder import ShoulderLoad
        from fes_plant_node.plant import Plant
        p = Plant()
        for _ in range(50):
            p.step(np.full(5, 250.0), np.full(5, 30.0), ShoulderLoad(), 0.01)
        import scipy.linalg       # still importable (a solution-cache miss has imported it already)
        print(repr(p.output().joint_angle_tuple_rad))
    """)
    hidden = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert hidden.returncode == 0, hidden.stderr[-3000:]
    plain = subprocess.run([sys.executable, "-c", textwrap.dedent("""
        import numpy as np
        import scipy.linalg
        from fes_msgs_py.shoulder import ShoulderLoad
        from fes_plant_node.plant import Plant
        p = Plant()
        for _ in range(50):
            p.step(np.full(5, 250.0), np.full(5, 30.0), ShoulderLoad(), 0.01)
        print(repr(p.output().joint_angle_tuple_rad))
    """)], capture_output=True, text=True, timeout=120)
    assert plain.returncode == 0, plain.stderr[-3000:]
    assert hidden.stdout == plain.stdout and "(" in hidden.stdout
