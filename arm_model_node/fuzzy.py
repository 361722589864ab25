"""The normalised fuzzy control plane of the voluntary arm model (paper Sec. II-B, Table I, Fig. 3).

Inputs: normalised deviation e = (actual - desired) / deviation normaliser and normalised
velocity v; output: normalised force or moment F in [-1, 1] (multiply by the limit).

* Linguistic sets (MODEL.md [assumed]): triangular memberships on [-1, 1]; deviation sets
  NB, NS, Z, PS, PB peak at -1, -0.5, 0, 0.5, 1; velocity sets N, Z, P at -1, 0, 1; output sets
  NB..PB at -1, -0.5, 0, 0.5, 1. Each triangle's feet are its neighbours' peaks; the outer input
  sets are shoulders (membership 1 beyond their peak).
* Inference: Table I's 15 rules, Mamdani min (AND, implication) - max (aggregation), centroid
  defuzzification on a discretised output universe.
* As in the paper (a look-up table from the MATLAB fuzzy toolbox), the plane is computed once on
  a grid over [-1, 1]^2 and interpolated bilinearly at run time. Inputs outside [-1, 1] are
  clipped to the table edge: the plane is flat there, which is the saturation of the normalised
  plane (the shoulder sets are already saturated, so this changes nothing but speed).
* Scaling (MODEL.md): the raw centroid peaks at about +-0.834 (+-5/6 for the continuous
  outer half-triangle NB/PB on [-1, 1]; 0.834 on the default discretised universe), reached
  only where NB/PB alone fires fully (|e| >= 1 or the corners); the table is divided by its
  largest magnitude so that its extreme output is exactly +-1, i.e. the controller can reach
  its force limit. Inner sets then sit at +-0.5 / 0.834 = +-0.60.

Table I maps a NEGATIVE deviation to a POSITIVE force: the plane is restoring,
F(e, 0) has the sign of -e, and odd, F(-e, -v) = -F(e, v). It is not monotone in e
everywhere: where two rules with the same output overlap (e.g. NS,P and Z,P both -> NS), max
aggregation lets their clipped set shrink and grow again, so F rises again by up to 0.063
(normalised) for |v| above about 0.1. Along v = 0 and at the rule peaks it is monotone.
"""
from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np

from fes_plant_node import solution_cache

#: Peaks of the deviation sets NB, NS, Z, PS, PB (MODEL.md [assumed]).
DEVIATION_PEAKS: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
#: Peaks of the velocity sets N, Z, P (MODEL.md [assumed]).
VELOCITY_PEAKS: tuple[float, ...] = (-1.0, 0.0, 1.0)
#: Peaks of the output sets NB, NS, Z, PS, PB (MODEL.md [assumed]).
OUTPUT_PEAKS: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)

_NB, _NS, _Z, _PS, _PB = range(5)
#: Table I: RULES[deviation set][velocity set] = output set. Rows NB, NS, Z, PS, PB of the
#: deviation; columns N, Z, P of the velocity (rule k of Table I is row (k-1)//3, column (k-1)%3).
RULES: tuple[tuple[int, int, int], ...] = (
    (_PB, _PB, _PB),  # rules 1-3:   deviation NB
    (_PB, _PS, _NS),  # rules 4-6:   deviation NS
    (_PS, _Z, _NS),   # rules 7-9:   deviation Z
    (_PS, _NS, _NB),  # rules 10-12: deviation PS
    (_NB, _NB, _NB),  # rules 13-15: deviation PB
)

#: Grid intervals per axis of the look-up table (step 2/100 = 0.02).
DEFAULT_GRID_INTERVALS = 100
#: Intervals of the discretised output universe [-1, 1] (step 0.002).
DEFAULT_OUTPUT_INTERVALS = 1000


def memberships(x: np.ndarray, peaks: tuple[float, ...]) -> np.ndarray:
    """Degrees [-] of x in the triangular sets with these peaks, shape x.shape + (len(peaks),).

    Each set is a triangle with its feet at the neighbouring peaks; the first and last are
    shoulders (degree 1 beyond their peak). The degrees of every x sum to 1.
    """
    x = np.asarray(x, dtype=float)[..., None]
    p = np.asarray(peaks, dtype=float)
    left = np.concatenate(([-np.inf], p[:-1]))
    right = np.concatenate((p[1:], [np.inf]))
    with np.errstate(invalid="ignore", divide="ignore"):
        rising = np.where(np.isinf(left), 1.0, (x - left) / (p - left))
        falling = np.where(np.isinf(right), 1.0, (right - x) / (right - p))
    return np.clip(np.minimum(rising, falling), 0.0, 1.0)


def _universe(intervals: int) -> np.ndarray:
    """Points on [-1, 1], exactly symmetric about 0: (2 i - n) / n, i = 0..n."""
    return (2.0 * np.arange(intervals + 1) - intervals) / intervals


