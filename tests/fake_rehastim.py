"""An emulated RehaStim 2 (ScienceMode 2, channel list mode) on a pseudo-terminal, for tests.

Written from the protocol description (ScienceMode 2 - Description and Protocol; pysciencemode's
docstrings cite its sections), independently of ``fes_stimulator.sciencemode``, so a test can
catch an encoder bug on either side:

* frame: ``0xF0 | 0x81, checksum ^ 0x55 | 0x81, length ^ 0x55 | data section | 0x0F``; in the
  data section (packet number, command, command data) ``0x81, b ^ 0x55`` stands for ``b``;
  checksum = CRC-8 (x^8 + x^2 + x + 1, init 0) and length of the data section as sent.
  A frame with a wrong length or checksum is counted and not answered.
* the device sends *Init* (1, data: version) every 50 ms until the host answers *InitAck* (2)
  (the 50 ms and the 1 s host timeout below are assumed: the protocol PDF was not readable
  here; framing, stuffing, checksum and command layouts follow pysciencemode's cited sections);
* *InitChannelListMode* (30): low-frequency factor, active channels (bit n-1 = electrode n),
  low-frequency channels, inter-pulse interval ``(ms - 1.5) * 2``, main interval (2 bytes,
  11 bits, ``1 + 0.5 code`` ms, >= 8 ms), channel execution -> ack 31 (0, or -2 parameter error);
* *StartChannelListMode* (32): per active electrode in ascending order mode, pulse width
  (2 bytes, us), current (mA) -> ack 33; the output holds until the next update;
* *StopChannelListMode* (34) -> ack 35, output off; *Watchdog* (4): keep-alive, no answer;
* no packet from the host for ``host_timeout_s`` while stimulating: the device stops itself.

What would reach the electrodes is recorded: every update (time, electrode -> (pulse width
[us], current [mA])), ``pulses()`` expands them into single pulses at the main interval, and
``out_of_limits`` counts every value outside pulse width 0 or 20-500 us, current 0-130 mA, and
updates closer than 20 ms.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
import select
import threading
import time
import tty

F_START, F_STOP, F_STUFF, F_KEY = 0xF0, 0x0F, 0x81, 0x55


def crc8_07(data: bytes) -> int:
    crc = 0
    for byte in data:
        for bit in range(7, -1, -1):
            top = ((crc >> 7) ^ (byte >> bit)) & 1
            crc = ((crc << 1) & 0xFF) ^ (0x07 if top else 0)
    return crc


def stuff(raw: bytes) -> bytes:
    out = bytearray()
    for b in raw:
        out += bytes([F_STUFF, b ^ F_KEY]) if b in (F_START, F_STOP, F_STUFF) else bytes([b])
    return bytes(out)


def frame(packet_number: int, command: int, data: bytes = b"") -> bytes:
    section = stuff(bytes([packet_number, command]) + data)
    return bytes([F_START, F_STUFF, crc8_07(section) ^ F_KEY, F_STUFF, len(section) ^ F_KEY]) + section + bytes([F_STOP])


@dataclass
class Update:
    t: float                                   # time.monotonic() of arrival [s]
    channels: dict[int, tuple[int, int]]       # electrode -> (pulse width [us], current [mA])
    why: str = "update"                        # update | stop | host silent
    sent_after: float = 0.0                    # the host wrote it after this [s, monotonic]: the port was empty then


#: SCHED_FIFO priority of the device's reader thread: above every node of the graph
#: (fes_graph's per-node priorities), as a device's firmware is not starved by its host's load.
READER_PRIORITY = 90


def _realtime_reader() -> bool:
    """Run the calling thread (the device's loop) SCHED_FIFO, so the arrival times the safety
    tests bound (watchdog, e-stop, self-stop) are the device's, not a busy machine's; False where
    the privilege is missing (then a loaded machine may delay the readings)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(READER_PRIORITY))
    except (PermissionError, OSError):
        return False
    return True


#: The device's shortest update spacing [s] (20 ms), less 1 ms for the serial line.
MIN_SPACING_S = 0.020 - 0.001


