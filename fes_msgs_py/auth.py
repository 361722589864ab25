"""Command authority at the application layer: a per-run secret and HMAC-SHA256 tags (no ROS).

The pip Fast DDS is built without DDS-Security, so any process on the domain can publish on
any topic.  Authority is therefore carried in the messages themselves (``docs/SAFETY.md``):

* ``fes-launch`` makes a per-run **key file** (:func:`new_key_file`: 32 random bytes as 64 hex
  characters, mode 0600); the nodes that need it get its path as parameter ``auth_key_file``.
  :func:`load_key` refuses a missing, malformed or group/world-readable file.
* Every message that can make stimulation happen carries a **tag**
  ``"fes-auth1 seq=<n> sent=<ns> [start=<ns> ]mac=<64 hex>"`` (in ``header.frame_id`` of the JointState
  topics, in the payload of ``fes/stimulator_control``):

  - ``seq``: the sender's sequence number, strictly increasing.  A sender starts at its wall
    clock in ns (:func:`initial_seq`), so a restarted sender continues above its old numbers;
  - ``sent``: the sender's clock [ns] when it signed (the node clock: sim time in lockstep,
    wall time in realtime), so the receiver judges the age on the same time base;
  - ``start`` (optional, between ``sent`` and ``mac``: ``"... sent=<ns> start=<ns> mac=..."``):
    the stamp [ns] that run time 0 has in the sender's time base - the plant's tick-0 stamp,
    which a realtime plant moves to the wall clock each time it republishes tick 0, so the
    nodes count the run from it (``fes_msgs_py.timebase.RunStart``) and not from an earlier copy;
  - ``mac``: HMAC-SHA256 with a key derived per purpose (:func:`purpose_key`: the topic), over
    purpose, header stamp, seq, sent, start (when given), names and every value as IEEE-754
    float64 (the message's own type, so the check is exact).

* A :class:`Verifier` rejects, with one reason each, an ``unsigned`` message, a ``malformed``
  tag, a ``bad_mac``, a ``replayed`` one (seq not above the last accepted), a ``stale`` one
  (``now - sent > max_age``) and a ``future`` one (``sent - now > max_future``).

On a ROS install with DDS-Security, SROS2 (a keystore, enclaves per node, governance with
``enable_join_access_control`` and permissions allowing ``stimulation/command`` only to the
controller's enclave) would replace the tags at the transport; the sequence and age checks
would still be needed against a misbehaving authorised node.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import hmac
import os
from pathlib import Path
import re
import secrets
import stat
import struct
import time
from typing import Sequence

from fes_msgs_py.stimulation import StimulationCommand

TAG_PREFIX = "fes-auth1"
KEY_BYTES = 32
_TAG = re.compile(r"^fes-auth1 seq=(\d{1,20}) sent=(-?\d{1,20})(?: start=(-?\d{1,20}))? mac=([0-9a-f]{64})$")

#: Purposes (one derived key each): the two stimulation topics and the driver's control topic.
COMMAND = "stimulation/command"
APPLIED = "stimulation/applied"
CONTROL = "fes/stimulator_control"

REASONS = ("unsigned", "malformed", "bad_mac", "replayed", "stale", "future")


class KeyFileError(ValueError):
    """The key file is missing, malformed or readable by others (one-line message)."""


def new_key_file(path: str | os.PathLike) -> Path:
    """Write a new random key to path (created 0600, never overwritten); returns the path."""
    p = Path(path)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(KEY_BYTES) + "\n")
    return p


def load_key(path: str | os.PathLike) -> bytes:
    """The key in path; KeyFileError when it is missing, not a regular file (a FIFO is never
    opened), not 64 hex characters, or readable by group or others (mode & 0o077)."""
    p = Path(path)
    if not str(path):
        raise KeyFileError("auth_key_file is empty: a key file is required (fes-launch makes one "
                           "per run; `fes-keygen PATH` makes one)")
    try:
        mode = p.stat().st_mode
        if not stat.S_ISREG(mode):       # a FIFO would block the read for ever, a device read for ever
            raise KeyFileError(f"auth_key_file {str(p)!r}: not a regular file (a key file is 64 hex characters "
                               "in a file, mode 0600)")
        text = p.read_text().strip()
    except OSError as exc:
        raise KeyFileError(f"auth_key_file {str(p)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise KeyFileError(f"auth_key_file {str(p)!r}: expected {2 * KEY_BYTES} hex characters, got binary "
                           "content") from None
    if mode & 0o077:
        raise KeyFileError(f"auth_key_file {str(p)!r}: mode {mode & 0o777:o} lets others read the key "
                           "(chmod 600)")
    if not re.fullmatch(r"[0-9a-f]{%d}" % (2 * KEY_BYTES), text):
        raise KeyFileError(f"auth_key_file {str(p)!r}: expected {2 * KEY_BYTES} hex characters")
    return bytes.fromhex(text)


def purpose_key(key: bytes, purpose: str) -> bytes:
    """The key for one purpose (a tag made for one topic is worthless on another)."""
    return hmac.new(key, b"fes-purpose:" + purpose.encode(), hashlib.sha256).digest()


def initial_seq() -> int:
    """A sender's first sequence number: its wall clock [ns] (above any earlier run's)."""
    return time.time_ns()


def _payload(purpose: str, stamp_ns: int, seq: int, sent_ns: int, names: Sequence[str],
             arrays: Sequence[Sequence[float]], start_ns: int | None = None) -> bytes:
    parts = [purpose.encode(), str(int(stamp_ns)).encode(), str(int(seq)).encode(), str(int(sent_ns)).encode(),
             "\x1f".join(names).encode()]
    if start_ns is not None:                # a tag without start authenticates exactly as before
        parts.append(f"start={int(start_ns)}".encode())
    for values in arrays:
        vals = list(values)
        parts.append(struct.pack(f"<{len(vals)}d", *vals))
    return b"\x1e".join(parts)


def mac_hex(pkey: bytes, purpose: str, stamp_ns: int, seq: int, sent_ns: int, names: Sequence[str],
            arrays: Sequence[Sequence[float]], start_ns: int | None = None) -> str:
    return hmac.new(pkey, _payload(purpose, stamp_ns, seq, sent_ns, names, arrays, start_ns),
                    hashlib.sha256).hexdigest()


def format_tag(seq: int, sent_ns: int, mac: str, start_ns: int | None = None) -> str:
    start = "" if start_ns is None else f" start={int(start_ns)}"
    return f"{TAG_PREFIX} seq={seq} sent={sent_ns}{start} mac={mac}"


def _fields(tag: str) -> tuple[int, int, str, int | None] | None:
    """(seq, sent_ns, mac, start_ns or None) of a well-formed tag, else None."""
    m = _TAG.match(tag) if isinstance(tag, str) else None
    if not m:
        return None
    return int(m.group(1)), int(m.group(2)), m.group(4), None if m.group(3) is None else int(m.group(3))


def parse_tag(tag: str) -> tuple[int, int, str] | None:
    """(seq, sent_ns, mac) of a well-formed tag, else None."""
    f = _fields(tag)
    return None if f is None else f[:3]


def tag_sent(tag: str) -> int | None:
    """The ``sent`` [ns] a well-formed tag carries, else None (not a tag).  Read it only from a
    message whose tag was verified (or whose publisher is trusted by name): the MAC covers it."""
    f = _fields(tag)
    return None if f is None else f[1]


def tag_start(tag: str) -> int | None:
    """The ``start`` [ns] a well-formed tag carries, else None (no start, or not a tag).  Read it
    only from a message whose tag was verified: the MAC covers it."""
    f = _fields(tag)
    return None if f is None else f[3]


class Signer:
    """Makes tags for one purpose; seq increases by one per tag from :func:`initial_seq`."""

    def __init__(self, key: bytes, purpose: str, seq_start: int | None = None) -> None:
        self.purpose = purpose
        self._pkey = purpose_key(key, purpose)
        self._seq = initial_seq() if seq_start is None else int(seq_start)

    def sign(self, stamp_ns: int, names: Sequence[str], arrays: Sequence[Sequence[float]], sent_ns: int,
             start_ns: int | None = None) -> str:
        """The tag of this content (start_ns: the run's start it announces, see the module doc)."""
        self._seq += 1
        return format_tag(self._seq, sent_ns, mac_hex(self._pkey, self.purpose, stamp_ns, self._seq, sent_ns,
                                                      names, arrays, start_ns), start_ns)


@dataclass
class VerifierCounts:
    """Accepted messages and rejections per reason (for diagnostics)."""

    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: {r: 0 for r in REASONS})
    last_reason: str = ""
    last_rejected_ns: int | None = None     # the receiver's clock at the last rejection [ns]

    def as_values(self, prefix: str) -> dict[str, str]:
        out = {f"{prefix}accepted": str(self.accepted),
               f"{prefix}rejected": str(sum(self.rejected.values()))}
        out.update({f"{prefix}rejected[{r}]": str(n) for r, n in self.rejected.items()})
        out[f"{prefix}last_rejection"] = self.last_reason
        return out


