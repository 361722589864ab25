"""The strategy registry: one :class:`StrategySpec` per strategy, read by ``make_strategy``, the
controller node's parameters, ``fes-sim`` / ``fes-launch`` choices and the study.

Built-in strategies are registered in :data:`BUILTIN` below (a new in-repo strategy: its module
plus one entry here).  A strategy in another installed package registers through the entry
point group :data:`ENTRY_POINT_GROUP`, the entry point naming a :class:`StrategySpec`
(``docs/STRATEGIES.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from functools import cache
from importlib.metadata import entry_points
import math
from typing import Any, Callable

from fes_controller_node.strategy import H_CHOICES, STRUCTURES, Measurement, NoStimulation, OpenLoop, Strategy
from fes_msgs_py.fieldspec import described, range_problems
from fes_msgs_py.paramspec import Param, params_from_dataclass
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.params import PlantParams

#: Entry point group of strategies in other installed packages.
ENTRY_POINT_GROUP = "fes_standing_up.strategies"


@dataclass(frozen=True)
class StrategyContext:
    """What every factory may use: the control rate [Hz] and, when its spec asks for them, the
    patient's plant parameters (the inverse model's)."""

    rate_hz: float = 100.0
    plant_params: PlantParams | None = None


@dataclass(frozen=True)
class StrategySpec:
    """One registration: name, one-line help, factory(context, options) -> Strategy, options
    dataclass (fields made with ``fes_msgs_py.fieldspec.described``: each becomes the controller
    node parameter ``<name>_<field>``), and whether it needs the plant parameters / reads the
    handle load (``handle_wrench``)."""

    name: str
    help: str
    factory: Callable[[StrategyContext, Any], Strategy]
    options: type | None = None
    needs_plant_params: bool = False
    uses_handle_load: bool = False


@dataclass(frozen=True)
class ChrelmsOptions:
    structure: str = described("deficit", "chrelms: reading of Fig. 6(a), 'deficit' (M_d = M_est + K H M_hat, M_est "
                               "the moments of the controller's own last activations) or 'proportional' "
                               "(M_d = K H M_hat, load sharing)", choices=STRUCTURES)
    estimate_lowpass_s: float = described(0.1, "chrelms deficit structure: time constant of the low-pass on the "
                                          "activations fed back into M_est (0: none) [s]", lo=0.0, hi=10.0)
    h: str = described("one", "chrelms: H(z), 'one', 'integrator' or 'lowpass'", choices=H_CHOICES)
    integrator_gain_per_s: float = described(2.0, "chrelms with h = integrator: K_I [1/s]", lo=0.0, hi=1000.0,
                                             lo_open=True)
    h_lowpass_s: float = described(0.1, "chrelms with h = lowpass: time constant tau_H [s]", lo=0.0, hi=10.0,
                                   lo_open=True)
    loop_gain: float = described(1.0, "chrelms: loop gain K, H(z) = K (1: the paper's structure; a variation "
                                 "against the unity-gain load sharing) [-]", lo=0.0, hi=10.0, lo_open=True)
    compiled: bool = described(True, "chrelms: the compiled tick (kernels.py); false: the Python oracle", tune=False)


@dataclass(frozen=True)
class PdmrOptions:
    hold_when_standing: bool = described(False, "pdmr: the standing switch, desired rates zero (theta_dot_d = 0) "
                                         "once the hip is above standing_hip_fraction of its upright height "
                                         "(latched; MODEL.md 'Strategies')")
    standing_hip_fraction: float = described(0.93, "pdmr with hold_when_standing: hip height, as a fraction of "
                                             "its upright height shank + thigh, from which the patient counts "
                                             "as standing (MODEL.md: 93 %) [-]", lo=0.5, hi=1.0)
    compiled: bool = described(True, "pdmr: the compiled tick (kernels.py); false: the Python oracle", tune=False)


# closed_loop is imported by the factories: naming the strategies (fes-launch's options) loads
# no inverse model and no compiled kernels (numba)
def _chrelms(ctx: StrategyContext, o: ChrelmsOptions) -> Strategy:
    from fes_controller_node.closed_loop import Chrelms
    return Chrelms(ctx.plant_params, ctx.rate_hz, h=o.h, integrator_gain_per_s=o.integrator_gain_per_s,
                   loop_gain=o.loop_gain, structure=o.structure, estimate_lowpass_s=o.estimate_lowpass_s,
                   h_lowpass_s=o.h_lowpass_s, compiled=o.compiled)


def _pdmr(ctx: StrategyContext, o: PdmrOptions) -> Strategy:
    from fes_controller_node.closed_loop import Pdmr
    return Pdmr(ctx.plant_params, ctx.rate_hz, hold_when_standing=o.hold_when_standing,
                standing_hip_fraction=o.standing_hip_fraction, compiled=o.compiled)


BUILTIN: tuple[StrategySpec, ...] = (
    StrategySpec("none", "arm support only, no stimulation (Figs. 4, 5)", lambda ctx, o: NoStimulation()),
    StrategySpec("open_loop", "fixed time-triggered pattern (baseline, OpenLoopParams)", lambda ctx, o: OpenLoop()),
    StrategySpec("chrelms", "balancing-moment calculator + inverse muscle model (Sec. III-A)", _chrelms,
                 ChrelmsOptions, needs_plant_params=True, uses_handle_load=True),
    StrategySpec("pdmr", "measured angles/rates into the inverse dynamic model (Sec. III-B)", _pdmr,
                 PdmrOptions, needs_plant_params=True),
)


@cache
def registry() -> dict[str, StrategySpec]:
    """name -> spec: the built-in strategies, then every entry point of ENTRY_POINT_GROUP."""
    specs = {s.name: s for s in BUILTIN}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        spec = ep.load()
        if not isinstance(spec, StrategySpec):
            raise TypeError(f"entry point {ep.name} = {ep.value} is not a StrategySpec")
        if spec.name in specs:
            raise ValueError(f"strategy {spec.name!r} registered twice (entry point {ep.value})")
        specs[spec.name] = spec
    return specs


def strategy_names() -> tuple[str, ...]:
    return tuple(registry())


def spec(name: str) -> StrategySpec:
    specs = registry()
    if name not in specs:
        raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(specs)}")
    return specs[name]


def make_options(name: str, **values: Any) -> Any:
    """The options dataclass of a strategy from field values (unknown fields: ValueError)."""
    s = spec(name)
    if s.options is None:
        if values:
            raise ValueError(f"strategy {name!r} takes no options, got {', '.join(values)}")
        return None
    known = {f.name for f in fields(s.options)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"strategy {name!r}: unknown option(s) {', '.join(unknown)} (known: {', '.join(known)})")
    opts = s.options(**values)
    problems = range_problems(opts)
    if problems:
        raise ValueError("; ".join(problems))
    return opts


def strategy_parameters() -> tuple[Param, ...]:
    """The controller node's parameter ``<strategy>_<field>`` of every option of every registered
    strategy (``fes_msgs_py.paramspec.params_from_dataclass``)."""
    return tuple(p for s in registry().values() if s.options is not None
                 for p in params_from_dataclass(s.options, f"{s.name}_"))


def options_from_params(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """The option fields of strategy `name` given in node-parameter values ``<name>_<field>``
    (the fields it does not give keep their defaults)."""
    s = spec(name)
    if s.options is None:
        return {}
    return {f.name: values[f"{name}_{f.name}"] for f in fields(s.options) if f"{name}_{f.name}" in values}


def make_strategy(name: str, *, rate_hz: float = 100.0, plant_params: PlantParams | None = None,
                  **options: Any) -> Strategy:
    """A fresh strategy instance (strategies may hold state: create one per run).

    plant_params: the inverse model's parameters (default the plant's), given only to a
    strategy whose spec needs them; options: fields of the strategy's options dataclass.
    """
    s = spec(name)
    ctx = StrategyContext(rate_hz, plant_params if s.needs_plant_params else None)
    return s.factory(ctx, make_options(name, **options))


def warm_up(name: str, **kwargs: Any) -> None:
    """Ask a throwaway instance once (seated pose, arms lifting) so that its compiled kernels
    are loaded, or compiled on a fresh checkout, before the first real tick of a run."""
    seated = Measurement(0.0, (0.0, math.pi / 2, -math.pi / 2), (0.0, 0.0, 0.0), ShoulderLoad(0.0, 100.0, 0.0))
    make_strategy(name, **kwargs).command(seated)


__all__ = ["ENTRY_POINT_GROUP", "StrategyContext", "StrategySpec", "BUILTIN", "registry", "strategy_names",
           "spec", "make_options", "strategy_parameters", "options_from_params", "make_strategy", "warm_up"]
