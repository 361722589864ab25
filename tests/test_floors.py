"""Every arrow points down: no upward import, no package or module cycle, no ROS below the ROS layer."""
from __future__ import annotations

from pathlib import Path

from floors import LAYERS, layer_of, modules, violations

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fes_msgs_py", "fes_plant_node", "arm_model_node", "fes_stimulator", "fes_controller_node",
            "fes_imu_estimator", "fes_sim", "fes_graph", "fes_launch", "bags", "scripts")


def test_the_tree_keeps_its_floors():
    assert violations(ROOT, PACKAGES) == []


def test_every_module_has_a_layer():
    assert [m for m in modules(ROOT, PACKAGES) if layer_of(m) is None] == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        f = tmp_path / name
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


def test_an_upward_import_fails(tmp_path):
    root = _tree(tmp_path, {"fes_msgs_py/__init__.py": "", "fes_msgs_py/joints.py": "from fes_sim import runner\n",
                            "fes_sim/__init__.py": "", "fes_sim/runner.py": "X = 1\n"})
    assert "upward import: fes_msgs_py.joints (vocabulary) imports fes_sim.runner (simulation)" in \
        violations(root, ("fes_msgs_py", "fes_sim"))
    (root / "fes_msgs_py/joints.py").write_text("X = 2\n")
    assert violations(root, ("fes_msgs_py", "fes_sim")) == []


def test_ros_reachable_through_a_function_level_import_fails(tmp_path):
    root = _tree(tmp_path, {"fes_sim/__init__.py": "", "fes_sim/a.py": "def f():\n    from fes_sim import b\n",
                            "fes_sim/b.py": "import sensor_msgs.msg\n"})
    found = violations(root, ("fes_sim",))
    assert "ROS reachable from ROS-free fes_sim.a: sensor_msgs.msg <- fes_sim.b <- fes_sim.a" in found
    assert "ROS reachable from ROS-free fes_sim.b: sensor_msgs.msg <- fes_sim.b" in found


def test_a_package_cycle_fails(tmp_path):
    root = _tree(tmp_path, {"fes_plant_node/__init__.py": "", "fes_plant_node/node.py": "import fes_graph.main\n",
                            "fes_graph/__init__.py": "", "fes_graph/main.py": "from fes_plant_node import params\n",
                            "fes_plant_node/params.py": ""})
    assert "package cycle: fes_graph -> fes_plant_node -> fes_graph" in violations(root, ("fes_plant_node", "fes_graph"))


def test_a_module_cycle_through_a_function_level_import_fails(tmp_path):
    root = _tree(tmp_path, {"fes_sim/__init__.py": "", "fes_sim/study.py": "from fes_sim import sweep\n",
                            "fes_sim/sweep.py": "def run():\n    from fes_sim.study import run_case\n"})
    assert violations(root, ("fes_sim",)) == ["module cycle: fes_sim.study <-> fes_sim.sweep"]
    (root / "fes_sim/sweep.py").write_text("def run():\n    from fes_sim.cases import run_case\n")
    assert violations(root, ("fes_sim",)) == []


def test_layers_are_listed_bottom_up():
    names = [n for n, _ in LAYERS]
    assert names.index("vocabulary") < names.index("cores") < names.index("simulation") < names.index("ros")
