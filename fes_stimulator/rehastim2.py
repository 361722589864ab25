"""RehaStim 2 stimulator backend on ``pysciencemode`` (ScienceMode 2, channel list mode; no ROS).

What reaches the device is what passed the SafetyGate, mapped and checked once more:

* **Channels -> electrodes** (``electrodes``: ``"gluteal:1,quadriceps:2,..."``, 1..8, unique),
  each at its calibrated fixed current (``fes_stimulator.calibration``: ``max_ma``); the
  pulse width [us] is the command's, rounded to the device's 1 us.  A channel that is off
  (pulse width, frequency or current 0) gets 0 us *and* 0 mA (the device raises 0 < pw < 20 us
  to 20 us, so the current is what switches it off).
* **Limits** (:meth:`Rehastim2Backend.limits`): the node's limits tightened to the device's,
  ``DeviceLimits.rehastim2()``: pulse width 0 or 20-500 us, 0-130 mA, 1-50 Hz, updates >= 20 ms.
* **Frequency policy**, decided when the backend is built: one main interval for every channel,
  the realisable one nearest ``frequency_hz`` (``sciencemode.frequency_policy``: 30 Hz ->
  33.5 ms = 29.85 Hz), reported by :meth:`start`, or a refusal (ValueError) when it is more
  than ``frequency_tolerance_hz`` off.  A command asking another frequency on an active
  channel is rejected by :meth:`problems` (never changed).
* **I/O in one worker thread**: :meth:`apply` only stores the command in a one-slot
  latest-wins mailbox (never waits on the serial line); the worker sends an update when the
  output changed, at most every ``update_period_s`` (a newer command supersedes a waiting one,
  counted), checks each acknowledgement, and sends the keep-alive (ScienceMode *Watchdog*)
  only while fresh commands arrive (an :meth:`apply` within ``keepalive_s``).  pysciencemode's
  own keep-alive thread, which would keep a device stimulating for a hung host, is not started.
  A refused update or a *StimulationError* latches ``error``: :meth:`problems` then rejects
  every command and only zero output is sent from then on (the node must be restarted).
* :meth:`start` connects within ``startup_timeout_s`` or raises :class:`DeviceTimeout`;
  :meth:`stop` sends a zero update and *StopChannelListMode*, disconnects, closes the port and
  joins the worker and the library's ack thread; it is idempotent.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import threading
import time
from typing import Mapping

from fes_msgs_py.channels import CHANNELS

from .calibration import Calibration, load_calibration
from fes_msgs_py.stimulation import StimulationCommand
from .limits import DeviceLimits
from .sciencemode import (INIT_CHANNEL_LIST_MODE, START_CHANNEL_LIST_MODE, STOP_CHANNEL_LIST_MODE,
                          DeviceError, FrequencyPolicy, check_ack, frequency_policy)

ELECTRODES = range(1, 9)


class DeviceTimeout(RuntimeError):
    """No RehaStim 2 answered on the port within the start-up timeout."""


def parse_electrodes(text: str) -> dict[str, int]:
    """``"gluteal:1,quadriceps:2,..."`` -> {channel: electrode 1..8}; ValueError naming the entry."""
    out: dict[str, int] = {}
    for item in (s.strip() for s in str(text).split(",") if s.strip()):
        name, sep, num = item.partition(":")
        if not sep or name.strip() not in CHANNELS or not num.strip().isdigit() or int(num) not in ELECTRODES:
            raise ValueError(f"rehastim2.electrodes: entry {item!r} must be <channel>:<1..8> with a channel of {list(CHANNELS)}")
        if name.strip() in out:
            raise ValueError(f"rehastim2.electrodes: channel {name.strip()!r} given twice")
        out[name.strip()] = int(num)
    if sorted(out) != sorted(CHANNELS):
        raise ValueError(f"rehastim2.electrodes: every channel needs an electrode, missing {[c for c in CHANNELS if c not in out]}")
    if len(set(out.values())) != len(out):
        raise ValueError(f"rehastim2.electrodes: two channels on one electrode in {text!r}")
    return out


@dataclass(frozen=True)
class Rehastim2Settings:
    """The backend's settings (node parameters ``rehastim2.<name>``)."""

    port: str
    electrodes: dict[str, int]
    calibration: Calibration
    frequency_hz: float = 30.0            # [Hz] the strategy's stimulation frequency
    frequency_tolerance_hz: float = 0.5   # [Hz] largest accepted |realised - requested|
    startup_timeout_s: float = 3.0        # [s] for the device's Init and the channel init
    keepalive_s: float = 0.5              # [s] keep-alive period, and how fresh an apply must be
    update_period_s: float = 0.020        # [s] shortest time between two updates (ScienceMode 2)

    @classmethod
    def from_params(cls, values: Mapping[str, object]) -> "Rehastim2Settings":
        """From ``{name: value}`` (node parameters without the prefix); ValueError naming a bad one."""
        if not str(values.get("port", "")):
            raise ValueError("rehastim2.port: the serial port of the RehaStim 2 is required (e.g. /dev/ttyUSB0)")
        return cls(str(values["port"]), parse_electrodes(str(values.get("electrodes", ""))),
                   load_calibration(str(values.get("calibration_file", ""))),
                   **{k: float(values[k]) for k in ("frequency_hz", "frequency_tolerance_hz", "startup_timeout_s",
                                                    "keepalive_s") if k in values})


