"""Open, validate and read MCAP bags (ours or rosbag2's), tolerating truncated files.

The reader scans the file linearly, record by record, instead of trusting the summary at the
end: a bag whose recorder was killed has no summary, and everything up to the last complete
record is still good data. Each chunk is decompressed and its CRC checked; the scan stops at
the first incomplete or corrupt record.

* :func:`open_bag` / :class:`BagReader` - validation with :class:`BagError` for a missing,
  empty, non-MCAP, truncated (``strict=True``) or corrupt file; ``reader.complete`` tells
  whether the file was closed properly, ``reader.dropped_bytes`` how much of its tail was
  unreadable.
* :meth:`BagReader.messages` - :class:`BagMessage` (topic, type, log/publish time [ns], raw
  CDR bytes), in file order (which is log-time order for bags from ``bags.recorder``).
* :meth:`BagReader.decoded` / :func:`deserialize` - rclpy message objects (needs rclpy).
* :func:`recover` - rewrite the readable part of a truncated bag as a complete bag.

No rclpy import at module level.
"""
from __future__ import annotations

import io
import json
import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import Iterable, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Metadata, Schema, Statistics

MAGIC = b"\x89MCAP0\r\n"
_REC_HDR = struct.Struct("<BQ")
_MSG_HDR = struct.Struct("<HIQQ")
_CHUNK_HDR = struct.Struct("<QQQI")


class BagError(Exception):
    """A bag cannot be read (or, in strict mode, is not complete); the message says why."""


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    type: str
    count: int
    message_encoding: str
    offered_qos_profiles: str            # YAML string as stored
    type_hash: str
    schema_encoding: str
    schema_text: str

    def qos_profiles(self) -> list[dict]:
        """``offered_qos_profiles`` parsed to a list of dicts ([] if absent)."""
        if not self.offered_qos_profiles.strip():
            return []
        import yaml
        try:
            data = yaml.safe_load(self.offered_qos_profiles)
        except yaml.YAMLError as exc:
            raise BagError(f"topic {self.topic!r}: offered_qos_profiles is not YAML: {exc}")
        return list(data or [])


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes = field(repr=False)
    sequence: int = 0


@dataclass
class _Scan:
    profile: str = ""
    library: str = ""
    schemas: dict = field(default_factory=dict)       # id -> Schema
    channels: dict = field(default_factory=dict)      # id -> Channel
    counts: dict = field(default_factory=dict)        # channel id -> n
    metadata: dict = field(default_factory=dict)      # name -> dict (last record wins)
    attachments: list = field(default_factory=list)   # (name, media_type, data)
    statistics: Statistics | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: int = 0
    complete: bool = False
    good_bytes: int = 0       # offset just after the last complete record
    problem: str = ""         # why the scan stopped early ('' if complete)


def _read_exact(f, n: int) -> bytes:
    data = f.read(n)
    return data if data is not None else b""


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    if compression == "zstd":
        try:
            import zstandard
        except ImportError:
            raise BagError("chunk is zstd-compressed but the 'zstandard' package is not "
                           "installed") from None
        return zstandard.decompress(data, max_output_size=size)
    raise BagError(f"unsupported chunk compression {compression!r}")


def _parse(cls, body: bytes):
    return cls.read(ReadDataStream(io.BytesIO(body)))


def _iter_records(f, size: int, scan: _Scan) -> Iterator[tuple[int, bytes]]:
    """Top-level records (opcode, body) after the magic; sets scan.complete/problem/good_bytes."""
    pos = len(MAGIC)
    scan.good_bytes = pos
    while True:
        hdr = _read_exact(f, _REC_HDR.size)
        if not hdr:
            scan.problem = f"file ends at byte {pos} without a footer (recording not closed)"
            return
        if len(hdr) < _REC_HDR.size:
            scan.problem = f"incomplete record header at byte {pos}"
            return
        opcode, length = _REC_HDR.unpack(hdr)
        if pos + _REC_HDR.size + length > size:
            scan.problem = (f"record (opcode 0x{opcode:02x}, {length} bytes) at byte {pos} "
                            f"runs past the end of the file ({size} bytes)")
            return
        body = _read_exact(f, length)
        pos += _REC_HDR.size + length
        yield opcode, body
        scan.good_bytes = pos
        if opcode == Opcode.FOOTER:
            tail = _read_exact(f, len(MAGIC))
            if tail != MAGIC:
                scan.problem = f"footer at byte {pos - length - 9} not followed by the magic"
                return
            scan.good_bytes = pos + len(MAGIC)
            scan.complete = True
            return


