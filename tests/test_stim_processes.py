"""fes_launch.processes: isolation env, stop escalation by own pgid, domain leases."""
from __future__ import annotations

import os
import signal
import sys
import textwrap
import time

import pytest

from fes_launch.processes import (FASTDDS_PROFILE, FASTDDS_PROFILE_ENV, DomainLease, ManagedProcess, ProcessGroup,
                               python_module_argv, ros_env, wait_for_output)


def _py(code: str) -> list[str]:
    return [sys.executable, "-c", textwrap.dedent(code)]


def test_ros_env_isolates():
    env = ros_env(42, base={"ROS_LOCALHOST_ONLY": "1", "PYTHONPATH": "/x"})
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["AMENT_PREFIX_PATH"] == sys.prefix and env["PYTHONUNBUFFERED"] == "1"
    assert "ROS_LOCALHOST_ONLY" not in env and env["PYTHONPATH"].endswith("/x")
    with pytest.raises(ValueError, match="domain_id"):
        ros_env(-1)


def test_ros_env_gives_the_graph_s_fast_dds_profile_unless_one_is_named(tmp_path):
    """The shipped profile repeats the discovery announcement every 0.5 s (Fast DDS: 3 s), which
    took fes-launch's graph up from 4.4-4.6 s to 2.1-2.8 s (docs/GRAPH.md); a user's own profile
    is kept.  The file is what Fast DDS parses: one default participant profile."""
    import xml.etree.ElementTree as ET

    assert ros_env(42, base={})[FASTDDS_PROFILE_ENV] == str(FASTDDS_PROFILE) and FASTDDS_PROFILE.is_file()
    own = tmp_path / "mine.xml"
    assert ros_env(42, base={FASTDDS_PROFILE_ENV: str(own)})[FASTDDS_PROFILE_ENV] == str(own)
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    (participant,) = ET.parse(FASTDDS_PROFILE).getroot().findall("p:participant", ns)
    assert participant.get("is_default_profile") == "true"
    lease = participant.find("p:rtps/p:builtin/p:discovery_config/p:leaseAnnouncement", ns)
    assert int(lease.find("p:sec", ns).text) + int(lease.find("p:nanosec", ns).text) * 1e-9 == 0.5


def test_sigint_stops_cleanly_and_env_reaches_child(tmp_path):
    p = ManagedProcess(_py("""
        import os, time
        print('domain', os.environ['ROS_DOMAIN_ID'], 'pgid==pid', os.getpgid(0) == os.getpid(), flush=True)
        try:
            time.sleep(30)
        except KeyboardInterrupt:
            print('bye', flush=True)
        """), env=ros_env(7), name="sleeper")
    with p:
        assert wait_for_output(p, "pgid==pid True", 5)
        assert "domain 7" in p.output()
    assert p.returncode == 0 and "bye" in p.output()


def test_a_stopped_child_is_continued_and_stops_on_its_sigint():
    """SIGSTOPped (a hung node, a debugger's halt): the SIGINT is followed by SIGCONT, so the child
    acts on it (exit 0 from its handler) instead of sitting out both timeouts to be SIGKILLed."""
    p = ManagedProcess(_py("""
        import time
        print('ready', flush=True)
        try:
            time.sleep(30)
        except KeyboardInterrupt:
            print('bye', flush=True)
        """), name="stopped").start()
    try:
        assert wait_for_output(p, "ready")
        assert p.send_signal(signal.SIGSTOP)
        assert p.stop(sigint_timeout_s=20.0, sigterm_timeout_s=0.3) == 0 and "bye" in p.output()
    finally:
        p.stop(0.1, 0.1)


def test_escalates_to_sigterm_then_sigkill():
    ignore_int = ManagedProcess(_py("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(30)
        """), name="ignore-int").start()
    ignore_all = ManagedProcess(_py("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('ready', flush=True)
        time.sleep(30)
        """), name="ignore-all").start()
    try:
        assert wait_for_output(ignore_int, "ready") and wait_for_output(ignore_all, "ready")
        t0 = time.monotonic()
        assert ignore_int.stop(sigint_timeout_s=0.3, sigterm_timeout_s=2) == -signal.SIGTERM
        assert ignore_all.stop(sigint_timeout_s=0.3, sigterm_timeout_s=0.3) == -signal.SIGKILL
        assert time.monotonic() - t0 < 3
    finally:
        ignore_int.stop(0.1, 0.1)
        ignore_all.stop(0.1, 0.1)


