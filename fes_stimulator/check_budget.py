"""How many signed commands per second the driver authenticates at most (a token bucket, no ROS).

A command with a tag costs the driver its decoding and a MAC (about 0.1 ms in Python here); a
stranger flooding ``stimulation/command`` with tags signed by a wrong key made every one of them
go that way, and the driver's event queue fell so far behind that its ``/diagnostics`` timer
stopped (fes-launch: "hung", 2 of 2 lockstep runs, 2026-12-21).  Beyond the budget a tagged
command is dropped uncounted by the MAC and counted here (``rate_limited``): stimulation is
unchanged (the watchdog runs on), a genuine command dropped with the flood is made good by the
plant's republish in lockstep or by the next tick in realtime.  Unsigned commands are sorted out
before (``fes_msgs_py.convert.raw_header``) and cost no budget.
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000


class CheckBudget:
    """rate_per_s [1/s]: sustained authentications; burst: how many at once (the bucket's size).
    Time is the steady clock [ns]."""

    def __init__(self, rate_per_s: float, burst: int) -> None:
        if not rate_per_s > 0 or burst < 1:
            raise ValueError(f"CheckBudget needs rate_per_s > 0 and burst >= 1, got {rate_per_s!r}, {burst!r}")
        self.rate_per_s = float(rate_per_s)
        self.burst = int(burst)
        self._tokens = float(burst)
        self._at_ns: int | None = None
        self.limited = 0

    def take(self, steady_ns: int) -> bool:
        """True if one more authentication fits now; False (counted in ``limited``) if not."""
        if self._at_ns is not None:
            self._tokens = min(float(self.burst), self._tokens + (steady_ns - self._at_ns) * self.rate_per_s / NS_PER_S)
        self._at_ns = steady_ns
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.limited += 1
        return False