class Verifier:
    """Checks tags of one purpose: the MAC, a strictly increasing seq, and the age of ``sent``
    on the receiver's clock (max_age_s into the past, max_future_s into the future)."""

    def __init__(self, key: bytes, purpose: str, max_age_s: float, max_future_s: float,
                 instance: str | None = None) -> None:
        for name, v in (("max_age_s", max_age_s), ("max_future_s", max_future_s)):
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"{name} must be > 0 s, got {v!r}")
        self.purpose = purpose
        #: the receiver instance's nonce (:func:`new_nonce`): when set, the signed content's last
        #: name must be it, so a message signed for an earlier instance (a restarted driver) is refused
        self.instance = instance
        self._pkey = purpose_key(key, purpose)
        self.max_age_ns = round(max_age_s * 1e9)
        self.max_future_ns = round(max_future_s * 1e9)
        self.last_seq: int | None = None
        self.counts = VerifierCounts()

    def problem(self, tag: str, stamp_ns: int, names: Sequence[str], arrays: Sequence[Sequence[float]],
                now_ns: int) -> str | None:
        """None when the tag authorises this content now (and the seq is then consumed), else
        the reason (one of REASONS, with detail after ': '); every outcome is counted."""
        reason = self._judge(tag, stamp_ns, names, arrays, now_ns)
        if reason is None:
            self.counts.accepted += 1
            return None
        return self.reject(reason, now_ns)

    def reject(self, reason: str, now_ns: int) -> str:
        """Count a rejection found outside the tag check (reason: one of REASONS, then ': '
        and the detail, e.g. content that cannot be read); returns reason."""
        key = reason.split(":", 1)[0]
        self.counts.rejected[key] += 1
        self.counts.last_reason = reason
        self.counts.last_rejected_ns = int(now_ns)
        return reason

    def _judge(self, tag, stamp_ns, names, arrays, now_ns) -> str | None:
        if not tag:
            return "unsigned: no authentication tag"
        parsed = _fields(tag)
        if parsed is None:
            return "malformed: tag is not 'fes-auth1 seq=<n> sent=<ns> [start=<ns> ]mac=<hex>'"
        seq, sent, mac, start = parsed
        try:
            expected = mac_hex(self._pkey, self.purpose, stamp_ns, seq, sent, names, arrays, start)
        except (struct.error, TypeError, ValueError):
            return "malformed: content cannot be authenticated"
        if not hmac.compare_digest(expected, mac):
            return "bad_mac: signature does not match (wrong key or altered content)"
        if self.instance is not None and (not names or names[-1] != self.instance):
            got = names[-1] if names else ""
            return (f"replayed: signed for another instance (nonce {got[:12]!r}), this one's is "
                    f"{self.instance[:12]!r}...")
        if self.last_seq is not None and seq <= self.last_seq:
            return f"replayed: seq {seq} <= last accepted {self.last_seq}"
        age = int(now_ns) - sent
        if age > self.max_age_ns:
            return f"stale: sent {age / 1e9:.3f} s ago (max {self.max_age_ns / 1e9:g} s)"
        if -age > self.max_future_ns:
            return f"future: sent {-age / 1e9:.3f} s ahead of this clock (max {self.max_future_ns / 1e9:g} s)"
        self.last_seq = seq
        return None


