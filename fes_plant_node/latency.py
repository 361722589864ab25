"""A fixed-size latency histogram: percentiles of any number of samples in constant memory.

Buckets as in HDR histograms: exact (1 ns wide) below 2**SUB_BITS ns, then every power of two
is split into 2**SUB_BITS equal buckets, so a bucket is at most 1/128 of its values wide
(``SUB_BITS`` = 7: relative width <= 0.78 %).  A sample is represented by its bucket's midpoint,
clamped to the exact minimum and maximum, so a percentile is within 0.39 % (+ 0.5 ns) of what
``np.percentile`` gives over the samples (the same linear interpolation between order
statistics) and never outside [min, max]; count, minimum and maximum are exact.
7,296 int64 counts (58 KB) cover every latency up to 2**63 ns.
"""
from __future__ import annotations

import numpy as np

SUB_BITS = 7
_SUB = 1 << SUB_BITS
_N_BUCKETS = (64 - SUB_BITS) * _SUB


def bucket_of(value_ns: int) -> int:
    """The bucket holding value_ns (>= 0)."""
    if value_ns < _SUB:
        return value_ns
    shift = value_ns.bit_length() - SUB_BITS - 1
    return (shift + 1) * _SUB + (value_ns >> shift) - _SUB


def bucket_midpoint_ns(index: int) -> float:
    """The value representing bucket `index` [ns]: the middle of its integer range."""
    if index < _SUB:
        return float(index)
    shift = index // _SUB - 1
    low = (index % _SUB + _SUB) << shift
    return low + ((1 << shift) - 1) / 2


class LatencyHistogram:
    """Latencies [ns] counted in fixed buckets (module docstring: resolution)."""

    def __init__(self) -> None:
        self.counts = np.zeros(_N_BUCKETS, dtype=np.int64)
        self.count = 0
        self.min_ns = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        if latency_ns < 0:
            raise ValueError(f"a latency is >= 0 ns, got {latency_ns}")
        v = int(latency_ns)
        self.counts[bucket_of(v)] += 1
        self.min_ns = min(self.min_ns, v) if self.count else v
        self.max_ns = max(self.max_ns, v)
        self.count += 1

    def percentile_ms(self, q: float) -> float | None:
        """The q-th percentile [ms] (np.percentile's linear interpolation over the buckets'
        midpoints); None without samples."""
        if not self.count:
            return None
        rank = q / 100.0 * (self.count - 1)
        lo, hi = int(np.floor(rank)), int(np.ceil(rank))
        cum = np.cumsum(self.counts)
        v_lo, v_hi = (min(max(bucket_midpoint_ns(int(np.searchsorted(cum, i, side="right"))), self.min_ns),
                          self.max_ns) for i in (lo, hi))
        return (v_lo + (rank - lo) * (v_hi - v_lo)) / 1e6
