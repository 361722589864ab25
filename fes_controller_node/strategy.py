"""What a stimulation strategy sees and answers, and the baselines `none` and `open_loop`.

A strategy is called once per control tick with a `Measurement` (what the sensors of a real
neuroprosthesis give: joint angles and rates, the handle/shoulder load) and answers per-channel
pulse widths [µs] and frequencies [Hz] in `CHANNELS` order.  Angles follow
fes_msgs_py/joints.py (ankle + plantarflexion, knee + flexion, hip + extension).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Protocol

import numpy as np

from fes_msgs_py.channels import N_CHANNELS
from fes_msgs_py.joints import segment_from_joint
from fes_msgs_py.shoulder import ShoulderLoad
from fes_stimulator.limits import PULSE_WIDTH_CEILING_US

#: CHRELMS's H(z) (closed_loop.Chrelms), each times the loop gain K: "one" (H = 1), "integrator"
#: (K_I T / (1 - z^-1)), "lowpass" (first order, time constant tau_H: (1 - a) / (1 - a z^-1),
#: a = exp(-T / tau_H)); here, below the compiled strategies, so that the registry
#: (strategies.py) names them without loading them.
H_CHOICES = ("one", "integrator", "lowpass")
#: CHRELMS's two readings of Fig. 6(a) (MODEL.md "Strategies"): "deficit" M_d = M_est + H M_hat
#: (M_est: the moments of the controller's own last commanded activations), "proportional"
#: M_d = H M_hat.
STRUCTURES = ("deficit", "proportional")


@dataclass(frozen=True)
class Measurement:
    """Sensor values at tick time t_s [s]: joint angles [rad], rates [rad/s], handle load."""

    t_s: float
    joint_angle_rad: tuple[float, float, float]
    joint_rate_rad_s: tuple[float, float, float]
    handle: ShoulderLoad = ShoulderLoad()

    def __post_init__(self) -> None:
        for name in ("joint_angle_rad", "joint_rate_rad_s"):
            values = getattr(self, name)
            if len(values) != 3 or not all(map(math.isfinite, values)):
                raise ValueError(f"Measurement.{name} needs 3 finite values, got {values!r}")
        if not math.isfinite(self.t_s):
            raise ValueError(f"Measurement.t_s must be finite, got {self.t_s!r}")

    @property
    def theta_rad(self) -> np.ndarray:
        """Absolute segment angles (shank, thigh, HAT) [rad] from the joint angles."""
        return segment_from_joint(self.joint_angle_rad)

    @property
    def theta_dot_rad_s(self) -> np.ndarray:
        """Absolute segment rates [rad/s] from the joint rates."""
        return segment_from_joint(self.joint_rate_rad_s)


@dataclass(frozen=True)
class Stimulation:
    """A strategy's answer: pulse width [µs] and frequency [Hz] per channel (CHANNELS order)."""

    pulse_width_us: np.ndarray
    frequency_hz: np.ndarray
    #: strategy internals for plots and reports (e.g. moment deficits [N m]); not sent
    debug: dict[str, Any] = field(default_factory=dict)


class Strategy(Protocol):
    name: str
    #: True when `command` reads `Measurement.handle` (the graph then waits for handle_wrench)
    uses_handle_load: bool

    def command(self, m: Measurement) -> Stimulation: ...


class NoStimulation:
    """`none`: arm support only (paper Figs. 4, 5)."""

    name = "none"
    uses_handle_load = False

    def command(self, m: Measurement) -> Stimulation:
        return Stimulation(np.zeros(N_CHANNELS), np.zeros(N_CHANNELS))


@dataclass(frozen=True)
class OpenLoopParams:
    """`open_loop`: a time-triggered pattern (a baseline; not from the paper, which cites [10]).

    From `start_s` every channel ramps linearly over `ramp_s` to its pulse width and holds it,
    at `frequency_hz`: gluteal and quadriceps for hip and knee extension, triceps surae for
    ankle support; hamstrings and tibialis off.
    """

    start_s: float = 1.0                      # [s] roughly when the trunk lean ends
    ramp_s: float = 0.8                       # [s]
    pulse_width_us: tuple[float, ...] = (450.0, 450.0, 0.0, 350.0, 0.0)  # [µs] per channel
    frequency_hz: float = 30.0                # [Hz], as the paper's inverse model assumes

    def __post_init__(self) -> None:
        if len(self.pulse_width_us) != N_CHANNELS or any(not (0 <= p <= PULSE_WIDTH_CEILING_US)
                                                         for p in self.pulse_width_us):
            raise ValueError(f"OpenLoopParams.pulse_width_us needs {N_CHANNELS} values in "
                             f"[0, {PULSE_WIDTH_CEILING_US:g}] us, "
                             f"got {self.pulse_width_us!r}")
        for name in ("start_s", "ramp_s", "frequency_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"OpenLoopParams.{name} must be finite and >= 0, got {v!r}")


class OpenLoop:
    """`open_loop`: OpenLoopParams' pattern, independent of every measurement."""

    name = "open_loop"
    uses_handle_load = False

    def __init__(self, params: OpenLoopParams | None = None) -> None:
        self.params = params or OpenLoopParams()

    def command(self, m: Measurement) -> Stimulation:
        p = self.params
        ramp = 1.0 if p.ramp_s == 0 else min(max((m.t_s - p.start_s) / p.ramp_s, 0.0), 1.0)
        if m.t_s < p.start_s:
            ramp = 0.0
        pw = ramp * np.array(p.pulse_width_us)
        return Stimulation(pw, np.where(pw > 0, p.frequency_hz, 0.0))