def sign_stimulation(signer: Signer, cmd: StimulationCommand, sent_ns: int) -> str:
    """The tag of a stimulation command / applied message (stamp, channels and every value)."""
    return signer.sign(cmd.stamp_ns, cmd.channels, (cmd.pulse_width_us, cmd.frequency_hz, cmd.current_ma), sent_ns)


def stimulation_problem(verifier: Verifier, cmd: StimulationCommand, tag: str, now_ns: int) -> str | None:
    """Why the tag does not authorise this stimulation message now (None: it does)."""
    return verifier.problem(tag, cmd.stamp_ns, cmd.channels, (cmd.pulse_width_us, cmd.frequency_hz,
                                                                cmd.current_ma), now_ns)


CONTROL_OPS = ("reset_estop", "activate", "deactivate")
NONCE_BYTES = 16
_NONCE = re.compile(r"^[0-9a-f]{%d}$" % (2 * NONCE_BYTES))


def new_nonce() -> str:
    """A fresh random instance nonce (32 hex): a driver announces one at each start, and control
    operations sign it, so none signed for an earlier instance is accepted."""
    return secrets.token_hex(NONCE_BYTES)


def control_text(signer: Signer, op: str, nonce: str, sent_ns: int) -> str:
    """The ``fes/stimulator_control`` payload ``"<op> <nonce> <tag>"`` (op in CONTROL_OPS; nonce: the
    driver instance's, from its /diagnostics ``control_nonce``), the tag over op and nonce."""
    if op not in CONTROL_OPS:
        raise ValueError(f"op must be one of {CONTROL_OPS}, got {op!r}")
    if not _NONCE.match(nonce):
        raise ValueError(f"nonce must be {2 * NONCE_BYTES} hex characters, got {nonce!r}")
    return f"{op} {nonce} {signer.sign(0, (op, nonce), (), sent_ns)}"


def parse_control(text: str) -> tuple[str, str, str]:
    """(op, nonce, tag) of a control payload; op '' when the text has no known operation."""
    op, nonce, tag = (text.split(" ", 2) + ["", ""])[:3] if isinstance(text, str) else ("", "", "")
    return (op if op in CONTROL_OPS else ""), nonce, tag
