"""MCAP bag writer in the layout of rosbag2's MCAP storage plugin (no rclpy).

What a file written here contains (what ``rosbag2_storage_mcap`` writes in Jazzy):

* Header: profile ``ros2``, library ``fes-bags <version>; mcap <version>``.
* One Schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full
  concatenated ``.msg`` text (:func:`bags.msgdefs.full_text`).
* One Channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (the YAML
  rosbag2 writes with metadata version 9: a sequence of maps with string enums, see
  :func:`qos_profiles_yaml`) and ``topic_type_hash`` (``RIHS01_...``, '' if unknown).
* Messages in chunks (uncompressed by default, like rosbag2), message indexes after each chunk.
* Metadata records: whatever :meth:`BagWriter.add_metadata` was given (the run's
  configuration), and at close the record ``rosbag2`` with key ``serialized_metadata`` (the
  rosbag2 ``BagMetadata`` YAML, version 9), as rosbag2 writes at close.
* Summary at close: repeated schemas and channels, statistics, chunk/metadata/attachment
  indexes, summary offsets.

Crash safety: the file is written through an unbuffered sink, so every finished chunk is in
the OS page cache at once and survives a SIGKILL of the writing process. A chunk is finished
when it exceeds ``chunk_size`` bytes or when it is older than ``max_chunk_interval_s`` (checked
on every write and by :meth:`BagWriter.flush_if_stale`, which a recorder calls from a timer).
Defaults: 32 KiB / 0.2 s. A 100 Hz graph of the 12 contract topics writes roughly 150-250 KiB/s,
so a SIGKILL loses at most ~0.2 s of data (the open chunk), plus what was still queued in DDS.
"""
from __future__ import annotations

from contextlib import contextmanager
import io
import os
from pathlib import Path
import shutil
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version
from typing import Iterable, Iterator, Mapping

from mcap.writer import CompressionType, Writer

from . import msgdefs

DEFAULT_CHUNK_SIZE = 32 * 1024          # bytes (rosbag2's MCAP default is 768 KiB)
DEFAULT_MAX_CHUNK_INTERVAL_S = 0.2      # wall seconds a chunk may stay open
ROSBAG2_METADATA_VERSION = 9            # Jazzy
ROS_DISTRO = "jazzy"

# RMW_DURATION_INFINITE as rosbag2 writes it: {sec: 9223372036, nsec: 854775807}
INFINITE_NS = 9223372036854775807
_QOS_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan",
             "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions")
_ENUMS = {
    "history": {"system_default", "keep_last", "keep_all", "unknown"},
    "reliability": {"system_default", "reliable", "best_effort", "unknown", "best_available"},
    "durability": {"system_default", "transient_local", "volatile", "unknown",
                   "best_available"},
    "liveliness": {"system_default", "automatic", "manual_by_topic", "unknown",
                   "best_available"},
}


def _pkg_version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


LIBRARY = f"fes-bags {_pkg_version('fes-standing-up')}; mcap {_pkg_version('mcap')}"


def default_qos_dict() -> dict:
    """rosbag2's default offer (rclcpp default: keep_last 10, reliable, volatile)."""
    return {"history": "keep_last", "depth": 10, "reliability": "reliable",
            "durability": "volatile", "deadline": {"sec": 0, "nsec": 0},
            "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
            "liveliness_lease_duration": {"sec": 0, "nsec": 0},
            "avoid_ros_namespace_conventions": False}


