"""The layering rule of the tree, read from every module's imports (no module is imported).

Layers, bottom to top (a module may import its own layer and those below, never above):

0. vocabulary: the ROS-free modules of ``fes_msgs_py`` (joints, channels, shoulder types, the
   stimulation command, timebase, seated pose, field specifications, validation);
1. cores: plant, arm and stimulator (``fes_plant_node``, ``arm_model_node``, ``fes_stimulator``);
2. controller core (``fes_controller_node``) and the IMU estimator's core (``fes_imu_estimator``);
3. each node's ROS-free loop beside its ``node.py`` (``loop``, ``core``);
4. in-process simulation and analysis (``fes_sim``);
5. the ROS layer: contract conversion (the rest of ``fes_msgs_py``), node kit (``fes_graph``),
   every ``node.py`` and what only nodes use;
6. launch and process management (``fes_launch``);
7. bags (``bags``); 8. tests and scripts.

Layers 0-4 must stay ROS-free: no rclpy, rcl*, *_msgs / *_srvs module reachable, also through
imports inside functions.  Top-level packages must not import each other in a cycle, nor modules
each other (a circle of modules, also through imports inside functions, is one module in pieces).
"""
from __future__ import annotations

import ast
from pathlib import Path

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("vocabulary", ("fes_msgs_py", "fes_msgs_py.joints", "fes_msgs_py.channels", "fes_msgs_py.shoulder",
                    "fes_msgs_py.stimulation", "fes_msgs_py.timebase", "fes_msgs_py.seated",
                    "fes_msgs_py.fieldspec", "fes_msgs_py.validate",
                    "fes_msgs_py.auth", "fes_msgs_py.figure", "fes_msgs_py.imu")),
    ("cores", ("fes_plant_node", "arm_model_node", "fes_stimulator")),
    ("controller", ("fes_controller_node", "fes_imu_estimator")),
    ("node loops", ("fes_plant_node.loop", "arm_model_node.core", "fes_controller_node.core",
                    "fes_imu_estimator.core")),
    ("simulation", ("fes_sim",)),
    ("ros", ("fes_msgs_py.convert", "fes_msgs_py.qos", "fes_msgs_py.topics", "fes_graph",
             "fes_plant_node.node", "fes_plant_node.patient_param", "arm_model_node.node",
             "fes_controller_node.node", "fes_stimulator.node", "fes_imu_estimator.node")),
    ("launch", ("fes_launch",)),
    ("bags", ("bags",)),
    ("top", ("tests", "scripts")),
)
ROS_FREE_UP_TO = "simulation"
ROS_ROOTS = ("rclpy", "rcl_interfaces", "rosidl_runtime_py", "rosgraph_msgs", "builtin_interfaces",
             "ament_index_python")


def layer_of(module: str, layers=LAYERS) -> int | None:
    """Index of the layer of the longest matching prefix (None: not a project module)."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(layers):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                best, best_len = i, len(p)
    return best


def modules(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """module name -> file of every .py under the given top-level package directories."""
    out = {}
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            rel = f.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = f
    return out


def imports(module: str, path: Path) -> set[str]:
    """Every module path imported anywhere in the file (relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")
                up = parts[:len(parts) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)   # `from pkg import module`
    return out


def is_ros(name: str) -> bool:
    top = name.split(".")[0]
    return top in ROS_ROOTS or top.endswith(("_msgs", "_srvs")) or top.startswith("rcl")


def violations(root: Path, packages: tuple[str, ...], layers=LAYERS, ros_free_up_to: str = ROS_FREE_UP_TO) -> list[str]:
    """Every upward import, package cycle and ROS import reachable from a ROS-free module."""
    mods = modules(root, packages)
    graph = {m: {i for i in imports(m, f) if i in mods or is_ros(i)} for m, f in mods.items()}
    problems = []
    for m, deps in graph.items():
        lm = layer_of(m, layers)
        for d in deps:
            ld = layer_of(d, layers) if d in mods else None
            if lm is not None and ld is not None and ld > lm:
                problems.append(f"upward import: {m} ({layers[lm][0]}) imports {d} ({layers[ld][0]})")
    limit = [n for n, _ in layers].index(ros_free_up_to)
    for m in graph:
        if (layer_of(m, layers) or 0) > limit:
            continue
        seen, stack, via = {m}, [m], {m: None}
        while stack:
            cur = stack.pop()
            for d in graph.get(cur, ()):
                if is_ros(d):
                    chain = [d, cur]
                    while via[chain[-1]] is not None:
                        chain.append(via[chain[-1]])
                    problems.append(f"ROS reachable from ROS-free {m}: {' <- '.join(chain)}")
                    stack.clear()
                    break
                if d not in seen:
                    seen.add(d)
                    via[d] = cur
                    stack.append(d)
    pkg_graph: dict[str, set[str]] = {}
    for m, deps in graph.items():
        for d in deps:
            a, b = m.split(".")[0], d.split(".")[0]
            if d in mods and a != b:
                pkg_graph.setdefault(a, set()).add(b)
    problems += [f"package cycle: {' -> '.join(c)}" for c in _cycles(pkg_graph)]
    module_graph = {m: {d for d in deps if d in mods and d != m} for m, deps in graph.items()}
    problems += [f"module cycle: {' <-> '.join(c)}" for c in _circles(module_graph)]
    return sorted(set(problems))


def _circles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = stack[stack.index(v):]
            del stack[stack.index(v):]
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    out = []
    for start in sorted(g):
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(g.get(node, ())):
                if nxt == start:
                    if start == min(path):
                        out.append(path + [start])
                elif nxt not in path:
                    stack.append((nxt, path + [nxt]))
    return out
