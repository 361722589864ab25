"""The patient's seated pose: the plant's seated equilibrium (``Plant`` start state)."""
from __future__ import annotations

from dataclasses import astuple
from typing import TYPE_CHECKING

from fes_msgs_py.seated import SeatedPose
from fes_plant_node import layout as L, solution_cache
from fes_plant_node.params import PlantParams

if TYPE_CHECKING:
    from fes_plant_node.plant import Plant


def seated_pose(plant: Plant) -> SeatedPose:
    """The seated pose of a plant at its start state, with its own segment lengths."""
    out = plant.output()
    seg = plant.params.segments
    return SeatedPose(float(out.hip_m[0]), float(out.hip_m[1]), float(out.theta_rad[2]), seg.shoulder_m,
                      seg.length_m[0] + seg.length_m[1] + seg.shoulder_m)


def _solved_pose(params: PlantParams) -> tuple[float, ...]:
    from fes_plant_node.plant import Plant    # here: a cached pose needs no kernels (numba's imports)
    return astuple(seated_pose(Plant(params)))


def patient_seated_pose(params: PlantParams) -> SeatedPose:
    """The seated pose of the patient ``params`` (its seated equilibrium; solution_cache)."""
    key = solution_cache.problem_key("seated_pose", *L.pack(params), [params.seated_theta1_rad])
    return SeatedPose(*(float(v) for v in solution_cache.cached(key, lambda: _solved_pose(params))))