def _chunk_records(body: bytes, offset: int) -> Iterator[tuple[int, bytes]]:
    start_t, end_t, usize, ucrc = _CHUNK_HDR.unpack_from(body, 0)
    p = _CHUNK_HDR.size
    (clen,) = struct.unpack_from("<I", body, p)
    p += 4
    compression = body[p:p + clen].decode("utf-8")
    p += clen
    (dlen,) = struct.unpack_from("<Q", body, p)
    p += 8
    if p + dlen > len(body):
        raise BagError(f"chunk at byte {offset}: data length {dlen} exceeds the record")
    data = _decompress(compression, body[p:p + dlen], usize)
    if len(data) != usize:
        raise BagError(f"chunk at byte {offset}: {len(data)} bytes after decompression, "
                       f"expected {usize}")
    if ucrc and zlib.crc32(data) != ucrc:
        raise BagError(f"chunk at byte {offset}: CRC mismatch (corrupt data)")
    q = 0
    while q < len(data):
        if q + 9 > len(data):
            raise BagError(f"chunk at byte {offset}: incomplete inner record")
        opcode, length = _REC_HDR.unpack_from(data, q)
        q += 9
        if q + length > len(data):
            raise BagError(f"chunk at byte {offset}: inner record exceeds the chunk")
        yield opcode, data[q:q + length]
        q += length


def _scan(path: str, on_message=None) -> _Scan:
    """Scan the whole file. ``on_message(channel, schema, log, pub, data, seq)`` per message."""
    scan = _Scan()
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic {head[:8]!r})")

        def handle(opcode: int, body: bytes, offset: int) -> None:
            if opcode == Opcode.MESSAGE:
                cid, seq, log, pub = _MSG_HDR.unpack_from(body, 0)
                ch = scan.channels.get(cid)
                if ch is None:
                    raise BagError(f"message at byte {offset} on unknown channel {cid}")
                scan.counts[cid] = scan.counts.get(cid, 0) + 1
                scan.start_ns = log if scan.start_ns is None else min(scan.start_ns, log)
                scan.end_ns = log if scan.end_ns is None else max(scan.end_ns, log)
                if on_message is not None:
                    on_message(ch, scan.schemas.get(ch.schema_id), log, pub,
                               body[_MSG_HDR.size:], seq)
            elif opcode == Opcode.SCHEMA:
                s = _parse(Schema, body)
                scan.schemas.setdefault(s.id, s)
            elif opcode == Opcode.CHANNEL:
                c = _parse(Channel, body)
                scan.channels.setdefault(c.id, c)

        for opcode, body in _iter_records(f, size, scan):
            offset = scan.good_bytes
            try:
                if opcode == Opcode.HEADER:
                    rs = ReadDataStream(io.BytesIO(body))
                    scan.profile = rs.read_prefixed_string()
                    scan.library = rs.read_prefixed_string()
                elif opcode == Opcode.CHUNK:
                    for op, inner in list(_chunk_records(body, offset)):
                        handle(op, inner, offset)
                    scan.chunks += 1
                elif opcode in (Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL):
                    handle(opcode, body, offset)
                elif opcode == Opcode.METADATA:
                    m = _parse(Metadata, body)
                    scan.metadata[m.name] = dict(m.metadata)
                elif opcode == Opcode.ATTACHMENT:
                    a = _parse(Attachment, body)
                    scan.attachments.append((a.name, a.media_type, a.data))
                elif opcode == Opcode.STATISTICS:
                    scan.statistics = _parse(Statistics, body)
            except BagError as exc:
                scan.problem = str(exc)
                scan.complete = False
                break
            except (struct.error, UnicodeDecodeError, ValueError, EOFError) as exc:
                scan.problem = f"corrupt record (opcode 0x{opcode:02x}) at byte {offset}: {exc}"
                scan.complete = False
                break
    return scan


