"""fes_plant_node.solution_cache: a cached start-up solution is bit-identical to a fresh one,
and a node's start path does not import scipy.optimize (nor, for the arm model, scipy and
numba) once cached."""
from __future__ import annotations

from dataclasses import replace
import subprocess
import sys

import numpy as np
import pytest

from arm_model_node.fuzzy import ControlPlane
from fes_controller_node.inverse import CalciumInverse
from fes_plant_node import solution_cache
from fes_plant_node.params import PlantParams, SeatParams
from fes_plant_node.plant import seated_equilibrium
from fes_plant_node.seated_pose import patient_seated_pose


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(solution_cache, "cache_dir", lambda: tmp_path)
    return tmp_path


def test_cache_dir_follows_numba_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert solution_cache.cache_dir() == tmp_path / "fes_solutions"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert solution_cache.cache_dir().parts[-3:] == ("fes_plant_node", "__pycache__", "solutions")


def test_cached_seated_equilibrium_pose_plane_and_lowpass_are_bit_identical(cache_dir):
    params = PlantParams(seat=replace(SeatParams(), seated_shank_deg=12.0))
    fresh = (seated_equilibrium(params), patient_seated_pose(params), ControlPlane(20, 200).table,
             CalciumInverse(np.array([0.05, 0.1]), 0.02, 0.01).ad)
    assert len(list(cache_dir.glob("*.npy"))) == 4
    again = (seated_equilibrium(params), patient_seated_pose(params), ControlPlane(20, 200).table,
             CalciumInverse(np.array([0.05, 0.1]), 0.02, 0.01).ad)
    assert fresh[0][0].tobytes() == again[0][0].tobytes() and fresh[0][1] == again[0][1]
    assert fresh[1] == again[1]
    assert fresh[2].tobytes() == again[2].tobytes() and fresh[3].tobytes() == again[3].tobytes()


def test_key_depends_on_name_inputs_and_sources(tmp_path):
    src = tmp_path / "code.py"
    src.write_text("a = 1\n")
    key = solution_cache.problem_key("p", [1.0, 2.0], sources=(src,))
    assert key == solution_cache.problem_key("p", np.array([1.0, 2.0]), sources=(src,))
    assert key != solution_cache.problem_key("q", [1.0, 2.0], sources=(src,))
    assert key != solution_cache.problem_key("p", [1.0, 2.0 + 1e-16 * 4], sources=(src,))
    assert key != solution_cache.problem_key("p", [1.0, 2.0])


def test_unwritable_cache_dir_only_means_no_caching(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setattr(solution_cache, "cache_dir", lambda: blocker / "below")   # no directory below a file
    assert solution_cache.cached("k", lambda: [1.0, 2.0]).tolist() == [1.0, 2.0]
    assert solution_cache.load_solution("k") is None


_ARM_START = ("from fes_plant_node.params import PlantParams\n"
              "from fes_plant_node.seated_pose import patient_seated_pose\n"
              "from arm_model_node.fuzzy import default_plane\n"
              "import arm_model_node.node\n"
              "patient_seated_pose(PlantParams()); default_plane()\n")
_PLANT_START = ("from fes_plant_node.params import PlantParams\n"
                "from fes_plant_node.plant import Plant\n"
                "import fes_plant_node.loop, fes_controller_node.inverse as inv\n"
                "Plant(PlantParams()); inv.CalciumInverse([0.05], 0.02, 0.01)\n")


@pytest.mark.parametrize("start, absent", [(_ARM_START, ("scipy", "numba")),
                                           (_PLANT_START, ("scipy.optimize",))])
def test_second_start_imports_no_scipy(start, absent):
    """Once a start has filled the cache (as the warm-up does), the next does not import them
    (numba's first kernel load imports scipy.linalg itself: the plant's and controller's cost)."""
    check = f"import sys\nprint([name for name in {absent!r} if name in sys.modules])\n"
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", start + check], check=True, capture_output=True,
                             text=True).stdout
    assert out.strip() == "[]"
