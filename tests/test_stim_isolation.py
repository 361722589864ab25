"""conftest's ros_domain fixture: unique domains, processes killed even when a test fails."""
from __future__ import annotations

import os
import time
from pathlib import Path

pytest_plugins = ["pytester"]

REPO = Path(__file__).resolve().parent.parent
CONFTEST = (Path(__file__).parent / "conftest.py").read_text().replace(
    "ROOT = Path(__file__).resolve().parent.parent", f"ROOT = Path({str(REPO)!r})")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_domain_and_env(ros_domain):
    assert 1 <= ros_domain.domain_id <= 101
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain.domain_id)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_processes_are_killed_when_a_test_fails(pytester, tmp_path):
    pidfile = tmp_path / "pids"
    pytester.makeconftest(CONFTEST)
    pytester.makepyfile(test_inner=f"""
        import sys
        def test_fails(ros_domain):
            p = ros_domain.start([sys.executable, "-c",
                                  "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                                  "print('up', flush=True); time.sleep(60)"], name="stubborn")
            from fes_launch.processes import wait_for_output
            assert wait_for_output(p, "up", 5)
            open({str(pidfile)!r}, "w").write(str(p.pid))
            assert False, "deliberate failure"
    """)
    t0 = time.monotonic()
    res = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    res.assert_outcomes(failed=1)
    assert "output of stubborn" in res.stderr.str() + res.stdout.str()
    pid = int(pidfile.read_text())
    assert not _alive(pid)
    # stopped, not waited out: the stubborn child ignores SIGINT and sleeps 60 s (the inner run took
    # 15.1 s once beside two busy loops, the escalation's SIGTERM timeout included)
    assert time.monotonic() - t0 < 55