class BagReader:
    """A validated bag. Construct with :func:`open_bag`."""

    def __init__(self, path: str | os.PathLike, strict: bool = False):
        self.path = os.fspath(path)
        self.strict = strict
        if not os.path.exists(self.path):
            raise BagError(f"{self.path}: no such file")
        if os.path.isdir(self.path):
            mcaps = sorted(p for p in os.listdir(self.path) if p.endswith(".mcap"))
            if len(mcaps) != 1:
                raise BagError(f"{self.path}: a directory, expected one .mcap file in it, "
                               f"found {len(mcaps)}")
            self.path = os.path.join(self.path, mcaps[0])
        self.size_bytes = os.path.getsize(self.path)
        if self.size_bytes == 0:
            raise BagError(f"{self.path}: empty file (0 bytes)")
        if self.size_bytes < len(MAGIC):
            with open(self.path, "rb") as f:
                head = f.read()
            if MAGIC.startswith(head):
                raise BagError(f"{self.path}: truncated MCAP file ({self.size_bytes} bytes, "
                               f"not even the magic)")
            raise BagError(f"{self.path}: not an MCAP file")
        try:
            scan = _scan(self.path)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot read: {exc}") from None
        if not scan.library and not scan.profile and scan.good_bytes <= len(MAGIC):
            raise BagError(f"{self.path}: MCAP magic but no readable header record "
                           f"({scan.problem})")
        if scan.complete and scan.statistics is not None:
            n = sum(scan.counts.values())
            if scan.statistics.message_count != n:
                raise BagError(f"{self.path}: summary says {scan.statistics.message_count} "
                               f"messages, the data section has {n} (corrupt file)")
        self._scan = scan
        self.complete = scan.complete
        self.problem = scan.problem
        self.readable_bytes = scan.good_bytes
        self.dropped_bytes = self.size_bytes - scan.good_bytes
        if strict and not self.complete:
            raise BagError(f"{self.path}: truncated or corrupt: {scan.problem}; "
                           f"{self.readable_bytes} of {self.size_bytes} bytes readable, "
                           f"{self.message_count} messages")
        self.profile = scan.profile
        self.library = scan.library
        self.chunk_count = scan.chunks

    # -- summary -----------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        out = {}
        for cid, ch in sorted(self._scan.channels.items()):
            s = self._scan.schemas.get(ch.schema_id)
            out[ch.topic] = TopicInfo(
                topic=ch.topic, type=s.name if s else "", count=self._scan.counts.get(cid, 0),
                message_encoding=ch.message_encoding,
                offered_qos_profiles=ch.metadata.get("offered_qos_profiles", ""),
                type_hash=ch.metadata.get("topic_type_hash", ""),
                schema_encoding=s.encoding if s else "",
                schema_text=s.data.decode("utf-8", "replace") if s else "")
        return out

    @property
    def message_count(self) -> int:
        return sum(self._scan.counts.values())

    @property
    def start_ns(self) -> int | None:
        return self._scan.start_ns

    @property
    def end_ns(self) -> int | None:
        return self._scan.end_ns

    @property
    def duration_ns(self) -> int:
        s, e = self._scan.start_ns, self._scan.end_ns
        return 0 if s is None else e - s

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (``rosbag2`` = rosbag2's serialized BagMetadata)."""
        return {k: dict(v) for k, v in self._scan.metadata.items()}

    @property
    def attachments(self) -> list[tuple[str, str, bytes]]:
        """(name, media_type, data) of each attachment."""
        return list(self._scan.attachments)

    def run_config(self) -> dict:
        """The run configuration: metadata ``run_config`` with JSON-looking values decoded."""
        out = {}
        for k, v in self._scan.metadata.get("run_config", {}).items():
            try:
                out[k] = json.loads(v)
            except ValueError:
                out[k] = v
        return out

    # -- messages ----------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Every readable message (file order), optionally only the given topics."""
        wanted = None if topics is None else set(topics)
        batch: list[BagMessage] = []

        def on_message(ch, schema, log, pub, data, seq):
            if wanted is None or ch.topic in wanted:
                batch.append(BagMessage(ch.topic, schema.name if schema else "", log, pub,
                                        bytes(data), seq))

        # scan chunk by chunk: yield what each record produced before reading on
        size = os.path.getsize(self.path)
        scan = _Scan()
        with open(self.path, "rb") as f:
            f.read(len(MAGIC))
            for opcode, body in _iter_records(f, size, scan):
                if opcode in (Opcode.CHUNK, Opcode.MESSAGE, Opcode.SCHEMA, Opcode.CHANNEL):
                    records = (_chunk_records(body, scan.good_bytes)
                               if opcode == Opcode.CHUNK else [(opcode, body)])
                    try:
                        for op, inner in records:
                            if op == Opcode.SCHEMA:
                                s = _parse(Schema, inner)
                                scan.schemas.setdefault(s.id, s)
                            elif op == Opcode.CHANNEL:
                                c = _parse(Channel, inner)
                                scan.channels.setdefault(c.id, c)
                            elif op == Opcode.MESSAGE:
                                cid, seq, log, pub = _MSG_HDR.unpack_from(inner, 0)
                                ch = scan.channels[cid]
                                on_message(ch, scan.schemas.get(ch.schema_id), log, pub,
                                           inner[_MSG_HDR.size:], seq)
                    except (BagError, struct.error, KeyError, ValueError):
                        return   # same stopping point as the validation scan
                    yield from batch
                    batch.clear()

    def decoded(self, topics: Iterable[str] | None = None):
        """(BagMessage, rclpy message object) pairs; needs rclpy and the message packages."""
        for m in self.messages(topics):
            yield m, deserialize(m.type, m.data)

    def summary(self) -> dict:
        """A JSON-able summary (what ``fes-bag-info --json`` prints)."""
        return {
            "path": self.path, "size_bytes": self.size_bytes, "profile": self.profile,
            "library": self.library, "complete": self.complete, "problem": self.problem,
            "readable_bytes": self.readable_bytes, "dropped_bytes": self.dropped_bytes,
            "chunks": self.chunk_count, "message_count": self.message_count,
            "start_ns": self.start_ns, "end_ns": self.end_ns, "duration_ns": self.duration_ns,
            "topics": [{"topic": t.topic, "type": t.type, "count": t.count,
                        "serialization_format": t.message_encoding,
                        "offered_qos_profiles": t.offered_qos_profiles,
                        "type_hash": t.type_hash} for t in self.topics.values()],
            "metadata": {k: v for k, v in self.metadata.items() if k != "rosbag2"},
            "attachments": [{"name": n, "media_type": mt, "size_bytes": len(d)}
                            for n, mt, d in self.attachments],
        }


def open_bag(path: str | os.PathLike, strict: bool = False) -> BagReader:
    """Open and validate a bag; raises :class:`BagError` with a clear reason."""
    return BagReader(path, strict=strict)


def message_class(type_name: str):
    """The rclpy message class for ``pkg/msg/Type`` (importlib; rosidl_runtime_py is absent)."""
    import importlib
    from .msgdefs import split_type
    pkg, ns, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {type_name!r} is not importable here: {exc}") from None


def deserialize(type_name: str, data: bytes):
    """CDR bytes -> rclpy message object."""
    from rclpy.serialization import deserialize_message
    return deserialize_message(data, message_class(type_name))


def recover(src: str | os.PathLike, dst: str | os.PathLike) -> BagReader:
    """Copy the readable part of ``src`` (e.g. a bag whose recorder was killed) to a complete
    bag ``dst`` (same topics, QoS metadata, schemas, metadata records, attachments)."""
    from .writer import BagWriter
    r = open_bag(src)
    w = BagWriter(dst, max_chunk_interval_s=None)
    try:
        for t in r.topics.values():
            w.add_topic(t.topic, t.type, t.offered_qos_profiles, type_hash=t.type_hash,
                        schema_text=t.schema_text)
        for name, data in r.metadata.items():
            if name != "rosbag2":
                w.add_metadata(name, data)
        for name, media_type, data in r.attachments:
            w.add_attachment(name, data, media_type)
        if not r.complete:
            w.add_metadata("recovered", {"source": os.path.basename(r.path),
                                         "problem": r.problem,
                                         "dropped_bytes": str(r.dropped_bytes)})
        for m in r.messages():
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns, m.sequence)
    finally:
        w.close()
    return open_bag(dst, strict=True)
