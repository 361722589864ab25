"""fes_launch.shm: the shared-memory segments of dead DDS participants are removed, a live
participant's are not (its lock is held), and a young lock file is left alone."""
from __future__ import annotations

import fcntl
import os
import signal
import sys
import time

from fes_launch.shm import MIN_AGE_S, SHM_DIR, clean_dead_segments, dead_owners_lock

ID = "0123456789abcdef"


def _segment(d, ident: str, size: int, age_s: float) -> tuple[str, str]:
    seg, lock = os.path.join(d, f"fastrtps_{ident}"), os.path.join(d, f"fastrtps_{ident}_el")
    with open(seg, "wb") as f:
        f.write(b"\0" * size)
    open(lock, "wb").close()
    past = time.time() - age_s
    os.utime(lock, (past, past))
    return seg, lock


def test_only_the_dead_and_old_participant_segments_are_removed(tmp_path):
    d = str(tmp_path)
    dead = _segment(d, ID, 5000, MIN_AGE_S + 5)
    alive = _segment(d, "fedcba9876543210", 7000, MIN_AGE_S + 5)
    young = _segment(d, "00000000000000aa", 3000, MIN_AGE_S - 30)
    port = _segment(d, "port7018", 100, MIN_AGE_S + 5)          # shared between participants
    other = tmp_path / "sem.mp-abcdefgh"
    other.write_bytes(b"x")
    held = os.open(alive[1], os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)             # as a living participant holds it
    try:
        assert clean_dead_segments(d) == (1, 5000)
    finally:
        os.close(held)
    left = set(os.listdir(d))
    assert not {os.path.basename(p) for p in dead} & left
    assert {os.path.basename(p) for p in (*alive, *young, *port)} | {other.name} == left
    assert clean_dead_segments(d) == (1, 7000)                   # its owner gone: removed next time
    assert clean_dead_segments(d, now_s=time.time() + MIN_AGE_S) == (1, 3000)
    assert clean_dead_segments(str(tmp_path / "missing")) == (0, 0)


_PARTICIPANT = """
import time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("shm_probe")
node.create_publisher(String, "shm_probe", 10)
print("up", flush=True)
time.sleep(600)
"""


def _own_locks(pid: int) -> list[str]:
    """The participant segment locks process pid holds open (its /proc fd table)."""
    fds = f"/proc/{pid}/fd"
    paths = [os.readlink(os.path.join(fds, fd)) for fd in os.listdir(fds)]
    return [p for p in paths if p.startswith(f"{SHM_DIR}/fastrtps_") and p.endswith("_el") and "_port" not in p]


def test_a_live_fast_dds_participant_holds_its_lock_and_a_sigkilled_one_does_not(ros_domain):
    """The assumption the cleaner rests on, on the pip Fast DDS: a participant's segment lock is
    held while it lives and free once it was SIGKILLed (the segment is left behind)."""
    proc = ros_domain.start([sys.executable, "-c", _PARTICIPANT], name="participant")
    deadline = time.monotonic() + 120.0
    while "up" not in proc.output():
        assert proc.running() and time.monotonic() < deadline, proc.output()
        time.sleep(0.05)
    locks = _own_locks(proc.pid)
    assert len(locks) == 1, locks
    lock = locks[0]
    assert dead_owners_lock(lock) is None                           # held by the live participant
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(30)
    assert os.path.exists(lock) and os.path.exists(lock[:-3])       # left behind
    fd = dead_owners_lock(lock)
    assert fd is not None                                           # the kernel dropped the dead owner's lock
    os.close(fd)
    os.unlink(lock[:-3])
    os.unlink(lock)
