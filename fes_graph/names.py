"""Names of the graph's nodes as they appear in /diagnostics status names ("<node>: ...")."""
from __future__ import annotations

PLANT_NODE, ARM_NODE, CONTROLLER_NODE, STIMULATOR_NODE = "plant", "arm_model", "controller", "stimulator_driver"
ESTIMATOR_NODE = "imu_estimator"
