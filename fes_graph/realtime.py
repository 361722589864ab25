"""Real-time scheduling of one process of the graph (no ROS imports): SCHED_FIFO at a priority,
its memory locked, an ``RLIMIT_RTTIME`` guard, optionally pinned to CPUs (docs/REALTIME.md).

:func:`schedule_process` is called once per process, after its imports and its first kernel
load (``fes_graph.main.run_node`` once the node is built, ``fes-record`` once it subscribed,
``fes-launch`` before it starts the nodes).  In this order, so that the process is never
SCHED_FIFO without its guard:

1. ``mlockall(MCL_CURRENT | MCL_FUTURE)`` (no page fault of its code or heap in a tick; done
   first, still SCHED_OTHER: locking a numba process's 300 MB takes CPU);
2. ``RLIMIT_RTTIME`` soft :data:`RTTIME_SOFT_US` (SIGXCPU), hard :data:`RTTIME_HARD_US`
   (SIGKILL): a thread that runs that long at real-time priority without blocking is stopped by
   the kernel, and ``fes-launch`` names it, instead of one spinning process freezing a core;
3. SCHED_FIFO at ``priority`` for **every thread** of the process (Linux schedules threads:
   the middleware's receive threads that wake on a message must be FIFO too, not only the
   main thread); threads made later inherit it;
4. with ``cpus``, the affinity of every thread.

``mode`` (``--rt`` of fes-launch, ``$FES_RT`` of its children): ``off`` does nothing;
``auto`` does what it can and names what is missing (:attr:`Scheduling.missing`: CAP_SYS_NICE
or an ``rtprio`` limit, ``memlock``); ``required`` raises :class:`RealtimeUnavailable` naming
it.  :func:`missing_privileges` answers without changing anything (fes-launch's check before it
starts a node).  :func:`unschedule` puts every thread back to SCHED_OTHER (a process's work
after its run: its records, the summary, are not real-time).
"""
from __future__ import annotations

import ctypes
import errno
import os
import resource
from dataclasses import asdict, dataclass

RT_ENV = "FES_RT"
RT_MODES = ("auto", "off", "required")
DEFAULT_RT = "auto"
CPU_AFFINITY_ENV = "FES_CPU_AFFINITY"

#: SCHED_FIFO priority per process of the graph, the deadline path first.  The plant is the
#: graph's clock in lockstep and the judge of every deadline in realtime: when it is late, every
#: tick is.  The stimulator driver applies commands to the patient and holds the watchdog.  The
#: controller turns a state into a command within the tick; the IMU estimator (``--sensors imu``)
#: is on that path before it; the arm model answers beside it (its handle wrench is one tick old
#: at worst).  In realtime the recorder buffers (queue depth 1000) and only has to keep up on
#: average: the nodes block between ticks and leave it the CPU.  In lockstep the nodes keep both
#: cores busy from tick to tick, and a recorder below them was starved until the publishers'
#: histories overwrote what it had not taken (about half of every topic lost in a lockstep IMU
#: run): there it runs above the deadline path (:data:`RECORDER_LOCKSTEP_PRIORITY`), blocking as
#: soon as its queue is empty (30-50 µs of work per message).  fes-launch supervises at 50 ms and 3 s of hang timeout: least urgent, but above normal work
#: so that a busy machine does not make it take a starved node for a hung one.  All below 99
#: (the kernel's own watchdogs) and around ros2_control's 50.
PRIORITIES: dict[str, int] = {"plant": 60, "stimulator": 58, "controller": 56, "estimator": 54, "arm": 52,
                              "recorder": 45, "launcher": 40}
RECORDER_LOCKSTEP_PRIORITY = PRIORITIES["plant"] + 1
#: RLIMIT_RTTIME: CPU time [µs] a thread may run at real-time priority without blocking.  A tick
#: of the graph's nodes takes < 2 ms (the plant's integration steps, a PDMR command), writing the
#: plant's per-tick log at the end of the run < 50 ms: 250 ms is far above any legitimate burst
#: and short enough that a spinning node holds a core for a quarter of a second, not for ever.
RTTIME_SOFT_US = 250_000
RTTIME_HARD_US = 500_000

