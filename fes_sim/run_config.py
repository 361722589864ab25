"""RunConfig: one closed-loop run's duration and control rate (no model imports, so that
``fes-launch`` checks its options without loading the plant's compiled kernels)."""
from __future__ import annotations

from dataclasses import dataclass
import math

from fes_msgs_py.timebase import check_rate_hz


@dataclass(frozen=True)
class RunConfig:
    """One closed-loop run: duration [s] and control rate [Hz] (the plant steps inside)."""

    duration_s: float = 5.0
    rate_hz: float = 100.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0 s, got {self.duration_s!r}")
        check_rate_hz(self.rate_hz)

    @property
    def ticks(self) -> int:
        return round(self.duration_s * self.rate_hz)
