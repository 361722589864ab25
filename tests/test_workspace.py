"""The colcon route (issue 25): the repository in a fresh workspace's ``src/`` builds with colcon
from PyPI, every program sits where ``ros2 run`` looks, and the graph started from the install
space is the graph of the pip route (``docs/WORKSPACE.md``).

The workspace is built once for this module (``colcon build --symlink-install`` of a clean copy:
the files git would commit).  ``ros2 run PKG EXE`` is emulated as ROS does it: the environment of
a sourced ``install/setup.sh``, then ``ament_index_python.get_package_prefix(PKG)/lib/PKG/EXE``.
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import time
import types
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fes_launch.executables import installed_executable, program_argv, ros_executable
from fes_launch.launch import _EXEC, Launch, build_parser, launched_programs
from fes_launch.processes import ros_env
from floors import _cycles
from lockstep_compare import differences_from_runner

pytestmark = pytest.mark.xdist_group("workspace")    # one worker builds the workspace once (module fixture)

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.prefix) / "bin"
#: the node packages whose executables the issue names, and those executables
NODE_PACKAGES = {"fes_plant_node": "fes_plant_node", "arm_model_node": "arm_model_node",
                 "fes_controller_node": "fes_controller_node", "fes_stimulator": "fes_stimulator_driver"}


def _generator():
    spec = importlib.util.spec_from_file_location("ros_workspace", ROOT / "scripts" / "ros_workspace.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


ros_workspace = _generator()


def clean_copy(dest: Path) -> Path:
    """The files git would commit (tracked and new, not ignored), symlinks kept as symlinks."""
    names = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           check=True, capture_output=True).stdout.split(b"\0")
    for name in filter(None, names):
        src = ROOT / os.fsdecode(name)
        if not (src.is_symlink() or src.exists()):     # deleted, not yet committed
            continue
        out = dest / os.fsdecode(name)
        out.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            out.symlink_to(os.readlink(src))
        else:
            shutil.copy2(src, out)
    return dest


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if "__pycache__" not in p.parts}


def copy_kernel_caches(dest: Path) -> None:
    """The checkout's numba kernels and solution cache (``__pycache__`` of each package) into a copy
    made by :func:`clean_copy`: valid there (numba keys a kernel by its source file's mtime and
    size, which the copy keeps; the solution cache by content), so the copy's nodes start warm, as
    after ``python -m fes_sim.warmup`` in the workspace, instead of compiling for a minute or more."""
    for pkg in ros_workspace.ros_packages(ros_workspace.pyproject()):
        cache = ROOT / pkg / "__pycache__"
        if cache.is_dir():
            shutil.copytree(cache, dest / pkg / "__pycache__", dirs_exist_ok=True)


class Workspace:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.src = clean_copy(root / "src" / "fes_standing_up")
        before = _tree(self.src)
        copy_kernel_caches(self.src)
        t0 = time.monotonic()
        self.build = subprocess.run([str(BIN / "colcon"), "build", "--symlink-install"], cwd=root,
                                    capture_output=True, text=True, timeout=900)
        self.build_s = time.monotonic() - t0
        self.littered = sorted(_tree(self.src) - before)
        self.install = root / "install"

    def env(self) -> dict[str, str]:
        """The environment of a shell that sourced install/setup.sh (as a ROS user's shell)."""
        out = subprocess.run(["sh", "-c", '. "$1/setup.sh" && env -0', "sh", str(self.install)],
                             check=True, capture_output=True, env=dict(os.environ)).stdout
        return dict(kv.split("=", 1) for kv in out.decode().split("\0") if "=" in kv)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Workspace:
    ws = Workspace(tmp_path_factory.mktemp("colcon_ws"))
    sys.stderr.write(f"\ncolcon build --symlink-install: {ws.build_s:.1f} s (load {os.getloadavg()[0]:.2f})\n")
    assert ws.build.returncode == 0, ws.build.stdout[-3000:] + ws.build.stderr[-3000:]
    return ws


@pytest.fixture
def sourced(workspace, monkeypatch) -> dict[str, str]:
    """This process as if in the sourced workspace (AMENT_PREFIX_PATH, PYTHONPATH), the venv first."""
    env = workspace.env()
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([sys.prefix, env["AMENT_PREFIX_PATH"]]))
    return env


def test_colcon_builds_every_package_and_installs_the_nodes_where_ros2_run_looks(workspace):
    out = workspace.build.stdout
    packages = ros_workspace.ros_packages(ros_workspace.pyproject())
    m = re.search(r"Summary: (\d+) packages? finished", out)
    assert m and int(m.group(1)) == len(packages) >= 5, out[-2000:]
    assert not re.search(r"\d+ packages? (failed|aborted)", out), out[-2000:]
    index = {p.name for p in (workspace.install).glob("*/share/ament_index/resource_index/packages/*")}
    assert index == set(packages)
    for pkg, exe in NODE_PACKAGES.items():
        path = workspace.install / pkg / "lib" / pkg / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    assert (workspace.install / "fes_launch/share/fes_launch/launch/standing_up.launch.py").is_file()