MCL_CURRENT, MCL_FUTURE = 1, 2            # <sys/mman.h>
CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23      # <linux/capability.h>
_LIBC = ctypes.CDLL(None, use_errno=True)


class RealtimeUnavailable(RuntimeError):
    """``required`` and the privilege is missing (one line naming what)."""


@dataclass(frozen=True)
class Scheduling:
    """How one process is scheduled (its run record ``<prog>.scheduling`` and the summary's
    ``graph.scheduling``)."""

    policy: str                        # "SCHED_FIFO" or "SCHED_OTHER" (the main thread's)
    priority: int                      # SCHED_FIFO priority, 1..99 (0: SCHED_OTHER)
    requested_priority: int            # what the process asked for (0: nothing)
    mode: str                          # auto / off / required
    memory_locked: bool                # mlockall(MCL_CURRENT | MCL_FUTURE) succeeded
    rttime_soft_us: int | None         # RLIMIT_RTTIME [µs] (None: not set, infinity)
    rttime_hard_us: int | None
    threads: int                       # threads set to the policy
    cpus: tuple[int, ...] | None       # affinity (None: every CPU)
    missing: tuple[str, ...] = ()      # what kept it from what was requested

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def realtime(self) -> bool:
        return self.policy == "SCHED_FIFO"


def rt_mode(text: str | None = None) -> str:
    """The mode: ``text``, else ``$FES_RT``, else ``auto``; ValueError naming the choices."""
    chosen = text or os.environ.get(RT_ENV) or DEFAULT_RT
    if chosen not in RT_MODES:
        raise ValueError(f"{'rt' if text else RT_ENV} {chosen!r}: must be one of {', '.join(RT_MODES)}")
    return chosen


def parse_cpus(text: str | None) -> tuple[int, ...] | None:
    """``"0,1"`` / ``"1"`` / ``"0-1"`` -> (0, 1); None / "" -> None; ValueError for a CPU this
    process may not run on, or anything else."""
    if not text:
        return None
    cpus: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise ValueError(f"cpu affinity {text!r}: expected CPU numbers like 0,1 or 0-1") from None
        cpus.update(range(first, last + 1))
    allowed = os.sched_getaffinity(0)
    if not cpus or not cpus <= allowed:
        raise ValueError(f"cpu affinity {text!r}: CPUs must be among {sorted(allowed)}")
    return tuple(sorted(cpus))