def mamdani_centroid(deviation: np.ndarray, velocity: np.ndarray,
                     output_intervals: int = DEFAULT_OUTPUT_INTERVALS) -> np.ndarray:
    """Raw (unscaled) Mamdani output of Table I at normalised inputs [-], direct evaluation.

    Firing strength of a rule = min(deviation degree, velocity degree); each output set is
    clipped at the strongest rule that names it (min implication, max aggregation); the result
    is the centroid of the aggregated set on output_intervals + 1 points of [-1, 1].
    deviation and velocity broadcast together; the result has their broadcast shape.
    """
    e, v = np.broadcast_arrays(np.asarray(deviation, float), np.asarray(velocity, float))
    mu_e = memberships(e, DEVIATION_PEAKS)  # (..., 5)
    mu_v = memberships(v, VELOCITY_PEAKS)  # (..., 3)
    firing = np.minimum(mu_e[..., :, None], mu_v[..., None, :])  # (..., 5, 3)
    rules = np.asarray(RULES)
    strength = np.stack([np.max(np.where(rules == k, firing, 0.0), axis=(-2, -1))
                         for k in range(len(OUTPUT_PEAKS))], axis=-1)  # (..., 5)
    y = _universe(output_intervals)
    mu_y = memberships(y, OUTPUT_PEAKS)  # (n_y, 5)
    aggregated = np.max(np.minimum(strength[..., None, :], mu_y), axis=-1)  # (..., n_y)
    return np.sum(aggregated * y, axis=-1) / np.sum(aggregated, axis=-1)


def _raw_table(grid_intervals: int, output_intervals: int) -> np.ndarray:
    """mamdani_centroid on the grid (deviation along axis 0), from the solution cache when
    computed before (about a second of numpy at every arm model start otherwise)."""
    grid = _universe(grid_intervals)
    key = solution_cache.problem_key("fuzzy_plane", [grid_intervals, output_intervals],
                                     sources=(Path(__file__).resolve(),))
    return solution_cache.cached(key, lambda: np.stack([mamdani_centroid(e, grid, output_intervals) for e in grid]))


class ControlPlane:
    """Table I's control plane as a look-up table with bilinear interpolation (Fig. 3).

    grid_intervals: table intervals per axis over [-1, 1]; output_intervals: resolution of the
    output universe used to build it. Call with normalised deviation and velocity [-]; returns
    the normalised force [-] in [-1, 1].
    """

    def __init__(self, grid_intervals: int = DEFAULT_GRID_INTERVALS,
                 output_intervals: int = DEFAULT_OUTPUT_INTERVALS) -> None:
        for name, value in (("grid_intervals", grid_intervals),
                            ("output_intervals", output_intervals)):
            if not isinstance(value, int) or value < 2 or value % 2:
                raise ValueError(f"ControlPlane.{name} must be an even int >= 2, got {value!r}")
        self.grid_intervals = grid_intervals
        self.output_intervals = output_intervals
        self.grid = _universe(grid_intervals)
        raw = _raw_table(grid_intervals, output_intervals)
        # The rule table is odd; remove summation rounding (~1e-16) so F(-e,-v) = -F(e,v) and
        # F(0, 0) = 0 exactly.
        raw = 0.5 * (raw - raw[::-1, ::-1])
        #: Largest magnitude of the raw centroid [-] (about 0.833): the scaling to +-1.
        self.raw_peak = float(np.max(np.abs(raw)))
        #: table[i, j] = F(grid[i], grid[j]) [-], deviation along axis 0, velocity along axis 1.
        self.table = raw / self.raw_peak
        self._half = 0.5 * grid_intervals
        self._rows = self.table.tolist()

    def direct(self, deviation: float, velocity: float) -> float:
        """Mamdani evaluation without the table, scaled like it [-] (for tests)."""
        return float(mamdani_centroid(deviation, velocity, self.output_intervals)) / self.raw_peak

    def __call__(self, deviation: float, velocity: float) -> float:
        """Normalised output [-] at normalised deviation and velocity [-] (clipped to [-1, 1]).

        Pure-Python bilinear interpolation (no numpy per call); the result is a convex
        combination of table values, the final clip only removes a possible 1-ulp rounding
        excess. NaN raises ValueError.
        """
        if deviation != deviation or velocity != velocity:  # NaN
            raise ValueError(f"ControlPlane inputs must not be NaN, got deviation={deviation!r}, "
                             f"velocity={velocity!r}")
        return lookup(self._rows, self._half, self.grid_intervals, deviation, velocity)


def lookup(rows, half: float, n: int, deviation: float, velocity: float) -> float:
    """The bilinear look-up of ControlPlane.__call__ [-] in rows (rows[i][j] = the table at grid
    point i of the deviation, j of the velocity; n intervals per axis, half = n / 2), inputs
    clipped to [-1, 1] (the saturation), the result to [-1, 1].  Plain Python that numba also
    compiles (arm_model_node.kernels: the same source, so the compiled run's plane is this one).
    Comparisons instead of min/max calls: this is the arm model's hot path."""
    last = n - 1
    u = (deviation + 1.0) * half
    if u <= 0.0:
        i, fi = 0, 0.0
    elif u >= n:
        i, fi = last, 1.0
    else:
        i = int(u)
        fi = u - i
    w = (velocity + 1.0) * half
    if w <= 0.0:
        j, fj = 0, 0.0
    elif w >= n:
        j, fj = last, 1.0
    else:
        j = int(w)
        fj = w - j
    row0, row1 = rows[i], rows[i + 1]
    low = row0[j] + fj * (row0[j + 1] - row0[j])
    out = low + fi * (row1[j] + fj * (row1[j + 1] - row1[j]) - low)
    if out > 1.0:
        return 1.0
    if out < -1.0:
        return -1.0
    return out


@cache
def default_plane() -> ControlPlane:
    """The shared default plane, built on first use (about a second) and cached."""
    return ControlPlane()
