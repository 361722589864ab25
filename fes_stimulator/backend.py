"""Stimulator backends: where an applied command goes (no ROS).

:class:`StimulatorBackend` is the seam between the safety gate and a device, in the manner of
ros2_control's mock vs real hardware; the node picks one by its ``backend`` parameter.
:class:`SimBackend` hands each applied command to an optional callback.
``rehastim2`` (:class:`fes_stimulator.rehastim2.Rehastim2Backend`) drives a Hasomed RehaStim 2
through ``pysciencemode``; its settings are the node parameters ``rehastim2.*``.  Whatever the
backend, ``stimulation/applied`` is published from what the gate delivered (the driver's
``on_output``), not by the backend.
"""
from __future__ import annotations

from typing import Callable, Mapping, Protocol, runtime_checkable

from fes_msgs_py.stimulation import StimulationCommand
from .limits import DeviceLimits
from .rehastim2 import Rehastim2Backend, Rehastim2Settings


@runtime_checkable
class StimulatorBackend(Protocol):
    """Something that delivers stimulation.  Commands reaching it already passed the gate."""

    name: str

    def limits(self, requested: DeviceLimits) -> DeviceLimits:
        """The limits the gate must use: requested, tightened to the device's."""
        ...

    def start(self) -> str:
        """Connect to the device (configure time); a one-line report, or an exception saying why not."""
        ...

    def status(self) -> dict[str, str]:
        """Backend key/values for diagnostics."""
        ...

    def fault(self) -> str:
        """Why the device can no longer be trusted to deliver (gone, refused), '' while it works."""
        ...

    def problems(self, cmd: StimulationCommand) -> list[str]:
        """Device-specific reasons to reject cmd beyond DeviceLimits (empty = fine)."""
        ...

    def apply(self, cmd: StimulationCommand) -> None:
        """Deliver cmd (all channels) from now on."""
        ...

    def stop(self) -> None:
        """Stop all output and release the device (idempotent)."""
        ...


class SimBackend:
    """Simulation backend: every applied command goes to ``on_apply`` (the node publishes it)."""

    name = "sim"

    def __init__(self, on_apply: Callable[[StimulationCommand], None] | None = None) -> None:
        self._on_apply = on_apply
        self.stopped = False
        self.last_applied: StimulationCommand | None = None
        self.applied_count = 0

    def limits(self, requested: DeviceLimits) -> DeviceLimits:
        return requested

    def start(self) -> str:
        return "sim: no device"

    def status(self) -> dict[str, str]:
        return {}

    def fault(self) -> str:
        return ""

    def problems(self, cmd: StimulationCommand) -> list[str]:
        return []

    def apply(self, cmd: StimulationCommand) -> None:
        self.stopped = False
        self.last_applied = cmd
        self.applied_count += 1
        if self._on_apply is not None:
            self._on_apply(cmd)

    def stop(self) -> None:
        self.stopped = True


BACKENDS: dict[str, type] = {"sim": SimBackend, "rehastim2": Rehastim2Backend}


def make_backend(name: str, on_apply: Callable[[StimulationCommand], None] | None = None,
                 settings: Mapping[str, object] | None = None) -> StimulatorBackend:
    """Backend by parameter value (settings: a device backend's, see Rehastim2Settings.from_params);
    ValueError naming the value if unknown or if a setting is bad."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {name!r}")
    if name == "rehastim2":
        return Rehastim2Backend(Rehastim2Settings.from_params(settings or {}))
    return SimBackend(on_apply)
