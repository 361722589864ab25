"""``fes_graph.realtime`` (issue 22): a process schedules itself SCHED_FIFO on every thread with
its memory locked under an RLIMIT_RTTIME guard; without the privilege (CAP_SYS_NICE dropped with
``setpriv``, rtprio and memlock limits as a user's) ``auto`` falls back and names what is missing,
``required`` refuses; a real-time process that spins is stopped by the kernel.

Every scheduled process is a child (``python -c``) under ``timeout -s KILL``: the test process
itself is never real-time, and nothing real-time outlives a test.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys

import pytest

from fes_graph.realtime import (PRIORITIES, RTTIME_HARD_US, RTTIME_SOFT_US, parse_cpus, rt_mode,
                                warning_line, schedule_process)

pytestmark = pytest.mark.realtime      # SCHED_FIFO processes: alone, after the parallel part

#: A user's laptop: no CAP_SYS_NICE / CAP_IPC_LOCK, rtprio limit 0, memlock 8 MiB.
UNPRIVILEGED = ("setpriv", "--inh-caps=-sys_nice,-ipc_lock", "--bounding-set=-sys_nice,-ipc_lock",
                "prlimit", "--rtprio=0", f"--memlock={8 << 20}")

_REPORT = """
import json, os, resource, sys, threading
from fes_graph.realtime import schedule_process, RealtimeUnavailable
ev = threading.Event()
t = threading.Thread(target=ev.wait, daemon=True)        # a thread made before: it must be FIFO too
t.start()
try:
    s = schedule_process(int(sys.argv[1]), sys.argv[2])
except RealtimeUnavailable as exc:
    print(json.dumps({"refused": str(exc)}))
    sys.exit(3)
late = threading.Thread(target=ev.wait, daemon=True)     # one made after: inherits it
late.start()
tids = [int(x) for x in os.listdir("/proc/self/task")]
status = dict(ln.split(":", 1) for ln in open("/proc/self/status"))
print(json.dumps({"sched": s.as_dict(), "policies": [os.sched_getscheduler(t) for t in tids],
                  "priorities": [os.sched_getparam(t).sched_priority for t in tids],
                  "rttime": resource.getrlimit(resource.RLIMIT_RTTIME), "vmlck_kb": int(status["VmLck"].split()[0]),
                  "warning": __import__("fes_graph.realtime").realtime.warning_line("probe", s)}))
ev.set()
"""


def _run(code: str, *args: str, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    return subprocess.run(["timeout", "-s", "KILL", "60", *prefix, sys.executable, "-c", code, *args],
                          capture_output=True, text=True)


def test_every_thread_fifo_memory_locked_and_guarded():
    proc = _run(_REPORT, "30", "auto")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["sched"]["policy"] == "SCHED_FIFO" and r["sched"]["missing"] == []
    assert len(r["policies"]) >= 3 and set(r["policies"]) == {os.SCHED_FIFO} and set(r["priorities"]) == {30}
    assert r["sched"]["threads"] >= 2                     # the main thread and the one made before
    assert tuple(r["rttime"]) == (RTTIME_SOFT_US, RTTIME_HARD_US) == (250_000, 500_000)
    assert r["sched"]["memory_locked"] and r["vmlck_kb"] > 1000     # the interpreter's pages locked
    assert r["warning"] is None


def test_without_privilege_auto_falls_back_and_names_what_is_missing():
    proc = _run(_REPORT, "30", "auto", prefix=UNPRIVILEGED)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["sched"]["policy"] == "SCHED_OTHER" and set(r["policies"]) == {os.SCHED_OTHER}
    assert not r["sched"]["memory_locked"] and r["vmlck_kb"] == 0    # MCL_FUTURE under a limit: not tried
    missing = r["sched"]["missing"]
    assert missing[0] == "CAP_SYS_NICE or an rtprio limit >= 30 (rtprio limit 0)"
    assert missing[1] == f"memlock: CAP_IPC_LOCK or an unlimited memlock limit (memlock limit {8 << 20} bytes)"
    assert "\n" not in r["warning"] and r["warning"].startswith("probe: warning: real-time scheduling (priority 30) "
                                                                "incomplete, running SCHED_OTHER")


def test_without_privilege_required_refuses_and_changes_nothing():
    proc = _run(_REPORT, "30", "required", prefix=UNPRIVILEGED)
    assert proc.returncode == 3, proc.stderr
    assert json.loads(proc.stdout)["refused"].startswith(
        "real-time scheduling required but missing: CAP_SYS_NICE or an rtprio limit >= 30")


def test_off_and_priority_zero_leave_the_default_scheduler():
    for args in (("30", "off"), ("0", "auto")):
        r = json.loads(_run(_REPORT, *args).stdout)
        assert r["sched"]["policy"] == "SCHED_OTHER" and set(r["policies"]) == {os.SCHED_OTHER}
        assert r["vmlck_kb"] == 0 and r["warning"] is None


_SPIN = """
import sys
from fes_graph.realtime import schedule_process
assert schedule_process(20, "required").realtime
while True:      # never blocks: the kernel stops it
    pass
"""


def test_a_spinning_realtime_process_is_stopped_by_rlimit_rttime():
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = _run(_SPIN)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert proc.returncode == -signal.SIGXCPU, (proc.returncode, proc.stderr)
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    # its start-up (SCHED_OTHER, uncounted) plus at most the soft limit's 250 ms at FIFO (and a tick)
    assert RTTIME_SOFT_US * 1e-6 <= cpu_s < RTTIME_SOFT_US * 1e-6 + 1.5, cpu_s


def test_priorities_put_the_deadline_path_first():
    order = ["plant", "stimulator", "controller", "estimator", "arm", "recorder", "launcher"]
    assert sorted(PRIORITIES, key=PRIORITIES.get, reverse=True) == order
    assert all(1 <= p < 99 for p in PRIORITIES.values())


def test_bad_modes_priorities_and_cpus_are_refused(monkeypatch):
    monkeypatch.setenv("FES_RT", "always")
    with pytest.raises(ValueError, match="FES_RT 'always': must be one of auto, off, required"):
        rt_mode()
    assert rt_mode("off") == "off"
    with pytest.raises(ValueError, match="rt priority 120: must be in 0..99"):
        schedule_process(120, "auto")
    with pytest.raises(ValueError, match=r"cpu affinity '999': CPUs must be among"):
        parse_cpus("999")
    with pytest.raises(ValueError, match="expected CPU numbers"):
        parse_cpus("a,b")
    assert parse_cpus("0") == (0,) and parse_cpus(None) is None


def test_warning_line_names_a_partial_grant():
    from fes_graph.realtime import Scheduling
    s = Scheduling("SCHED_FIFO", 56, 56, "auto", False, RTTIME_SOFT_US, RTTIME_HARD_US, 9, None,
                   ("memlock: CAP_IPC_LOCK or an unlimited memlock limit (memlock limit 8388608 bytes)",))
    assert warning_line("fes-controller-node", s) == (
        "fes-controller-node: warning: real-time scheduling (priority 56) incomplete, running SCHED_FIFO 56, "
        "memory not locked: missing memlock: CAP_IPC_LOCK or an unlimited memlock limit (memlock limit 8388608 "
        "bytes) (docs/REALTIME.md)")
