"""Sensor noise of the study and of fes-tune's scenarios (`NoisySensor`), a Measurement -> Measurement
model that the in-process run takes as its `sensor` (fes_sim.runner.run).

The compiled run (fes_sim.loop_kernel) applies the same model: `NoisySensor.draws` takes the
random numbers of a whole run from the generator in the order the per-tick calls would, the
kernel does the arithmetic of `__call__` per tick, and `NoisySensor.adopt` leaves the sensor's
state where the calls would have left it (tests/test_loop_kernel.py: the same bits).
"""
from __future__ import annotations

import math

import numpy as np

from fes_controller_node.strategy import Measurement
from fes_msgs_py.shoulder import ShoulderLoad


class NoisySensor:
    """Sensor noise as a real system sees it (MODEL.md "Findings already measured"), seeded.

    * joint angles: goniometer noise, Gaussian, sigma `angle_deg` [deg];
    * joint rates: differentiated from the noisy angles as a real controller does: backward
      difference at the control rate, optionally followed by a first-order low-pass at
      `rate_filter_hz` (None: none) - the plant's true rates are not used;
    * handle loads (CHRELMS's input): each component times (1 + e), e Gaussian with sigma
      `load_fraction` [-].
    """

    def __init__(self, angle_deg: float, load_fraction: float, seed: int, rate_hz: float = 100.0,
                 rate_filter_hz: float | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.angle, self.load = math.radians(angle_deg), float(load_fraction)
        self.dt = 1.0 / rate_hz
        self.alpha = 0.0 if rate_filter_hz is None else math.exp(-2.0 * math.pi * rate_filter_hz * self.dt)
        self.previous: np.ndarray | None = None
        self.rate = np.zeros(3)

    def __call__(self, m: Measurement) -> Measurement:
        a = np.asarray(m.joint_angle_rad) + self.rng.normal(0.0, self.angle, 3)
        raw = np.zeros(3) if self.previous is None else (a - self.previous) / self.dt
        self.previous = a
        self.rate = self.alpha * self.rate + (1.0 - self.alpha) * raw
        h = m.handle
        e = 1.0 + self.rng.normal(0.0, self.load, 3)
        handle = ShoulderLoad(h.force_x_n * e[0], h.force_y_n * e[1], h.moment_nm * e[2])
        return Measurement(m.t_s, tuple(a), tuple(self.rate), handle)

    def draws(self, ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """(angle noise [rad], load factors 1 + e [-]), each (ticks, 3): the numbers `ticks` calls
        draw, in their order (the generator is advanced as they would advance it)."""
        angle, factor = np.empty((ticks, 3)), np.empty((ticks, 3))
        for k in range(ticks):
            angle[k] = self.rng.normal(0.0, self.angle, 3)
            factor[k] = 1.0 + self.rng.normal(0.0, self.load, 3)
        return angle, factor

    def adopt(self, previous: np.ndarray | None, rate: np.ndarray) -> None:
        """The state after a compiled run: the last noisy angles [rad] (None: no tick) and rates [rad/s]."""
        self.previous = None if previous is None else previous.copy()
        self.rate = rate.copy()
