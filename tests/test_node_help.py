"""Every graph node's ``--help`` tells its parameters and exits 0 without starting the node."""
from __future__ import annotations

import importlib
import subprocess

import pytest

from fes_graph.main import wants_help
from fes_graph.params import ROS_STANDARD_PARAMS
from fes_launch.processes import script_argv

NODES = [("fes-plant-node", "fes_plant_node.node"), ("fes-arm-model-node", "arm_model_node.node"),
         ("fes-controller-node", "fes_controller_node.node"), ("fes-stimulator-driver", "fes_stimulator.node"),
         ("fes-imu-estimator", "fes_imu_estimator.node"), ("fes-fake-sensors", "fes_launch.fake_sensors")]


@pytest.mark.parametrize("script, module", NODES, ids=[s for s, _ in NODES])
def test_node_help_lists_every_parameter_and_starts_nothing(script, module, ros_domain):
    # --help must not create the node (a started node logs "[INFO] ... ready" on stderr); if it
    # did, it would be on the test's own domain (ros_domain sets the environment) and be killed
    out = subprocess.run(script_argv(script, module, "--help"), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {script} "), out.stdout[:200]
    params = importlib.import_module(module).PARAMETERS + ROS_STANDARD_PARAMS
    for p in params:
        assert f"\n  {p.name} (" in out.stdout, f"{p.name} missing from {script} --help"
    assert out.stderr == "" and "[INFO]" not in out.stdout


def test_help_is_only_the_programs_own_flag():
    assert wants_help(["node", "--help"]) and wants_help(["node", "-h", "--ros-args", "-p", "a:=1"])
    assert not wants_help(["node", "--ros-args", "-r", "-h:=x"])     # a ROS argument, not ours
    assert not wants_help(["node"])