def test_the_build_leaves_the_source_tree_as_it_was(workspace):
    """No egg-info, build/ or anything else in src/ (colcon builds in build/; __pycache__ aside)."""
    assert workspace.littered == []


def test_every_console_script_is_an_executable_of_the_package_owning_its_module(workspace):
    scripts = ros_workspace.pyproject()["project"]["scripts"]
    expected = {(target.split(".")[0], ros_executable(script)) for script, target in scripts.items()}
    installed = {(p.parent.parent.parent.name, p.name) for p in workspace.install.glob("*/lib/*/*")
                 if p.parent.name == p.parent.parent.parent.name}
    assert installed == expected
    for script, target in scripts.items():       # the pip route: the same programs in the venv
        assert (BIN / script).is_file(), script
    for key, (script, module, _) in _EXEC.items():  # fes-launch's node table names pyproject's programs
        assert scripts[script] == f"{module}:main", key


def test_ros_package_files_are_what_pyproject_and_the_imports_give():
    assert ros_workspace.drift() == []


def test_a_changed_version_or_entry_point_is_drift(tmp_path):
    """--check fails naming the files a pyproject.toml edit leaves stale (the fault: one route edited)."""
    root = clean_copy(tmp_path / "repo")
    check = [sys.executable, str(root / "scripts" / "ros_workspace.py"), "--check"]
    assert subprocess.run(check, capture_output=True, text=True).returncode == 0
    text = (root / "pyproject.toml").read_text()
    (root / "pyproject.toml").write_text(text.replace('version = "0.1.0"', 'version = "0.1.1"', 1)
                                         .replace('fes-record = "bags.recorder:main"', 'fes-rec = "bags.recorder:main"'))
    r = subprocess.run(check, capture_output=True, text=True)
    stale = set(re.findall(r"ros_workspace: (\S+) differs", r.stderr))
    assert r.returncode == 1 and {"ros/bags/setup.py", "ros/bags/package.xml", "ros/fes_plant_node/setup.py"} <= stale
    assert "ros/bags/setup.cfg" not in stale, r.stderr
    (root / "fes_sim" / "new.py").write_text("import sympy\n")        # an unclassified dependency
    r = subprocess.run(check, capture_output=True, text=True)
    assert r.returncode == 2 and "fes_sim imports sympy" in r.stderr, r.stderr


def test_package_dependencies_are_the_imports_plus_the_processes_and_have_no_cycle():
    from catkin_pkg.package import parse_package

    packages = ros_workspace.ros_packages(ros_workspace.pyproject())
    internal, ros, _ = ros_workspace.dependencies(packages)
    started = ros_workspace.process_dependencies()
    graph = {}
    for pkg in packages:
        parsed = parse_package(str(ROOT / "ros" / pkg / "package.xml"))   # validates format 3
        assert parsed.name == pkg and parsed.get_build_type() == "ament_python"
        deps = {d.name for d in parsed.exec_depends}
        graph[pkg] = deps & set(packages)
        assert graph[pkg] == internal[pkg] | started.get(pkg, set())
        assert ros[pkg] <= deps
    assert graph["fes_msgs_py"] == set() and "fes_graph" in graph["fes_plant_node"]
    assert _cycles(graph) == []


def test_the_node_executable_found_as_ros2_run_finds_it_joins_the_graph_and_answers(
        workspace, sourced, ros_domain, rclpy_context):
    """The driver from install/fes_stimulator/lib/fes_stimulator/, found through the ament index,
    with the sourced workspace's PYTHONPATH (its modules, not the checkout's): it joins the test's
    graph (subscribes, publishes, /diagnostics) and answers a signed command with stimulation/applied."""
    from fes_msgs_py import convert as c
    from test_stim_node_integration import INSTANT, MS, Probe, good, start_driver

    exe = installed_executable("fes_stimulator", "fes_stimulator_driver")
    assert exe == workspace.install / "fes_stimulator/lib/fes_stimulator/fes_stimulator_driver"
    env = {"PYTHONPATH": sourced["PYTHONPATH"]}
    where = subprocess.run([sys.executable, "-c", "import fes_stimulator.node as m; print(m.__file__)"],
                           env={**os.environ, **env}, cwd=workspace.root, capture_output=True, text=True,
                           check=True).stdout.strip()
    assert Path(where).is_relative_to(workspace.root), where
    proc = start_driver(ros_domain, "watchdog_s:=5.0", *INSTANT, program=[str(exe)], extra_env=env)
    probe = Probe(rclpy_context, ros_domain.key)
    try:
        probe.wait_connected(proc)
        probe.send(good(0, pw=0.0))
        probe.send(good(1))
        assert probe.spin_until(lambda: probe.applied_with_stamp(10 * MS), 5.0, proc), proc.output()[-2000:]
        assert not c.stim_command_from_msg(probe.applied_with_stamp(10 * MS)[0]).is_zero()
    finally:
        probe.close()


