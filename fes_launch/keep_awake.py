"""``fes-launch --keep-awake``: keep the CPUs from halting while a run lasts (docs/REALTIME.md).

An idle CPU halts, and waking it for the next tick costs time no priority removes: on this
project's 2-core VM milliseconds (a halted vCPU is descheduled by the host), on a laptop tens to
hundreds of microseconds (deep C-states).  Two ways out, both opt-in, both costing power:

* ``dma-latency``: hold ``/dev/cpu_dma_latency`` open at 0 µs (the PM QoS request ``cyclictest``
  makes): the cpuidle governor then keeps every CPU in its shallowest idle state.  Works where
  there is a cpuidle driver (bare metal, a laptop); on a VM whose cpuidle driver is ``none`` it
  changes nothing (the guest's halt is the host's business).  Needs write access to the device
  (root).
* ``idle-spinners``: one busy loop per CPU of the run at ``SCHED_IDLE`` (below every normal
  process: it takes only what nobody else wants), so no CPU ever halts: the wake-up becomes a
  preemption.  Works on a VM too; each CPU then draws full power for the length of the run.
"""
from __future__ import annotations

import os
import struct
import sys
from typing import IO

from fes_launch.processes import ProcessGroup

KEEP_AWAKE = ("off", "dma-latency", "idle-spinners")
DMA_LATENCY_DEVICE = "/dev/cpu_dma_latency"
#: One idle spinner: pinned to its CPU, SCHED_IDLE, spinning until signalled.
_SPINNER = ("import os, sys; cpu = int(sys.argv[1]); os.sched_setaffinity(0, {cpu}); "
            "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\nwhile True: pass")


class KeepAwake:
    """The chosen way held from :meth:`start` to :meth:`stop` (spinners live in the run's
    process group, so they also stop with it and die with fes-launch)."""

    def __init__(self, how: str, cpus: tuple[int, ...] | None) -> None:
        if how not in KEEP_AWAKE:
            raise ValueError(f"keep-awake {how!r}: must be one of {', '.join(KEEP_AWAKE)}")
        self.how = how
        self.cpus = cpus if cpus is not None else tuple(sorted(os.sched_getaffinity(0)))
        self._device: IO[bytes] | None = None

    def start(self, group: ProcessGroup, env: dict[str, str], log_dir: os.PathLike) -> str | None:
        """Start it; a line saying what it holds (None when off).  OSError when the device cannot
        be written (the caller refuses the run: it was asked for explicitly)."""
        if self.how == "dma-latency":
            self._device = open(DMA_LATENCY_DEVICE, "wb", buffering=0)
            self._device.write(struct.pack("i", 0))        # held while the file stays open
            return f"{DMA_LATENCY_DEVICE} held at 0 us"
        if self.how == "idle-spinners":
            for cpu in self.cpus:
                group.start([sys.executable, "-c", _SPINNER, str(cpu)], env=env, name=f"keep_awake_{cpu}",
                            log_path=os.path.join(log_dir, f"keep_awake_{cpu}.log"))
            return f"{len(self.cpus)} SCHED_IDLE spinners on CPU {','.join(map(str, self.cpus))}"
        return None

    def stop(self) -> None:
        """Release the device (the spinners stop with the run's process group)."""
        if self._device is not None:
            self._device.close()
            self._device = None
