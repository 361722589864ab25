"""Shared fixtures: ROS isolation for tests that start nodes.

* ``ros_domain``: a :class:`RosIsolation` with a ``ROS_DOMAIN_ID`` in 1..101 unique on this
  machine (``fes_launch.processes.DomainLease``: derived from the PID and a counter, locked with
  flock so parallel pytest runs never share one), localhost-only discovery, and
  ``start(argv, name=...)`` for child processes.  The test process's own environment is set to
  the same values (``monkeypatch``) so rclpy in the test joins the same isolated graph.  Every
  process started through it is stopped by its own pgid (SIGINT -> SIGTERM -> SIGKILL) at
  teardown, also when the test fails; a session finalizer and ``atexit`` catch the rest.
* ``rclpy_context``: an ``rclpy.Context`` initialised on that domain, shut down afterwards.
"""
from __future__ import annotations

import atexit
import itertools
import os
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fes_graph.realtime import RT_ENV  # noqa: E402
from fes_launch.launch import launched_children  # noqa: E402
from fes_launch.processes import (DOMAIN_ID_MAX, DOMAIN_ID_MIN, FASTDDS_PROFILE_ENV, DomainLease,  # noqa: E402
                               ManagedProcess, ProcessGroup, pid_alive, ros_env, script_argv)

os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

# Property tests: no per-example wall-clock deadline (a busy machine is not a failure; speed lives
# in the benchmarks), and the same examples on every run (derandomized, no example database), so
# the suite is deterministic; a test's own @settings still adds its max_examples.
from hypothesis import settings  # noqa: E402
settings.register_profile("fes", deadline=None, derandomize=True, database=None)
settings.load_profile("fes")

_counter = itertools.count()
_all_started: list[ManagedProcess] = []


def _stop_everything() -> None:
    for p in reversed(_all_started):
        try:
            p.stop(sigint_timeout_s=1.0, sigterm_timeout_s=1.0)
        except Exception:  # pragma: no cover - best effort at exit
            pass


atexit.register(_stop_everything)


class RosIsolation:
    """One test's isolated ROS graph: domain id, environment and the processes it started."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.env = ros_env(domain_id, log_dir=log_dir)
        self.group = ProcessGroup()

    def start(self, argv, name: str | None = None, extra_env=None) -> ManagedProcess:
        env = dict(self.env)
        if extra_env:
            env.update(extra_env)
        name = name or Path(str(argv[0])).name
        proc = ManagedProcess(argv, env=env, name=name,
                              log_path=self.log_dir / f"{name}-{len(self.group.processes)}.log")
        self.group.add(proc)
        _all_started.append(proc)
        proc.start()
        return proc

    def stop_all(self) -> dict:
        return self.group.stop_all(sigint_timeout_s=3.0, sigterm_timeout_s=1.0)

    @property
    def key_file(self) -> Path:
        """This test's run key (fes_msgs_py.auth, mode 0600), made on first use."""
        from fes_msgs_py.auth import new_key_file
        path = self.log_dir / "auth.key"
        return path if path.exists() else new_key_file(path)

    @property
    def key(self) -> bytes:
        from fes_msgs_py.auth import load_key
        return load_key(self.key_file)


@pytest.fixture(autouse=True)
def _realtime_only_where_marked(request, monkeypatch):
    """Every process a test starts runs on the default scheduler (``$FES_RT`` off: fes-launch's
    and every node's default), unless the test is marked ``realtime``: a SCHED_FIFO graph would
    take the cores from the other tests of a parallel run (scripts/test.sh runs the marked ones
    alone, after the rest)."""
    if request.node.get_closest_marker("realtime") is None:
        monkeypatch.setenv(RT_ENV, "off")
    else:
        monkeypatch.delenv(RT_ENV, raising=False)


@pytest.fixture(scope="session", autouse=True)
def _kill_leftovers_at_session_end():
    yield
    _stop_everything()


@pytest.fixture
def ros_domain(monkeypatch, tmp_path, request):
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    preferred = DOMAIN_ID_MIN + (os.getpid() * 31 + next(_counter)) % span
    lease = DomainLease(preferred=preferred)
    iso = RosIsolation(lease.domain_id, tmp_path)
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                "AMENT_PREFIX_PATH", FASTDDS_PROFILE_ENV):
        monkeypatch.setenv(key, iso.env[key])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    try:
        yield iso
    finally:
        iso.stop_all()
        failed = getattr(request.node, "rep_call", None)
        if failed is not None and failed.failed:
            for p in iso.group:
                sys.stderr.write(f"\n----- output of {p.name} (pid {p.pid}, rc {p.returncode}) -----\n")
                sys.stderr.write(p.output()[-4000:])
        lease.release()


@pytest.fixture
def launch(ros_domain):
    """Start ``fes-launch --domain-id <the test's domain> ARGS`` (returns the ManagedProcess; program:
    another fes-launch executable, extra_env: added to its environment); at the end stop it and
    kill its children's leftovers by pid (each leads its own group)."""
    started: list[ManagedProcess] = []

    def start(*args: str, name: str = "fes-launch", program: str | None = None, extra_env=None) -> ManagedProcess:
        head = [program] if program is not None else script_argv("fes-launch", "fes_launch.launch")
        proc = ros_domain.start([*head, "--domain-id", str(ros_domain.domain_id), *args], name=name,
                                extra_env=extra_env)
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in started:
            proc.stop(sigint_timeout_s=15.0, sigterm_timeout_s=3.0)
            for pid in launched_children(proc.output()).values():
                if pid_alive(pid):
                    try:
                        os.killpg(pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass


@pytest.fixture
def rclpy_context(ros_domain):
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain.domain_id)
    try:
        yield ctx
    finally:
        try:
            ctx.try_shutdown()
        except Exception:
            pass


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    rep = yield
    setattr(item, f"rep_{rep.when}", rep)
    return rep
