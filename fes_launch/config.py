"""``fes-launch``'s check of a ``--params-file`` before any process starts.

The file is rclpy's parameter YAML: a section per node name (``plant``, ``/plant``) or for
every node (``/**``, ``/*``), each ``ros__parameters: {key: value}`` (nested maps are dotted
names, ``rehastim2: {port: ...}`` is ``rehastim2.port``).  Every key must be a parameter the
node declares (its module's ``PARAMETERS`` or rclpy's own, ``ROS_STANDARD_PARAMS``) and its
value must pass ``fes_msgs_py.paramspec.check_param`` (type, range, choices); a key under ``/**``
must be declared by every node of the graph, since each node refuses a key it does not declare
(``fes_graph.params.refuse_undeclared``).  Launch policy on top: a parameter fes-launch sets
itself (``fes_launch.launch.LAUNCHER_OWNED``: ``use_sim_time``, ``auth_key_file``,
``estop_state_file``, the rate, the mode, the duration, the patient ...) is refused, every one
given named on one line (the domain is no parameter: ``--domain-id`` / ``ROS_DOMAIN_ID``);
``autostart: false`` for the driver is refused (fes-launch activates it itself), and no node's ``diagnostics_period_s`` may
exceed half the hang timeout (a silent node is taken for a hung one).

Errors are :class:`fes_msgs_py.paramspec.ConfigError`, one line naming the file, the node and the key.
"""
from __future__ import annotations

from importlib import import_module

from fes_graph.params import ROS_STANDARD_PARAMS
from fes_msgs_py.paramspec import (WILDCARDS, ConfigError, Param, check_param, read_sections,
                                   unknown_param_message)

DRIVER_NODE = "stimulator_driver"
#: The longest driver watchdog fes-launch takes from a params file [s] (a patient's graph).
WATCHDOG_MAX_S = 0.5


def node_parameters(module: str) -> dict[str, Param]:
    """name -> Param of every parameter the node of this module declares (rclpy's included)."""
    return {p.name: p for p in (*import_module(module).PARAMETERS, *ROS_STANDARD_PARAMS)}


def _check_value(node: str, params: dict[str, Param], key: str, value: object) -> None:
    if key not in params:
        raise ConfigError(unknown_param_message(node, key, sorted(params)))
    try:
        check_param(params[key], value)
    except ConfigError as exc:
        raise ConfigError(f"{node}: {exc}") from None


def effective_values(sections: dict[str, dict[str, object]], nodes: dict[str, dict[str, Param]],
                     running: set[str]) -> dict[str, dict[str, object]]:
    """ROS node name -> the values the file gives it (wildcard sections, then its own), each
    checked; nodes: ROS node name -> its declared parameters (every node fes-launch knows);
    running: the names of the nodes this graph starts (those a wildcard section reaches)."""
    out: dict[str, dict[str, object]] = {n: {} for n in nodes}
    reached = {n: p for n, p in nodes.items() if n in running}
    for section, values in sections.items():
        if section in WILDCARDS:
            for key, value in values.items():
                missing = [n for n, params in reached.items() if key not in params]
                if len(missing) == len(reached):
                    every = sorted({k for params in reached.values() for k in params})
                    raise ConfigError(unknown_param_message(section, key, every))
                if missing:
                    raise ConfigError(f"{section}: parameter {key!r} is not declared by {', '.join(missing)} "
                                      f"(give it under the names of the nodes that declare it)")
                for n, params in reached.items():
                    _check_value(n, params, key, value)
                    out[n][key] = value
    for section, values in sections.items():
        if section in WILDCARDS:
            continue
        node = section.lstrip("/")
        if node not in nodes:
            raise ConfigError(f"section {section!r}: no such node (nodes: {', '.join(nodes)}, or /** for all)")
        for key, value in values.items():
            _check_value(node, nodes[node], key, value)
            out[node][key] = value
    return out


def check_launch_policy(values: dict[str, dict[str, object]], hang_timeout_s: float,
                        owned: dict[str, tuple[str, ...]] | None = None) -> None:
    """What fes-launch refuses of valid values: a parameter it sets itself (owned: ROS node name ->
    its launcher-owned names; every one given is named on one line), a driver that waits for
    manual activation, and a diagnostics period [s] longer than half the hang timeout [s]."""
    taken = [(node, sorted(k for k in v if k in (owned or {}).get(node, ()))) for node, v in values.items()]
    taken = [(node, keys) for node, keys in taken if keys]
    if taken:
        raise ConfigError("launcher-owned parameters are refused (fes-launch sets them from its options and the "
                          "run directory): " + "; ".join(f"{node}: {', '.join(keys)}" for node, keys in taken))
    watchdog_s = values.get(DRIVER_NODE, {}).get("watchdog_s")
    if isinstance(watchdog_s, (int, float)) and watchdog_s > WATCHDOG_MAX_S:
        raise ConfigError(f"{DRIVER_NODE}: watchdog_s {watchdog_s:g} s is refused: at most {WATCHDOG_MAX_S:g} s "
                          f"without a command before the ramp down (the node's wider range is for a bench "
                          f"without a patient)")
    if values.get(DRIVER_NODE, {}).get("autostart") is False:
        raise ConfigError(f"{DRIVER_NODE}: autostart: false is refused: fes-launch activates the driver "
                          f"itself; manual activation is for a driver run alone (docs/SAFETY.md)")
    for node, v in values.items():
        period = v.get("diagnostics_period_s")
        if isinstance(period, (int, float)) and 2.0 * period > hang_timeout_s:
            raise ConfigError(f"{node}: diagnostics_period_s {period:g} s is more than half of --hang-timeout "
                              f"{hang_timeout_s:g} s (the node would be taken for hung)")


def check_params_file(path: str, nodes: dict[str, str], running: set[str],
                      hang_timeout_s: float, owned: dict[str, tuple[str, ...]] | None = None
                      ) -> dict[str, dict[str, object]]:
    """Check a params file (nodes: ROS node name -> module of every node; running: the names this
    graph starts; owned: ROS node name -> the parameters fes-launch sets itself); returns the
    values per node; ConfigError ``params file <path>: <node>: <problem>`` (one line) otherwise."""
    try:
        declared = {name: node_parameters(module) for name, module in nodes.items()}
        values = effective_values(read_sections(path), declared, running)
        check_launch_policy(values, hang_timeout_s, owned)
    except ConfigError as exc:
        raise ConfigError(f"params file {path}: {exc}") from None
    return values
