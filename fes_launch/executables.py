"""Where a program of the graph is found: as ``ros2 run PACKAGE EXECUTABLE`` finds it, else in the venv.

A program has two names, one per install route (``docs/WORKSPACE.md``):

* the pip route (``scripts/setup.sh``): the console script of ``pyproject.toml``'s
  ``[project.scripts]`` in ``<venv>/bin/`` (``fes-plant-node``);
* the colcon route (``colcon build``): the executable ``lib/<package>/<executable>`` of the ROS
  package that owns its module, found through the ament index (``get_package_prefix``), as
  ``ros2 run`` does.  The package is the module's top-level package; the executable is the
  console script's name except for the nodes, which take ROS names (:data:`ROS_EXECUTABLES`).

:func:`program_argv` prefers the colcon install when the package is on ``AMENT_PREFIX_PATH``
(a sourced ``install/setup.sh``), then the venv's console script, then ``python -m module``.
``ros/<package>/setup.py`` is generated from the same tables (``scripts/ros_workspace.py``).
"""
from __future__ import annotations

import os
from pathlib import Path

from fes_launch.processes import script_argv

#: pip console script -> its ROS executable name (every other program keeps its script name).
ROS_EXECUTABLES = {
    "fes-plant-node": "fes_plant_node",
    "fes-arm-model-node": "arm_model_node",
    "fes-controller-node": "fes_controller_node",
    "fes-stimulator-driver": "fes_stimulator_driver",
    "fes-imu-estimator": "fes_imu_estimator",
}


def ros_executable(script: str) -> str:
    """The name under ``lib/<package>/`` of the program the pip route calls ``script``."""
    return ROS_EXECUTABLES.get(script, script)


def package_of(module: str) -> str:
    """The ROS package that owns a module: its top-level package (``fes_plant_node.node`` -> ``fes_plant_node``)."""
    return module.split(".", 1)[0]


def installed_executable(package: str, executable: str) -> Path | None:
    """``<prefix>/lib/<package>/<executable>`` of the package's prefix in the ament index
    (``AMENT_PREFIX_PATH``), as ``ros2 run`` resolves it; None if the package is not registered
    there or the file is not an executable."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix  # ROS's own lookup
    try:
        prefix = get_package_prefix(package)
    except (PackageNotFoundError, OSError):      # not registered; AMENT_PREFIX_PATH unset (OSError)
        return None
    path = Path(prefix) / "lib" / package / executable
    return path if path.is_file() and os.access(path, os.X_OK) else None


def program_argv(script: str, module: str, *args: str) -> list[str]:
    """argv of a program: its colcon-installed executable if the ament index has it, else the
    venv's console script ``script``, else ``python -m module`` (the same ``main`` each way)."""
    path = installed_executable(package_of(module), ros_executable(script))
    return [str(path), *args] if path is not None else script_argv(script, module, *args)