def duration_dict(ns: int) -> dict:
    """Duration [ns] -> ``{'sec': ..., 'nsec': ...}`` as rosbag2 writes rmw_time_t."""
    if ns < 0:
        raise ValueError(f"duration ns must be >= 0, got {ns}")
    return {"sec": int(ns // 1_000_000_000), "nsec": int(ns % 1_000_000_000)}


def _check_qos(q: Mapping) -> dict:
    missing = [k for k in _QOS_KEYS if k not in q]
    if missing:
        raise ValueError(f"QoS profile is missing {missing}: {dict(q)!r}")
    for key, allowed in _ENUMS.items():
        if q[key] not in allowed:
            raise ValueError(f"QoS {key} must be one of {sorted(allowed)}, got {q[key]!r}")
    return {k: q[k] for k in _QOS_KEYS}


def qos_profiles_yaml(profiles: Iterable[Mapping]) -> str:
    """The ``offered_qos_profiles`` string: what rosbag2 (yaml-cpp ``YAML::Dump``) writes.

    Example for one profile::

        - history: keep_last
          depth: 10
          reliability: reliable
          durability: volatile
          deadline:
            sec: 9223372036
            nsec: 854775807
          ...
          avoid_ros_namespace_conventions: false

    An empty list gives ``[]`` (yaml-cpp's dump of an empty sequence).
    """
    profiles = [_check_qos(p) for p in profiles]
    if not profiles:
        return "[]"
    lines = []
    for p in profiles:
        first = True
        for key in _QOS_KEYS:
            prefix = "- " if first else "  "
            first = False
            value = p[key]
            if isinstance(value, Mapping):
                lines.append(f"{prefix}{key}:")
                lines.append(f"    sec: {int(value['sec'])}")
                lines.append(f"    nsec: {int(value['nsec'])}")
            elif isinstance(value, bool):
                lines.append(f"{prefix}{key}: {'true' if value else 'false'}")
            else:
                lines.append(f"{prefix}{key}: {value}")
    return "\n".join(lines)


@contextmanager
def replacing(path: str | os.PathLike) -> Iterator[Path]:
    """A path to write a bag to that ends as ``path`` only when the block completes.

    The file is written under its final name in a fresh folder beside ``path`` and moved onto
    ``path`` at the end, so its rosbag2 metadata (``relative_file_paths``) names the file it ends
    as; on an error ``path`` is left untouched and the folder removed."""
    final = Path(path)
    folder = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        yield folder / final.name
        os.replace(folder / final.name, final)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class _UnbufferedSink:
    """File sink without a user-space buffer: each record goes to the OS as it is written.

    (mcap's Writer wraps a RawIOBase in a BufferedWriter, whose buffer a SIGKILL would lose;
    this object is not a RawIOBase, so it is used as it is.)
    """

    def __init__(self, path: str):
        self._f = io.FileIO(path, "w")
        self.bytes_written = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        self.bytes_written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


_COMPRESSION = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4,
                "zstd": CompressionType.ZSTD}


class BagWriter:
    """Write a rosbag2-style MCAP file.

    >>> w = BagWriter("run.mcap")                       # doctest: +SKIP
    >>> w.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_dict])
    >>> w.write("/joint_states", cdr_bytes, log_time_ns=..., publish_time_ns=...)
    >>> w.add_metadata("run_config", {"seed": "1"})
    >>> w.close()

    ``chunk_size`` [bytes] and ``max_chunk_interval_s`` [wall s] bound what a crash loses
    (see module doc). ``compression``: 'none' (rosbag2's default), 'lz4' or 'zstd' (needs the
    ``zstandard`` package).
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_chunk_interval_s: float | None = DEFAULT_MAX_CHUNK_INTERVAL_S,
                 compression: str = "none", library: str = LIBRARY):
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if max_chunk_interval_s is not None and max_chunk_interval_s <= 0:
            raise ValueError(f"max_chunk_interval_s must be > 0 s, got {max_chunk_interval_s}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}, "
                             f"got {compression!r}")
        self.path = os.fspath(path)
        self.chunk_size = chunk_size
        self.max_chunk_interval_s = max_chunk_interval_s
        self._sink = _UnbufferedSink(self.path)
        self._mcap = Writer(self._sink, chunk_size=chunk_size,
                            compression=_COMPRESSION[compression])
        self._mcap.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, dict] = {}
        self.counts: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._chunk_opened: float | None = None   # monotonic time of the open chunk's 1st msg
        self._closed = False

    # -- topics ------------------------------------------------------------------------------
    def add_topic(self, topic: str, type_name: str, qos_profiles: Iterable[Mapping] | str = (),
                  *, type_hash: str | None = None, schema_text: str | None = None) -> int:
        """Register a topic (once); returns its channel id.

        ``qos_profiles``: the publishers' offered profiles as dicts (keys of
        :func:`default_qos_dict`) or an already serialized YAML string. ``schema_text``
        overrides the ``.msg`` lookup (for types not installed here).
        """
        self._check_open()
        if topic in self._channels:
            if self._topics[topic]["type"] != type_name:
                raise ValueError(f"topic {topic!r} already registered with type "
                                 f"{self._topics[topic]['type']!r}, not {type_name!r}")
            return self._channels[topic]
        type_name = msgdefs.normalize_type(type_name)
        if type_name not in self._schemas:
            if schema_text is None:
                try:
                    schema_text, encoding = msgdefs.full_text(type_name), "ros2msg"
                except msgdefs.DefinitionNotFoundError:
                    schema_text, encoding = "", ""   # rosbag2 writes 'unknown'; readers cope
            else:
                encoding = "ros2msg"
            self._schemas[type_name] = self._mcap.register_schema(
                name=type_name, encoding=encoding, data=schema_text.encode("utf-8"))
        if isinstance(qos_profiles, str):
            qos_yaml, qos_list = qos_profiles, None
        else:
            qos_list = [_check_qos(q) for q in qos_profiles]
            qos_yaml = qos_profiles_yaml(qos_list)
        if type_hash is None:
            type_hash = msgdefs.type_hash(type_name)
        cid = self._mcap.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": type_hash})
        self._channels[topic] = cid
        self._topics[topic] = {"type": type_name, "qos": qos_list, "qos_yaml": qos_yaml,
                               "type_hash": type_hash}
        self.counts[topic] = 0
        return cid

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    # -- data --------------------------------------------------------------------------------
    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, sequence: int = 0) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` = receive time [ns]."""
        self._check_open()
        cid = self._channels.get(topic)
        if cid is None:
            raise ValueError(f"topic {topic!r} not registered (call add_topic first)")
        if log_time_ns < 0:
            raise ValueError(f"log_time_ns must be >= 0, got {log_time_ns}")
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        before = self._sink.bytes_written
        self._mcap.add_message(channel_id=cid, log_time=int(log_time_ns), data=bytes(data),
                               publish_time=int(publish_time_ns), sequence=sequence)
        self.counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns,
                                                                         log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)
        now = time.monotonic()
        if self._sink.bytes_written != before:      # the size limit closed a chunk
            self._chunk_opened = None
        elif self._chunk_opened is None:
            self._chunk_opened = now
        elif (self.max_chunk_interval_s is not None
              and now - self._chunk_opened >= self.max_chunk_interval_s):
            self.flush()

    def flush(self) -> None:
        """Finish the open chunk now (its messages are then safe from a crash)."""
        self._check_open()
        self._mcap.flush()
        self._chunk_opened = None

    def flush_if_stale(self) -> bool:
        """Finish the open chunk if older than ``max_chunk_interval_s``; True if it did."""
        if (self._closed or self._chunk_opened is None or self.max_chunk_interval_s is None
                or time.monotonic() - self._chunk_opened < self.max_chunk_interval_s):
            return False
        self.flush()
        return True

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (e.g. the run configuration); keys and values must be str."""
        self._check_open()
        bad = {k: v for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)}
        if bad:
            raise ValueError(f"metadata {name!r} needs str keys and values, got {bad!r}")
        self._mcap.add_metadata(name, dict(data))

    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       log_time_ns: int | None = None, create_time_ns: int | None = None) -> None:
        """An attachment (e.g. the run's parameter file); times default to the wall clock."""
        self._check_open()
        now = time.time_ns()
        self._mcap.add_attachment(create_time=now if create_time_ns is None else create_time_ns,
                                  log_time=now if log_time_ns is None else log_time_ns,
                                  name=name, media_type=media_type, data=bytes(data))

    # -- close -------------------------------------------------------------------------------
    def rosbag2_metadata_yaml(self) -> str:
        """rosbag2's ``BagMetadata`` (version 9) as it stores it in the ``rosbag2`` record."""
        import yaml
        start = self._start_ns or 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        name = os.path.basename(self.path)
        topics = []
        for topic, info in self._topics.items():
            qos = info["qos"] if info["qos"] is not None else yaml.safe_load(info["qos_yaml"])
            topics.append({"topic_metadata": {
                "name": topic, "type": info["type"], "serialization_format": "cdr",
                "offered_qos_profiles": qos or [], "type_description_hash": info["type_hash"]},
                "message_count": self.counts[topic]})
        total = sum(self.counts.values())
        meta = {"version": ROSBAG2_METADATA_VERSION, "storage_identifier": "mcap",
                "duration": {"nanoseconds": duration},
                "starting_time": {"nanoseconds_since_epoch": start},
                "message_count": total, "topics_with_message_count": topics,
                "compression_format": "", "compression_mode": "",
                "relative_file_paths": [name],
                "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                           "duration": {"nanoseconds": duration}, "message_count": total}],
                "custom_data": {}, "ros_distro": ROS_DISTRO}
        return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)

    def close(self, fsync: bool = True) -> None:
        """Write the rosbag2 metadata record and the summary; close the file. Idempotent."""
        if self._closed:
            return
        self._mcap.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": self.rosbag2_metadata_yaml()})
        self._mcap.finish()
        if fsync:
            self._sink.fsync()
        self._sink.close()
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.path!r} is closed")

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