def test_lockstep_pdmr_from_the_install_space_equals_fes_sim(workspace, sourced, launch, tmp_path):
    """fes-launch from install/fes_launch/lib/fes_launch/ starts every node from its package's
    lib/ (ament index) and the run is bit-equal to the in-process runner fes-sim runs."""
    exe = installed_executable("fes_launch", "fes-launch")
    assert exe == workspace.install / "fes_launch/lib/fes_launch/fes-launch"
    ticks = tmp_path / "ticks.npz"
    env = {"PYTHONPATH": sourced["PYTHONPATH"], "AMENT_PREFIX_PATH": os.environ["AMENT_PREFIX_PATH"]}
    proc = launch("--mode", "lockstep", "--strategy", "pdmr", "--duration", "1", "--tick-log", str(ticks),
                  program=str(exe), extra_env=env)
    try:
        code = proc.wait(90.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f"fes-launch did not finish within 90 s; output:\n{proc.output()[-3000:]}")
    assert code == 0, proc.output()[-3000:]
    programs = launched_programs(proc.output())
    assert set(programs) == {"plant", "arm", "controller", "stimulator"}
    for key, program in programs.items():
        pkg = _EXEC[key][1].split(".")[0]
        assert Path(program) == workspace.install / pkg / "lib" / pkg / ros_executable(_EXEC[key][0]), program
    stats, n, worst, applied_pw_us = differences_from_runner(str(ticks), "pdmr", 1.0)
    sys.stderr.write(f"\nlockstep pdmr from the colcon install vs in-process: largest differences {worst}\n")
    assert stats["ticks"] == n == 100 and stats["deadline_misses"] == 0
    assert all(d == 0.0 for d in worst.values()), worst
    assert np.any(applied_pw_us > 0)


