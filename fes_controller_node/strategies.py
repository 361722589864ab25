"""Strategies by name: `make_strategy("pdmr", ...)` (paper Sec. III, MODEL.md "Strategies")."""
from __future__ import annotations

import math

from fes_controller_node.strategy import Measurement, NoStimulation, OpenLoop, Strategy
from fes_plant_node.interface import ShoulderLoad

STRATEGY_NAMES: tuple[str, ...] = ("none", "open_loop", "chrelms", "pdmr")


def make_strategy(name: str, **options) -> Strategy:
    """A fresh strategy instance (strategies may hold state: create one per run).

    options: `plant_params` (the inverse model's parameters; default the plant's), and
    strategy-specific settings (see each class).
    """
    if name not in STRATEGY_NAMES:
        raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGY_NAMES)}")
    if name == "none":
        return NoStimulation()
    if name == "open_loop":
        return OpenLoop(options.get("open_loop"))
    from fes_controller_node.closed_loop import Chrelms, Pdmr
    cls = Chrelms if name == "chrelms" else Pdmr
    return cls(**options)


def warm_up(name: str, **options) -> None:
    """Ask a throwaway instance once (seated pose, arms lifting) so that its compiled kernels
    are loaded, or compiled on a fresh checkout, before the first real tick of a run."""
    seated = Measurement(0.0, (0.0, math.pi / 2, -math.pi / 2), (0.0, 0.0, 0.0), ShoulderLoad(0.0, 100.0, 0.0))
    make_strategy(name, **options).command(seated)