def _link_class():
    """pysciencemode's Rehastim2 with the keep-alive left to the backend and the last ack kept."""
    from pysciencemode import Rehastim2

    class Rehastim2Link(Rehastim2):
        def __init__(self, port: str, created: list) -> None:
            created.append(self)            # so a start-up timeout can close the port under it
            self.last_packet = b""
            super().__init__(port=port, show_log=False)

        def _start_watchdog(self) -> None:  # no unconditional keep-alive thread
            self.reha_connected = True

        def _stop_watchdog(self) -> None:
            self.reha_connected = False

        def _get_last_ack(self, init: bool = False):
            self.last_packet = super()._get_last_ack(init)
            return self.last_packet

        def library_threads(self) -> list[threading.Thread]:
            t = getattr(self, "_RehastimGeneric__thread_catch_ack", None)   # started by Rehastim2()
            return [t] if t is not None else []

    return Rehastim2Link


class Rehastim2Backend:
    """StimulatorBackend for a RehaStim 2; see the module docstring."""

    name = "rehastim2"

    def __init__(self, settings: Rehastim2Settings) -> None:
        self.settings = settings
        dev = DeviceLimits.rehastim2()
        self.policy: FrequencyPolicy = frequency_policy(settings.frequency_hz, settings.frequency_tolerance_hz)
        if not dev.frequency_min_hz <= settings.frequency_hz <= dev.frequency_max_hz:
            raise ValueError(f"rehastim2.frequency_hz must be in [{dev.frequency_min_hz:g}, "
                             f"{dev.frequency_max_hz:g}] Hz, got {settings.frequency_hz!r}")
        self._order = sorted(CHANNELS, key=settings.electrodes.__getitem__)   # ascending electrode
        self._cv = threading.Condition()
        self._pending: StimulationCommand | None = None
        self._stopping = False
        self._stopped = False
        self._last_apply = -math.inf
        self._last_send = -math.inf
        self._sent: tuple | None = None
        self._link = None
        self._worker: threading.Thread | None = None
        self.error = ""
        self.counts = {"applied": 0, "updates_sent": 0, "unchanged": 0, "superseded": 0,
                       "keepalives_sent": 0, "device_errors": 0}
        self.report = f"rehastim2 on {settings.port}: {self.policy.describe()}"

    # -- StimulatorBackend -------------------------------------------------------------------
    def limits(self, requested: DeviceLimits) -> DeviceLimits:
        """requested tightened to the RehaStim 2's limits."""
        dev = DeviceLimits.rehastim2()
        return DeviceLimits(
            pulse_width_max_us=min(requested.pulse_width_max_us, dev.pulse_width_max_us),
            pulse_width_min_nonzero_us=max(requested.pulse_width_min_nonzero_us, dev.pulse_width_min_nonzero_us),
            current_max_ma=min(requested.current_max_ma, dev.current_max_ma),
            frequency_min_hz=max(requested.frequency_min_hz, dev.frequency_min_hz),
            frequency_max_hz=min(requested.frequency_max_hz, dev.frequency_max_hz),
            min_update_period_s=max(requested.min_update_period_s, self.settings.update_period_s))

    def problems(self, cmd: StimulationCommand) -> list[str]:
        out = []
        for ch, pw, f, i in zip(cmd.channels, cmd.pulse_width_us, cmd.frequency_hz, cmd.current_ma):
            if pw > 0 and f > 0 and i > 0 and f != self.policy.requested_hz:
                out.append(f"frequency_hz[{ch}]: the RehaStim 2 runs one main interval for every channel "
                           f"(configured {self.policy.requested_hz:g} Hz), got {f!r}")
        if self.error:
            out.append(f"device: {self.error}")
        return out

    def device_channels(self, cmd: StimulationCommand) -> tuple[tuple[int, int, int], ...]:
        """(electrode, pulse width [us], current [mA]) in ascending electrode order."""
        out = []
        for ch in self._order:
            pw, f, i = cmd.channel(ch)
            on = pw > 0 and f > 0 and i > 0
            out.append((self.settings.electrodes[ch], round(pw) if on else 0,
                        round(self.settings.calibration.channels[ch].max_ma) if on else 0))
        return tuple(out)

    def start(self) -> str:
        """Connect, initialise channel list mode at the policy's main interval, start the worker."""
        created: list = []
        result: dict = {}
        zero = tuple((self.settings.electrodes[c], 0, 0) for c in self._order)

        def connect() -> None:
            try:
                link = _link_class()(self.settings.port, created)
                link.init_channel(stimulation_interval=self.policy.main_interval_ms,
                                  list_channels=self._device_list(zero), low_frequency_factor=0)
                check_ack(bytes(link.last_packet), INIT_CHANNEL_LIST_MODE)
                result["link"] = link
            except Exception as exc:
                result["error"] = exc

        t = threading.Thread(target=connect, name="rehastim2-connect", daemon=True)
        t.start()
        t.join(self.settings.startup_timeout_s)
        if t.is_alive():
            for link in created:
                self._close(link, hung=True)
            t.join(1.0)
            raise DeviceTimeout(f"rehastim2: no RehaStim 2 answered on {self.settings.port} within "
                                f"{self.settings.startup_timeout_s:g} s (switched on, in ScienceMode, right port?)")
        if "error" in result:
            for link in created:
                self._close(link, hung=False)
            exc = result["error"]
            raise DeviceError(f"rehastim2 on {self.settings.port}: {type(exc).__name__}: {' '.join(str(exc).split())}")
        self._link = result["link"]
        self._worker = threading.Thread(target=self._run, name="rehastim2-io", daemon=True)
        self._worker.start()
        return f"{self.report}; currents {self.settings.calibration.describe()}"

    def apply(self, cmd: StimulationCommand) -> None:
        """Hand cmd to the worker (latest wins); returns at once."""
        with self._cv:
            if self._pending is not None:
                self.counts["superseded"] += 1
            self._pending = cmd
            self._last_apply = time.monotonic()
            self.counts["applied"] += 1
            self._cv.notify()

    def stop(self) -> None:
        """Zero, stop and release the device; join every thread (idempotent)."""
        with self._cv:
            if self._stopped:
                return
            self._stopped = self._stopping = True
            self._cv.notify()
        if self._worker is not None:
            self._worker.join(2.0)
        if self._link is not None:
            self._close(self._link, hung=self._worker is not None and self._worker.is_alive())
        if self._worker is not None:
            self._worker.join(2.0)

    def fault(self) -> str:
        """The latched device error ('' while the device works): the port vanished, or the device
        refused an update."""
        return f"rehastim2 on {self.settings.port}: {self.error}" if self.error else ""

    def status(self) -> dict[str, str]:
        with self._cv:
            values = {f"rehastim2_{k}": str(v) for k, v in self.counts.items()}
        values["rehastim2_policy"] = self.policy.describe()
        values["rehastim2_error"] = self.error
        return values

    # -- worker ------------------------------------------------------------------------------
    def _device_list(self, spec):
        from pysciencemode import Channel, Device, Modes
        return [Channel(mode=Modes.SINGLE, no_channel=e, amplitude=i, pulse_width=pw, device_type=Device.Rehastim2)
                for e, pw, i in spec]

    def _take(self, timeout_s: float) -> tuple[StimulationCommand | None, bool, bool]:
        with self._cv:
            self._cv.wait_for(lambda: self._pending is not None or self._stopping, timeout=timeout_s)
            cmd, self._pending = self._pending, None
            fresh = time.monotonic() - self._last_apply <= self.settings.keepalive_s
            return cmd, self._stopping, fresh

    def _run(self) -> None:
        link = self._link
        try:
            while True:
                cmd, stopping, fresh = self._take(self.settings.keepalive_s / 4)
                if cmd is not None:
                    wait = self._last_send + self.settings.update_period_s - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                        newer, stopping, _ = self._take(0.0)
                        cmd = newer or cmd
                    try:
                        self._update(link, cmd)
                    except DeviceError as exc:   # refused: latched, later commands rejected, zero still sent
                        self._fail(exc)
                if fresh and time.monotonic() - self._last_send >= self.settings.keepalive_s:
                    from pysciencemode.utils import packet_construction
                    link.send_generic_packet("Watchdog", packet_construction(link.packet_count, "Watchdog"))
                    self._last_send = time.monotonic()
                    self.counts["keepalives_sent"] += 1
                if stopping:
                    with self._cv:
                        if self._pending is not None:
                            continue
                    link.end_stimulation()
                    check_ack(bytes(link.last_packet), STOP_CHANNEL_LIST_MODE)
                    return
        except Exception as exc:          # the link is dead: reported, every command rejected
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        self.error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        self.counts["device_errors"] += 1

    def _update(self, link, cmd: StimulationCommand) -> None:
        spec = self.device_channels(cmd)
        if self.error:                    # fail closed: after a device error only zero goes out
            spec = tuple((e, 0, 0) for e, _, _ in spec)
        if spec == self._sent:
            self.counts["unchanged"] += 1
            return
        link.start_stimulation(upd_list_channels=self._device_list(spec))
        self._last_send = time.monotonic()
        check_ack(bytes(link.last_packet), START_CHANNEL_LIST_MODE)
        self._sent = spec
        self.counts["updates_sent"] += 1

    @staticmethod
    def _close(link, hung: bool) -> None:
        """Disconnect, close the port (first, when a library read loop hangs on it), join threads."""
        port = getattr(link, "port", None)      # absent if the port never opened
        if hung and port is not None:
            port.close()               # the library's read loop then raises and its caller ends
        if hasattr(link, "stimulation_active"):
            link.disconnect()
        for t in link.library_threads():
            t.join(2.0)
        if port is not None and port.is_open:
            port.close()