def _capabilities() -> int:
    """The effective capability set of this process (bit mask of ``/proc/self/status``)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("CapEff:"):
                return int(line.split()[1], 16)
    return 0


def _limit_text(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY else str(value)


def missing_privileges(priority: int) -> tuple[str, ...]:
    """What this process lacks for SCHED_FIFO at ``priority`` and for locking its memory (empty:
    nothing); changes nothing."""
    caps = _capabilities()
    out = []
    rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    if not caps >> CAP_SYS_NICE & 1 and (rtprio != resource.RLIM_INFINITY and rtprio < priority):
        out.append(f"CAP_SYS_NICE or an rtprio limit >= {priority} (rtprio limit {_limit_text(rtprio)})")
    memlock = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    if not caps >> CAP_IPC_LOCK & 1 and memlock != resource.RLIM_INFINITY:
        out.append(f"memlock: CAP_IPC_LOCK or an unlimited memlock limit (memlock limit {memlock} bytes)")
    return tuple(out)


def _threads() -> list[int]:
    return [int(t) for t in os.listdir("/proc/self/task")]


def _set_rttime() -> tuple[int | None, int | None]:
    """RLIMIT_RTTIME lowered to (soft, hard) [µs] (never raised above the current hard limit)."""
    _, hard = resource.getrlimit(resource.RLIMIT_RTTIME)
    new_hard = RTTIME_HARD_US if hard == resource.RLIM_INFINITY else min(hard, RTTIME_HARD_US)
    new_soft = min(RTTIME_SOFT_US, new_hard)
    resource.setrlimit(resource.RLIMIT_RTTIME, (new_soft, new_hard))
    return new_soft, new_hard


def _set_policy(policy: int, priority: int) -> int:
    """Every thread of this process to (policy, priority); the number set.  PermissionError when
    the first one is refused (threads that ended meanwhile are skipped)."""
    n = 0
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
            n += 1
        except ProcessLookupError:
            continue
    return n


def _set_affinity(cpus: tuple[int, ...]) -> None:
    for tid in _threads():
        try:
            os.sched_setaffinity(tid, cpus)
        except ProcessLookupError:
            continue


def schedule_process(priority: int, mode: str = DEFAULT_RT, cpus: tuple[int, ...] | None = None) -> Scheduling:
    """Schedule this process (see the module doc); ``priority`` 0 or ``mode`` off: SCHED_OTHER,
    only the affinity applied.  RealtimeUnavailable (``required``) naming what is missing;
    ValueError for a priority outside 0..99 or an unknown mode."""
    if mode not in RT_MODES:
        raise ValueError(f"rt mode {mode!r}: must be one of {', '.join(RT_MODES)}")
    if not 0 <= priority <= 99:
        raise ValueError(f"rt priority {priority}: must be in 0..99 (0: off)")
    if cpus is not None:
        _set_affinity(cpus)
    if priority == 0 or mode == "off":
        return Scheduling("SCHED_OTHER", 0, priority, mode, False, None, None, 0, cpus)
    missing = missing_privileges(priority)
    if missing and mode == "required":
        raise RealtimeUnavailable("real-time scheduling required but missing: " + "; ".join(missing))
    lacks_memlock = [m for m in missing if m.startswith("memlock")]
    # with a finite memlock limit MCL_FUTURE would make a later allocation beyond it fail: not tried
    locked = not lacks_memlock and _LIBC.mlockall(MCL_CURRENT | MCL_FUTURE) == 0
    if not locked and not lacks_memlock:
        err = ctypes.get_errno()
        if mode == "required":
            raise RealtimeUnavailable(f"real-time scheduling required but mlockall failed: {errno.errorcode[err]}")
        lacks_memlock = [f"memlock: mlockall failed: {os.strerror(err)}"]
    soft, hard = _set_rttime()
    try:
        n = _set_policy(os.SCHED_FIFO, priority)
    except PermissionError:
        if mode == "required":
            raise RealtimeUnavailable(f"real-time scheduling required but SCHED_FIFO {priority} was refused") from None
        lacks_fifo = [m for m in missing if m.startswith("CAP_SYS_NICE")] or [
            f"CAP_SYS_NICE or an rtprio limit >= {priority} (SCHED_FIFO refused)"]
        return Scheduling("SCHED_OTHER", 0, priority, mode, locked, soft, hard, 0, cpus,
                          tuple(lacks_fifo + lacks_memlock))
    return Scheduling("SCHED_FIFO", priority, priority, mode, locked, soft, hard, n, cpus, tuple(lacks_memlock))


def unschedule() -> None:
    """Every thread back to SCHED_OTHER (always allowed; nothing when it is already)."""
    if os.sched_getscheduler(0) != os.SCHED_OTHER:
        _set_policy(os.SCHED_OTHER, 0)


def warning_line(prog: str, sched: Scheduling) -> str | None:
    """The one warning line of a process that asked for real-time scheduling and did not get all
    of it (None: it got what it asked for, or asked for nothing)."""
    if not sched.missing:
        return None
    got = (f"SCHED_FIFO {sched.priority}" if sched.realtime else "SCHED_OTHER (the default scheduler)")
    return (f"{prog}: warning: real-time scheduling (priority {sched.requested_priority}) incomplete, running "
            f"{got}{'' if sched.memory_locked else ', memory not locked'}: missing {'; '.join(sched.missing)} "
            f"(docs/REALTIME.md)")