def test_group_stops_grandchildren_and_all_members():
    with ProcessGroup() as g:
        parent = g.start(_py("""
            import subprocess, sys, time
            c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)'])
            print('child', c.pid, flush=True)
            time.sleep(30)
            """), name="parent")
        other = g.start(_py("import time; print('ready', flush=True); time.sleep(30)"), name="other")
        assert wait_for_output(parent, "child ") and wait_for_output(other, "ready")
        child_pid = int(parent.output().split("child ")[1].split()[0])
    assert not parent.running() and not other.running()
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and _alive(child_pid):
        time.sleep(0.02)
    assert not _alive(child_pid)  # the grandchild died with its group


def _alive(pid: int) -> bool:
    """Running (not a zombie waiting for a reaper that may not exist in a container)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_domain_leases_are_exclusive(tmp_path):
    a = DomainLease(preferred=5, lock_dir=tmp_path)
    b = DomainLease(preferred=5, lock_dir=tmp_path)
    try:
        assert a.domain_id == 5 and b.domain_id == 6
        assert all(1 <= d <= 101 for d in (a.domain_id, b.domain_id))
    finally:
        a.release()
        b.release()
    with DomainLease(preferred=5, lock_dir=tmp_path) as c:
        assert c.domain_id == 7          # 5 and 6 were just released: quarantined
    old = time.time() - DomainLease.QUARANTINE_S - 1
    os.utime(tmp_path / "fes_ros_domain_5.lock", (old, old))
    with DomainLease(preferred=5, lock_dir=tmp_path) as c:
        assert c.domain_id == 5          # rested long enough


def test_domain_lease_takes_the_longest_rested_id_when_all_are_quarantined(tmp_path):
    now = time.time()
    for i in range(1, 102):
        (tmp_path / f"fes_ros_domain_{i}.lock").touch()
        os.utime(tmp_path / f"fes_ros_domain_{i}.lock", (now - i * 0.01, now - i * 0.01))
    os.utime(tmp_path / "fes_ros_domain_40.lock", (now - 10, now - 10))
    held = DomainLease(preferred=5, lock_dir=tmp_path)
    try:
        assert held.domain_id == 40
        with DomainLease(preferred=5, lock_dir=tmp_path) as nxt:
            assert nxt.domain_id == 101      # then the next longest rested (1.01 s)
    finally:
        held.release()


def test_python_module_argv():
    assert python_module_argv("fes_stimulator.node", "--ros-args") == [sys.executable, "-m", "fes_stimulator.node", "--ros-args"]


def test_child_starts_with_sigint_default_even_if_the_parent_ignores_it():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)      # as in a shell's background job
    try:
        p = ManagedProcess(_py("""
            import signal, time
            print('handler', signal.getsignal(signal.SIGINT) is signal.default_int_handler, flush=True)
            try:
                time.sleep(30)
            except KeyboardInterrupt:
                print('bye', flush=True)
            """), name="bg-child").start()
    finally:
        signal.signal(signal.SIGINT, old)
    try:
        assert wait_for_output(p, "handler True", 5), p.output()
        assert p.stop(sigint_timeout_s=3, sigterm_timeout_s=1) == 0 and "bye" in p.output()
    finally:
        p.stop(0.1, 0.1)


def test_children_die_with_their_parent_on_sigkill():
    parent = ManagedProcess(_py("""
        import sys, time
        from fes_launch.processes import ManagedProcess
        c = ManagedProcess([sys.executable, '-c', 'import time; time.sleep(30)'], name='c').start()
        print('child', c.pid, flush=True)
        time.sleep(30)
        """), env=ros_env(7), name="parent").start()
    try:
        assert wait_for_output(parent, "child ", 10), parent.output()
        child_pid = int(parent.output().split("child ")[1].split()[0])
        assert _alive(child_pid)
        parent.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3 and _alive(child_pid):
            time.sleep(0.02)
        assert not _alive(child_pid), "the child outlived its SIGKILLed parent"
    finally:
        parent.stop(0.1, 0.1)
