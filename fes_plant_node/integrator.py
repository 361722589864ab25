"""Which fixed-step scheme integrates the plant, at which step (chosen by docs/INTEGRATOR.md).

The paper names no integrator.  The scheme and its step are the cheapest of the convergence
study (``scripts/convergence_study.py``) that keep every study metric within 0.1 % and every
joint angle within 0.05 deg of a reference at 1/8 of the step, for every strategy and both
individuals.  The step must divide the stimulation delay T_del (the delay line holds
T_del / dt whole steps) and the control tick (inputs are held over a tick):
:func:`step_for_tick` gives the largest such step not above the chosen one.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math

#: Explicit Runge-Kutta schemes: name -> (kernel code of integrate.advance, right-hand sides per step).
SCHEMES: dict[str, tuple[int, int]] = {"rk4": (0, 4), "rk3": (1, 3), "rk2": (2, 2)}

#: The convergence study's choice (docs/INTEGRATOR.md, 2026-12-21): Kutta's third-order rule ...
DEFAULT_SCHEME = "rk3"
#: ... at 2.5 ms [s]: 1,200 right-hand sides per simulated second (the first build's decree, RK4 at
#: 1 ms, took 4,000; RK4 at 5 ms, 800, missed one metric by one sample, the table says which).
DEFAULT_STEP_S = 0.0025

#: Steps are whole numbers of this grid [s] (1 µs): tick and delay are multiples of it.
_GRID_S = 1e-6


@dataclass(frozen=True)
class Integrator:
    """A fixed-step explicit scheme and its step."""

    scheme: str = field(default=DEFAULT_SCHEME, metadata={"unit": "-", "source": "docs/INTEGRATOR.md"})
    step_s: float = field(default=DEFAULT_STEP_S, metadata={"unit": "s", "source": "docs/INTEGRATOR.md"})

    def __post_init__(self) -> None:
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {sorted(SCHEMES)}, got {self.scheme!r}")
        if not (math.isfinite(self.step_s) and 0 < self.step_s <= MAX_STEP_S):
            raise ValueError(f"step_s must be in (0, {MAX_STEP_S}] s, got {self.step_s!r}")

    @property
    def code(self) -> int:
        """The scheme's code in the compiled kernel (integrate.advance)."""
        return SCHEMES[self.scheme][0]

    @property
    def rhs_per_step(self) -> int:
        return SCHEMES[self.scheme][1]


#: The largest step accepted [s]: one 100 Hz tick.
MAX_STEP_S = 0.01


def step_for_tick(tick_s: float, t_delay_s: float, step_s: float = DEFAULT_STEP_S) -> float:
    """The largest step [s] <= step_s that divides both tick_s and t_delay_s (on a 1 µs grid).

    With T_del 25 ms and step_s 2.5 ms: 2.5 ms at 100 Hz (10 ms) and 50 Hz; 1 ms at 250 Hz (4 ms).  ValueError when the tick or the
    delay is not a whole number of µs.
    """
    ticks = []
    for name, v in (("tick_s", tick_s), ("t_delay_s", t_delay_s), ("step_s", step_s)):
        n = round(v / _GRID_S) if math.isfinite(v) else -1
        if n < 0 or abs(n * _GRID_S - v) > 1e-12 or (n == 0 and name != "t_delay_s"):
            raise ValueError(f"{name} = {v!r} s must be a positive whole number of µs")
        ticks.append(n)
    g = math.gcd(ticks[0], ticks[1])
    best = max(d for d in _divisors(g) if d <= ticks[2])
    return best * _GRID_S


def _divisors(n: int) -> list[int]:
    small = [d for d in range(1, math.isqrt(n) + 1) if n % d == 0]
    return small + [n // d for d in small]


def default_integrator(tick_s: float, t_delay_s: float) -> Integrator:
    """The default scheme at the largest step <= DEFAULT_STEP_S that fits this tick and delay."""
    return Integrator(DEFAULT_SCHEME, step_for_tick(tick_s, t_delay_s))