def spacing_breach(previous: Update | None, arrival: float) -> str | None:
    """The breach of the update spacing by an update arriving at `arrival` after `previous`, or
    None: the host wrote the two at most (arrival - previous.sent_after) apart, so only that bound
    under MIN_SPACING_S proves a breach; a reader that took them late and bunched proves none."""
    if previous is None:
        return None
    gap_max = arrival - previous.sent_after
    return f"update at most {1000 * gap_max:.1f} ms after the last" if gap_max < MIN_SPACING_S else None


@dataclass
class FakeRehaStim2:
    host_timeout_s: float = 1.0
    answer: bool = True                        # False: a port where no device ever answers
    refuse_updates: bool = False               # True: answer every update with parameter error
    mute_after_init: bool = False              # True: answers Init, then never acknowledges
    port: str = ""
    connected: bool = False
    main_interval_ms: float | None = None
    active: tuple[int, ...] = ()
    updates: list[Update] = field(default_factory=list)
    packets: list[tuple[float, int, int]] = field(default_factory=list)  # (t, packet number, command)
    bad_frames: int = 0
    out_of_limits: list[str] = field(default_factory=list)
    keepalives: int = 0
    realtime: bool = False                     # its reader runs SCHED_FIFO (see _realtime_reader)

    def __post_init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._stimulating = False
        self._last_rx = time.monotonic()
        self._frame_sent_after = self._last_rx     # see _run: when the port was last known empty
        self._thread = threading.Thread(target=self._run, name="fake-rehastim2", daemon=True)
        self._thread.start()

    # -- recording ------------------------------------------------------------------------
    def output_at(self, k: int = -1) -> dict[int, tuple[int, int]]:
        with self._lock:
            return dict(self.updates[k].channels) if self.updates else {}

    def first_zero_after(self, t: float) -> float | None:
        """Arrival time of the first all-off output (update, stop or self-stop) after t."""
        with self._lock:
            for u in self.updates:
                if u.t >= t and all(pw == 0 or i == 0 for pw, i in u.channels.values()):
                    return u.t
        return None

    def pulses(self, until: float) -> list[tuple[float, int, int, int]]:
        """(time, electrode, pulse width [us], current [mA]) of every pulse up to `until`."""
        out = []
        with self._lock:
            ups = list(self.updates)
        step = (self.main_interval_ms or 0) / 1000.0
        for k, u in enumerate(ups):
            end = ups[k + 1].t if k + 1 < len(ups) else until
            t = u.t
            while step > 0 and t < end:
                out += [(t, e, pw, i) for e, (pw, i) in sorted(u.channels.items()) if pw > 0 and i > 0]
                t += step
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    # -- device ---------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        os.write(self._master, data)

    def _record(self, channels: dict[int, tuple[int, int]], why: str) -> None:
        now = time.monotonic()
        with self._lock:
            self.updates.append(Update(now, channels, why, self._frame_sent_after if why == "update" else now))

    def _run(self) -> None:
        """The device's loop.  Arrival times are the reader's, so a reader the machine starves sees
        updates bunched; for the 20-ms spacing each frame also keeps when the port was last known
        empty (``sent_after``: the end of a read that drained it, before the frame's first byte),
        so the host's write time lies in [sent_after, arrival] whatever the reader's delays."""
        self.realtime = _realtime_reader()
        buf = bytearray()
        last_init = 0.0
        n_init = 0
        drained_at = time.monotonic()      # the end of the last read that left the port empty
        buf_sent_after = drained_at        # the same, before the first byte now in buf
        while not self._stop.is_set():
            now = time.monotonic()
            if self.answer and not self.connected and now - last_init > 0.05:
                self._send(frame(n_init % 256, 1, bytes([0x01])))
                n_init += 1
                last_init = now
            if self._stimulating and now - self._last_rx > self.host_timeout_s:
                self._stimulating = False
                self._record({e: (0, 0) for e in self.active}, "host silent")
            ready, _, _ = select.select([self._master], [], [], 0.005)
            if not ready:
                drained_at = time.monotonic()          # nothing there: the port was empty until now
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            if not buf:
                buf_sent_after = drained_at
            buf += chunk
            if len(chunk) < 4096:
                drained_at = time.monotonic()
            while True:     # start byte, 0x81 checksum 0x81 length (always escaped), data, stop byte
                start = buf.find(bytes([F_START]))
                end = buf.find(bytes([F_STOP]), start + 5) if start >= 0 else -1
                if end < 0:
                    break
                raw, buf = bytes(buf[start:end + 1]), buf[end + 1:]
                self._frame_sent_after = buf_sent_after
                if self.answer:
                    self._on_frame(raw)

    def _on_frame(self, raw: bytes) -> None:
        self._last_rx = time.monotonic()
        if len(raw) < 8 or raw[1] != F_STUFF or raw[3] != F_STUFF:
            self.bad_frames += 1
            return
        section = raw[5:-1]
        if (raw[2] ^ F_KEY) != crc8_07(section) or (raw[4] ^ F_KEY) != len(section):
            self.bad_frames += 1
            return
        data = bytearray()
        k = 0
        while k < len(section):
            if section[k] == F_STUFF and k + 1 < len(section):
                data.append(section[k + 1] ^ F_KEY)
                k += 2
            else:
                data.append(section[k])
                k += 1
        number, cmd, body = data[0], data[1], bytes(data[2:])
        with self._lock:
            self.packets.append((self._last_rx, number, cmd))
        if cmd == 2:
            self.connected = True
        elif self.mute_after_init:
            return
        elif cmd == 4:
            self.keepalives += 1
        elif cmd == 30:
            self._send(frame(number, 31, bytes([self._init(body) & 0xFF])))
        elif cmd == 32:
            self._send(frame(number, 33, bytes([self._update(body) & 0xFF])))
        elif cmd == 34:
            if self._stimulating:
                self._record({e: (0, 0) for e in self.active}, "stop")
            self._stimulating = False
            self._send(frame(number, 35, bytes([0])))
        else:
            self._send(frame(number, 3))            # UnknownCommand

    def _init(self, body: bytes) -> int:
        if len(body) != 7:
            return -2
        lff, mask, lf_mask, ipi, hi, lo, _execution = body
        code = (hi << 8) | lo
        main_ms = 1.0 + 0.5 * code
        if lff > 7 or lf_mask & ~mask or ipi > 31 or code > 2048 or main_ms < 8.0 or mask == 0:
            return -2
        self.main_interval_ms = main_ms
        self.active = tuple(e for e in range(1, 9) if mask >> (e - 1) & 1)
        self._stimulating = False
        return 0

    def _update(self, body: bytes) -> int:
        if self.refuse_updates:
            return -2
        if self.main_interval_ms is None or len(body) != 4 * len(self.active):
            return -3 if self.main_interval_ms is None else -2
        channels = {}
        for k, e in enumerate(self.active):
            mode, hi, lo, current = body[4 * k:4 * k + 4]
            pw = (hi << 8) | lo
            if mode > 2 or pw > 500 or current > 130:
                self.out_of_limits.append(f"electrode {e}: mode {mode}, {pw} us, {current} mA")
                return -2
            if 0 < pw < 20:
                self.out_of_limits.append(f"electrode {e}: {pw} us raised to 20 us by the device")
                pw = 20
            channels[e] = (pw, current)
        with self._lock:
            prev = [u for u in self.updates if u.why == "update"]
        breach = spacing_breach(prev[-1] if prev else None, time.monotonic())
        if breach:
            self.out_of_limits.append(breach)
        self._stimulating = True
        self._record(channels, "update")
        return 0


def main() -> int:
    """Run the emulated device until Ctrl-C, for a driver started by hand (docs/HARDWARE.md):
    prints its port, then at the end what reached the electrodes."""
    import signal
    device = FakeRehaStim2()
    print(f"fake RehaStim 2 on {device.port} (Ctrl-C to stop)", flush=True)
    try:
        signal.sigwait({signal.SIGINT, signal.SIGTERM})
    finally:
        device.close()
    last = device.updates[-1].channels if device.updates else {}
    print(f"fake RehaStim 2: {len(device.updates)} outputs, {device.keepalives} keep-alives, "
          f"{device.bad_frames} bad frames, {len(device.out_of_limits)} outside the device limits; last output "
          + (", ".join(f"electrode {e}: {pw} us {i} mA" for e, (pw, i) in sorted(last.items())) or "none"))
    return 0


if __name__ == "__main__":
    import signal as _signal
    _signal.pthread_sigmask(_signal.SIG_BLOCK, {_signal.SIGINT, _signal.SIGTERM})   # for sigwait
    raise SystemExit(main())
