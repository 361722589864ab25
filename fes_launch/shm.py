"""Shared memory that dead DDS participants left behind (no ROS imports).

Fast DDS's shared-memory transport gives each participant (one per node process) a segment
``/dev/shm/fastrtps_<16 hex>`` of about 0.55 MB and a lock file ``fastrtps_<id>_el`` that the
participant holds with ``flock(LOCK_EX)`` while it lives.  A clean exit removes both; a process
killed by SIGKILL (a node ``fes-launch`` had to kill, a fault test) leaves both, and nothing
removes them: ``/dev/shm`` is RAM, and a day of test suites on this machine left 731 such
segments, 390 MB.  :func:`clean_dead_segments` removes the segments whose lock nobody holds
(their owner is dead: the kernel drops a dead process's flocks), as Fast DDS's own
``fastdds shm clean`` does; ``fes-launch`` calls it before it starts a graph.  Port segments
(``fastrtps_port<N>``) are shared between participants and left to Fast DDS.
"""
from __future__ import annotations

import fcntl
import os
import re
import time

SHM_DIR = "/dev/shm"
_SEGMENT = re.compile(r"fastrtps_[0-9a-f]{16}")
#: A lock file younger than this [s] is left alone: a participant being created opens its lock
#: file before it takes the lock, and a cleaner taking it in between would make that creation fail.
MIN_AGE_S = 60.0


def clean_dead_segments(shm_dir: str = SHM_DIR, min_age_s: float = MIN_AGE_S,
                        now_s: float | None = None) -> tuple[int, int]:
    """Remove every participant segment of ``shm_dir`` whose ``_el`` lock no process holds and
    is at least ``min_age_s`` old (``now_s``: the wall clock [s], default now); (segments
    removed, bytes freed).  What cannot be read, locked or removed (another user's) is skipped."""
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return 0, 0
    now = time.time() if now_s is None else now_s
    removed = freed = 0
    for name in names:
        if not (name.endswith("_el") and _SEGMENT.fullmatch(name[:-3])):
            continue
        lock = os.path.join(shm_dir, name)
        try:
            if now - os.stat(lock).st_mtime < min_age_s:
                continue
        except OSError:
            continue
        fd = dead_owners_lock(lock)
        if fd is None:
            continue
        try:
            size = _remove(lock[:-3])
            if size is not None and _remove(lock) is not None:
                removed, freed = removed + 1, freed + size
        finally:
            os.close(fd)
    return removed, freed


def dead_owners_lock(lock: str) -> int | None:
    """A file descriptor holding ``flock(LOCK_EX)`` on the lock file ``lock`` if no other process
    holds it (its participant is dead; the caller closes it), else None (held, or unreadable)."""
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:                      # held: its participant lives
        os.close(fd)
        return None
    return fd


def _remove(path: str) -> int | None:
    """Unlink path; its size [bytes] (0 if it was gone already), None if it cannot be removed."""
    try:
        size = os.stat(path).st_size
        os.unlink(path)
    except FileNotFoundError:
        return 0
    except OSError:
        return None
    return size
