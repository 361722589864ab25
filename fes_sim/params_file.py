"""``fes-sim --params-file FILE.yaml``: the controller's strategy and options from a ROS 2 params file.

The file is the one ``fes-launch --params-file`` takes (rclpy's YAML, ``fes_msgs_py.paramspec``),
e.g. the ``best.yaml`` of ``fes-tune``::

    controller:
      ros__parameters:
        strategy: pdmr
        pdmr_hold_when_standing: true
        pdmr_standing_hip_fraction: 0.91

``fes-sim`` runs no nodes, so it reads only what its in-process run has: the controller's
``strategy`` and its ``<strategy>_<option>`` parameters (``fes_controller_node.strategies
.strategy_parameters``), from the section ``controller`` (or ``/controller``) and the wildcard
sections ``/**`` / ``/*``, each checked as the node checks it (type, range, choices).  Any other
section or key is refused with one line naming it (the graph would apply it, the in-process run
could not: the two would differ).  Options of a strategy other than the one run are checked and
inert, as in the graph.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fes_msgs_py.paramspec import WILDCARDS, ConfigError, Param, check_param, read_sections, unknown_param_message

#: The controller node's name (fes_graph.names.CONTROLLER_NODE) as a section of the file.
CONTROLLER_SECTIONS = ("controller", "/controller")


@dataclass(frozen=True)
class ControllerParams:
    """What a params file gives the controller: its strategy (None: not given) and the checked
    values of its ``<strategy>_<option>`` parameters (node-parameter name -> value)."""

    strategy: str | None
    values: dict[str, Any]

    def options(self, strategy: str) -> dict[str, Any]:
        """The option fields of `strategy` the file gives (make_strategy keyword arguments)."""
        from fes_controller_node.strategies import options_from_params
        return options_from_params(strategy, self.values)


def _controller_params() -> dict[str, Param]:
    from fes_controller_node.strategies import strategy_names, strategy_parameters
    strategy = Param("strategy", "none", "stimulation strategy", choices=strategy_names())
    return {p.name: p for p in (strategy, *strategy_parameters())}


def read_controller_params(path: str | Path) -> ControllerParams:
    """The controller's strategy and options of a params file; ConfigError ``params file PATH:
    <section>: <problem>`` (one line) for anything fes-sim cannot apply or a bad value."""
    declared = _controller_params()
    values: dict[str, Any] = {}
    try:
        sections = read_sections(path)
        for section, given in sections.items():
            if section not in CONTROLLER_SECTIONS + WILDCARDS:
                raise ConfigError(f"section {section!r}: fes-sim runs no nodes and applies only the controller's "
                                  f"strategy and options (section controller)")
            for key, value in given.items():
                if key not in declared:
                    raise ConfigError(unknown_param_message(section, key, sorted(declared))
                                      + " (fes-sim applies strategy and <strategy>_<option> only)")
                try:
                    values[key] = check_param(declared[key], value)
                except ConfigError as exc:
                    raise ConfigError(f"{section}: {exc}") from None
    except ConfigError as exc:
        raise ConfigError(f"params file {path}: {exc}") from None
    strategy = values.pop("strategy", None)
    return ControllerParams(strategy, values)


def resolve_strategy(given: str | None, params: ControllerParams | None, default: str = "none") -> str:
    """The strategy to run: the command line's, else the params file's, else `default`;
    ConfigError when both name one and they differ."""
    from_file = params.strategy if params is not None else None
    if given is not None and from_file is not None and given != from_file:
        raise ConfigError(f"--strategy {given} but the params file gives the controller strategy: {from_file}")
    return given or from_file or default