class _Recorded:
    """A stand-in for a launch / launch_ros action class: keeps what it was constructed with."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


def _fake_launch_modules(monkeypatch) -> None:
    """launch, launch.actions, launch_ros.actions as modules of recording classes (no ROS launch
    in the pip wheels): what the launch file builds is then inspected, not run."""
    mods = {"launch": {"LaunchDescription": type("LaunchDescription", (_Recorded,), {})},
            "launch.actions": {"DeclareLaunchArgument": type("DeclareLaunchArgument", (_Recorded,), {}),
                               "OpaqueFunction": type("OpaqueFunction", (_Recorded,), {})},
            "launch_ros": {}, "launch_ros.actions": {"Node": type("Node", (_Recorded,), {})}}
    for name, attrs in mods.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attrs, __name__=name))


def test_launch_file_starts_the_nodes_fes_launch_starts_with_the_same_parameters(
        workspace, sourced, monkeypatch, tmp_path):
    from ament_index_python.packages import get_package_share_directory

    _fake_launch_modules(monkeypatch)
    path = Path(get_package_share_directory("fes_launch")) / "launch" / "standing_up.launch.py"
    assert path == workspace.install / "fes_launch/share/fes_launch/launch/standing_up.launch.py"
    spec = importlib.util.spec_from_file_location("standing_up_launch", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    description = mod.generate_launch_description()
    actions = description.args[0]
    declared = {a.args[0] for a in actions if type(a).__name__ == "DeclareLaunchArgument"}
    assert declared == set(mod.ARGUMENTS)
    options = build_parser()._option_string_actions
    assert all(option in options for option, _ in mod.ARGUMENTS.values())
    (opaque,) = [a for a in actions if type(a).__name__ == "OpaqueFunction"]
    values = {"strategy": "pdmr", "mode": "lockstep", "sensors": "imu", "rate_hz": "50", "duration": "2",
              "log_dir": str(tmp_path / "from_launch_file")}
    context = types.SimpleNamespace(launch_configurations=values)
    nodes = opaque.kwargs["function"](context)
    fes_launch = Launch(build_parser().parse_args(
        ["--strategy", "pdmr", "--mode", "lockstep", "--sensors", "imu", "--rate-hz", "50", "--duration", "2",
         "--log-dir", str(tmp_path / "from_fes_launch")]))
    def table(entries, run_dir):
        return [(p, e, [a.replace(str(run_dir), "RUN") for a in args]) for p, e, args in entries]
    got = table([(n.kwargs["package"], n.kwargs["executable"], n.kwargs["ros_arguments"]) for n in nodes],
                tmp_path / "from_launch_file")
    want = table([(c.package, c.executable, list(c.ros_args)) for c in fes_launch.commands()],
                 tmp_path / "from_fes_launch")
    assert got == want and len(got) == 5            # plant, arm, controller, stimulator, estimator
    for package, executable, _ in got:
        assert (workspace.install / package / "lib" / package / executable).is_file()
    assert all(n.kwargs["additional_env"]["FES_RUN_DIR"] == str(tmp_path / "from_launch_file") for n in nodes)


def test_the_pip_route_builds_the_same_modules_from_the_same_tree(workspace, tmp_path):
    """pip's wheel of the root pyproject.toml holds exactly the modules colcon's packages hold,
    and the same console scripts (the README's route: ``pip install -e .[test]``)."""
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--disable-pip-version-check",
                        "-w", str(tmp_path), str(workspace.src)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = tmp_path.glob("*.whl")
    with zipfile.ZipFile(wheel) as z:
        in_wheel = {n for n in z.namelist() if n.endswith((".py", ".csv")) and ".dist-info/" not in n}
        entry = z.read(next(n for n in z.namelist() if n.endswith("entry_points.txt"))).decode()
    in_colcon = set()
    for pkg in ros_workspace.ros_packages(ros_workspace.pyproject()):
        build = workspace.root / "build" / pkg
        in_colcon |= {str(p.relative_to(build)) for p in (build / pkg).rglob("*") if p.suffix in (".py", ".csv")
                      and "__pycache__" not in p.parts}
    assert in_wheel == in_colcon and len(in_wheel) > 100
    scripts = dict(re.findall(r"^(\S+) = (\S+)$", entry, re.M))
    assert scripts == ros_workspace.pyproject()["project"]["scripts"]


def test_package_xml_names_python_dependencies_by_rosdep_key_and_the_pip_only_ones():
    text = (ROOT / "ros" / "fes_plant_node" / "package.xml").read_text()
    deps = [e.text for e in ET.fromstring(text).iter("exec_depend")]
    assert {"python3-numpy", "python3-scipy", "python3-numba", "rclpy"} <= set(deps)
    bags = (ROOT / "ros" / "bags" / "package.xml").read_text()
    assert re.search(r"<!-- pip only \(no rosdep key\): .*mcap==\d", bags)
    stim = (ROOT / "ros" / "fes_stimulator" / "package.xml").read_text()
    assert re.search(r"pysciencemode==\d", stim)


def test_setup_keeps_colcon_out_of_the_venv():
    """scripts/setup.sh marks .venv/ COLCON_IGNORE: its 70-odd ROS wheel package.xml files are not
    this checkout's packages when the checkout (with its venv) sits in a workspace's src/."""
    venv = ROOT / ".venv"
    assert list(venv.glob("share/*/package.xml")) and (venv / "COLCON_IGNORE").is_file()


def _prefix(root: Path, package: str, executable: str, mode: int = 0o755) -> Path:
    """A colcon-like install prefix registering ``package`` with one file in lib/<package>/."""
    (root / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (root / "share/ament_index/resource_index/packages" / package).write_text("")
    exe = root / "lib" / package / executable
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(mode)
    return exe


def test_program_argv_prefers_the_ament_index_then_the_venv(tmp_path, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    assert program_argv("fes-plant-node", "fes_plant_node.node", "-x") == [str(BIN / "fes-plant-node"), "-x"]
    exe = _prefix(tmp_path / "ws", "fes_plant_node", "fes_plant_node")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([sys.prefix, str(tmp_path / "ws")]))
    assert program_argv("fes-plant-node", "fes_plant_node.node", "-x") == [str(exe), "-x"]
    assert program_argv("fes-launch", "fes_launch.launch") == [str(BIN / "fes-launch")]  # not registered there
    exe.chmod(0o644)                       # registered but not executable: not what ros2 run would run
    assert installed_executable("fes_plant_node", "fes_plant_node") is None
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    assert installed_executable("fes_plant_node", "fes_plant_node") is None


def test_children_keep_the_sourced_prefixes_after_the_venv(monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(["/ws/install/fes_plant_node", sys.prefix]))
    assert ros_env(7)["AMENT_PREFIX_PATH"] == os.pathsep.join([sys.prefix, "/ws/install/fes_plant_node"])
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    assert ros_env(7)["AMENT_PREFIX_PATH"] == sys.prefix
