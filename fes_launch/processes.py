"""Start ROS nodes as isolated child processes and stop them reliably (no ROS imports).

* :func:`ros_env` builds an environment isolated for ROS 2: the given ``ROS_DOMAIN_ID``,
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (Jazzy's replacement of ROS_LOCALHOST_ONLY,
  which is removed), no static peers, ``AMENT_PREFIX_PATH`` led by ``sys.prefix`` (the venv, so
  ament_index finds the .msg files) and keeping the prefixes it had (a sourced colcon install
  space, whose packages the children then find as ``ros2 run`` does), ``PYTHONUNBUFFERED=1`` and the project root on
  ``PYTHONPATH`` (so ``python -m fes_stimulator.node`` works from a checkout that is not
  installed).
* :class:`ManagedProcess` starts one command in its **own process group** (``setsid``) with its
  output going to a log file, and stops it by its own pgid: SIGINT (rclpy's clean shutdown),
  then SIGTERM, then SIGKILL, each after a timeout.  Nothing is ever signalled by name.  The
  child dies with its parent (``PR_SET_PDEATHSIG`` = SIGKILL, or SIGINT for a controlled stop
  of its own: ``death_signal``, :func:`_child_setup`), also when
  the parent is killed by SIGKILL, and starts with SIGINT / SIGTERM at their defaults (a shell's
  background job inherits SIGINT ignored, and a Python child would then never stop on SIGINT),
  and on SCHED_OTHER whatever its parent's policy.
* :class:`ProcessGroup` holds several and stops them in reverse start order; both are context
  managers, so an exception in the ``with`` body still stops everything.
* :class:`DomainLease` picks a ``ROS_DOMAIN_ID`` in 1..101 that no other lease-holder on this
  machine is using (an ``flock`` on a file per id in the temp dir), so parallel test runs and
  launches do not see each other.

Example::

    with DomainLease() as dom, ProcessGroup() as group:
        p = group.start(python_module_argv("fes_stimulator.node"), domain_id=dom.domain_id,
                        name="stim")
        ...
"""
from __future__ import annotations

import ctypes
import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Mapping, Sequence

#: Project root (the directory holding fes_sim/); put on PYTHONPATH of children.
PROJECT_ROOT = Path(__file__).resolve().parent.parent

#: Domain IDs that are safe on Linux with default FastDDS port mapping (0 excluded: default).
DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101


#: The Fast DDS profile of the graph's processes (faster discovery; the file says why) and the
#: variable Fast DDS reads it from.  :func:`ros_env` sets it unless the environment names a profile.
FASTDDS_PROFILE = Path(__file__).with_name("fastdds_profile.xml")
FASTDDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def fastdds_profile(env: Mapping[str, str]) -> str:
    """The Fast DDS profile a process of the graph gets: the one env names, else :data:`FASTDDS_PROFILE`."""
    return env.get(FASTDDS_PROFILE_ENV, str(FASTDDS_PROFILE))


def ros_env(domain_id: int, base: Mapping[str, str] | None = None,
            extra: Mapping[str, str] | None = None,
            log_dir: str | os.PathLike | None = None) -> dict[str, str]:
    """Environment for a ROS 2 child isolated on ``domain_id`` with localhost-only discovery (and the
    graph's Fast DDS profile, :data:`FASTDDS_PROFILE`, unless ``base`` names another).

    base: starting environment (default ``os.environ``); extra: entries added last;
    log_dir: value of ROS_LOG_DIR (rcl's log files), default left as in ``base``.
    """
    if not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
        raise ValueError(f"domain_id must be an int in 0..232, got {domain_id!r}")
    env = dict(os.environ if base is None else base)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the discovery range
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_STATIC_PEERS"] = ""
    env[FASTDDS_PROFILE_ENV] = fastdds_profile(env)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p and p != sys.prefix]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONUNBUFFERED"] = "1"
    pp = env.get("PYTHONPATH", "")
    parts = [p for p in pp.split(os.pathsep) if p]
    if str(PROJECT_ROOT) not in parts:
        parts.insert(0, str(PROJECT_ROOT))
    env["PYTHONPATH"] = os.pathsep.join(parts)
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    if extra:
        env.update(extra)
    return env


def python_module_argv(module: str, *args: str) -> list[str]:
    """argv running ``python -m module args...`` with this interpreter (the venv's)."""
    return [sys.executable, "-m", module, *args]


def console_script_argv(script: str, *args: str) -> list[str]:
    """argv for a console script of this venv (``<prefix>/bin/<script>``), if installed.

    Raises FileNotFoundError naming the script if it is not installed.
    """
    path = Path(sys.prefix) / "bin" / script
    if not path.exists():
        raise FileNotFoundError(f"console script {script!r} not installed at {path}")
    return [str(path), *args]


def script_argv(script: str, module: str, *args: str) -> list[str]:
    """The console script's argv if installed, else ``python -m module`` (same program)."""
    try:
        return console_script_argv(script, *args)
    except FileNotFoundError:
        return python_module_argv(module, *args)


PR_SET_PDEATHSIG = 1       # <linux/prctl.h>
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl     # resolved here: the forked child only calls it


def _child_setup(parent_pid: int, death_signal: int) -> None:
    """In the forked child before exec: default SIGINT / SIGTERM, SCHED_OTHER, death_signal (SIGKILL,
    or SIGINT for a child that must stop in a controlled way: the stimulator driver ramps down)
    when the parent thread that started it exits, and exit at once if the parent already died
    before prctl took effect (the child was then re-parented: getppid() differs).  Start children
    from the main thread: the death signal follows the thread, not the process."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_DFL)
    # a real-time parent's child starts on the default scheduler (it schedules itself once
    # loaded, fes_graph.realtime): its imports must not run at SCHED_FIFO
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    _PRCTL(PR_SET_PDEATHSIG, death_signal, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


def pid_alive(pid: int) -> bool:
    """Running: not gone and not a zombie (a container's PID 1 may never reap orphans)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return False


class ManagedProcess:
    """One child process in its own process group, stopped by its own pgid.

    argv: the command; env: full environment (see :func:`ros_env`); name: label for logs;
    log_path: file receiving stdout+stderr (default: a new temp file), read with
    :meth:`output`; death_signal: what the child gets when its parent dies (default SIGKILL).
    Call :meth:`start` (or use ``with``) then :meth:`stop`.
    """

    def __init__(self, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
                 cwd: str | os.PathLike | None = None, name: str | None = None,
                 log_path: str | os.PathLike | None = None, death_signal: int = signal.SIGKILL) -> None:
        if not argv:
            raise ValueError("argv must not be empty")
        self.argv = [str(a) for a in argv]
        self.env = dict(env) if env is not None else None
        self.cwd = cwd
        self.name = name or Path(self.argv[0]).name
        self._log_path = Path(log_path) if log_path is not None else None
        self._log: IO[bytes] | None = None
        self._popen: subprocess.Popen | None = None
        self.pgid: int | None = None
        self.death_signal = int(death_signal)

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> "ManagedProcess":
        if self._popen is not None:
            raise RuntimeError(f"{self.name}: already started (pid {self.pid})")
        if self._log_path is None:
            fd, path = tempfile.mkstemp(prefix=f"{self.name}-", suffix=".log")
            os.close(fd)
            self._log_path = Path(path)
        self._log = open(self._log_path, "wb")
        parent = os.getpid()
        self._popen = subprocess.Popen(self.argv, env=self.env, cwd=self.cwd,
                                       stdin=subprocess.DEVNULL, stdout=self._log,
                                       stderr=subprocess.STDOUT, start_new_session=True,
                                       preexec_fn=lambda: _child_setup(parent, self.death_signal))
        self.pgid = self._popen.pid  # setsid: the child leads its own group and session
        return self

    @property
    def pid(self) -> int | None:
        return self._popen.pid if self._popen is not None else None

    @property
    def returncode(self) -> int | None:
        return self._popen.poll() if self._popen is not None else None

    @property
    def log_path(self) -> Path | None:
        return self._log_path

    def running(self) -> bool:
        return self._popen is not None and self._popen.poll() is None

    def wait(self, timeout: float | None = None) -> int:
        """Wait for exit; returns the return code; raises subprocess.TimeoutExpired."""
        if self._popen is None:
            raise RuntimeError(f"{self.name}: not started")
        return self._popen.wait(timeout)

    def output(self) -> str:
        """Everything the child wrote to stdout/stderr so far."""
        if self._log_path is None or not self._log_path.exists():
            return ""
        if self._log is not None:
            self._log.flush()
        return self._log_path.read_text(errors="replace")

    def _signal_group(self, sig: int) -> bool:
        """Send sig to our own process group; False when the group no longer exists."""
        if self.pgid is None:
            return False
        try:
            os.killpg(self.pgid, sig)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:  # pgid no longer ours (cannot happen while we hold the child)
            return False

    def send_signal(self, sig: int) -> bool:
        """Send one signal to the child's own process group (e.g. SIGINT for a clean stop)."""
        return self._signal_group(sig)

    def stop(self, sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 2.0,
             sigkill_timeout_s: float = 2.0, sigint_sent: bool = False) -> int | None:
        """Stop the child: SIGINT, then SIGTERM, then SIGKILL to its pgid; returns its code.

        SIGCONT follows the SIGINT and the SIGTERM (as systemd does): a stopped process (SIGSTOP,
        a debugger's halt) acts on neither until it runs again, and would wait out both timeouts
        to be killed instead of stopping cleanly (the driver's controlled stop).

        sigint_sent: the caller already sent the SIGINT (never a second one: a SIGINT that
        arrives while a Python node is finalising kills it with -2 instead of its exit code);
        sigint_timeout_s is then what is left of the caller's wait.  Idempotent.  After the
        leader has exited, a final SIGKILL reaches any grandchild left in the group (the group
        id cannot be reused while any member is alive).
        """
        if self._popen is None:
            return None
        try:
            for sig, timeout in ((signal.SIGINT, sigint_timeout_s),
                                 (signal.SIGTERM, sigterm_timeout_s),
                                 (signal.SIGKILL, sigkill_timeout_s)):
                if self._popen.poll() is not None:
                    break
                if not (sig == signal.SIGINT and sigint_sent):
                    self._signal_group(sig)
                if sig != signal.SIGKILL:
                    self._signal_group(signal.SIGCONT)
                try:
                    self._popen.wait(timeout)
                    break
                except subprocess.TimeoutExpired:
                    continue
            self._signal_group(signal.SIGKILL)  # leftovers of the group, if any
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None
        return self._popen.poll()

    def __enter__(self) -> "ManagedProcess":
        if self._popen is None:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        return f"ManagedProcess({self.name!r}, pid={self.pid}, rc={self.returncode})"


class ProcessGroup:
    """Several :class:`ManagedProcess` stopped together, in reverse start order."""

    def __init__(self) -> None:
        self.processes: list[ManagedProcess] = []

    def start(self, argv: Sequence[str], *, domain_id: int | None = None,
              env: Mapping[str, str] | None = None, name: str | None = None,
              cwd: str | os.PathLike | None = None,
              log_path: str | os.PathLike | None = None, death_signal: int = signal.SIGKILL) -> ManagedProcess:
        """Start argv; with domain_id, the env is ``ros_env(domain_id, base=env)``."""
        if domain_id is not None:
            env = ros_env(domain_id, base=env)
        proc = ManagedProcess(argv, env=env, cwd=cwd, name=name, log_path=log_path, death_signal=death_signal)
        self.processes.append(proc)
        proc.start()
        return proc

    def add(self, proc: ManagedProcess) -> ManagedProcess:
        """Adopt a process (started or not); it will be stopped with the group."""
        self.processes.append(proc)
        return proc

    def stop_all(self, sigint_timeout_s: float = 5.0, sigterm_timeout_s: float = 2.0,
                 last: Sequence[str] = ()) -> dict[str, int | None]:
        """Stop every process (reverse start order); returns name -> return code.

        One SIGINT goes to all at once, so they shut down in parallel; each is then waited for
        and escalated (SIGTERM, SIGKILL) on its own, never sent SIGINT twice.  Processes named
        in ``last`` (e.g. a recorder) are stopped the same way once all others have exited.
        """
        procs = list(reversed(self.processes))
        codes: dict[str, int | None] = {}
        for batch in ([p for p in procs if p.name not in last], [p for p in procs if p.name in last]):
            signalled = {id(p) for p in batch if p.running() and p.send_signal(signal.SIGINT)}
            deadline = time.monotonic() + sigint_timeout_s
            for p in batch:
                remaining = max(0.0, deadline - time.monotonic())
                codes[p.name] = p.stop(sigint_timeout_s=remaining, sigterm_timeout_s=sigterm_timeout_s,
                                       sigint_sent=id(p) in signalled)
        return codes

    def __iter__(self):
        return iter(self.processes)

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


class DomainLease:
    """Exclusive ROS_DOMAIN_ID in 1..101 for this process, held via flock until release().

    preferred: first id to try (default derived from the PID); ids are probed cyclically.
    Locks live in ``<tmp>/fes_ros_domain_<id>.lock``; the kernel drops a lock when its holder
    dies, so a crashed run never leaks an id.  release() stamps the file's mtime, and an id
    released less than ``QUARANTINE_S`` ago is taken only when no other is free: DDS keeps a
    killed run's participants (and their reliable readers) listed until their lease runs out
    (Fast DDS: 20 s), and the next run on that id would see them.
    """

    QUARANTINE_S = 25.0

    def __init__(self, preferred: int | None = None, lock_dir: str | os.PathLike | None = None) -> None:
        span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
        if preferred is None:
            preferred = DOMAIN_ID_MIN + (os.getpid() * 7919) % span
        if not DOMAIN_ID_MIN <= preferred <= DOMAIN_ID_MAX:
            raise ValueError(f"preferred must be in {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX}, got {preferred!r}")
        self._dir = Path(lock_dir or tempfile.gettempdir())
        self._fh: IO[str] | None = None
        self.domain_id: int | None = None
        ids = [DOMAIN_ID_MIN + (preferred - DOMAIN_ID_MIN + k) % span for k in range(span)]
        now = time.time()
        rested = [i for i in ids if now - self._released_at(i) >= self.QUARANTINE_S]
        for cand in rested + sorted(set(ids) - set(rested), key=self._released_at):
            fh = open(self._path(cand), "a")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            self._fh, self.domain_id = fh, cand
            break
        if self.domain_id is None:
            raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX}")

    def _path(self, domain_id: int) -> Path:
        return self._dir / f"fes_ros_domain_{domain_id}.lock"

    def _released_at(self, domain_id: int) -> float:
        """Wall time of the id's last release (0 when never used here)."""
        try:
            return self._path(domain_id).stat().st_mtime
        except FileNotFoundError:
            return 0.0

    def release(self) -> None:
        if self._fh is not None:
            os.utime(self._fh.fileno())
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "DomainLease":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def wait_for_output(proc: ManagedProcess, needle: str, timeout_s: float = 10.0,
                    poll_s: float = 0.02) -> bool:
    """Wait until needle appears in proc's output (True) or timeout / exit (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if needle in proc.output():
            return True
        if not proc.running():
            return needle in proc.output()
        time.sleep(poll_s)
    return False


__all__ = ["ros_env", "python_module_argv", "console_script_argv", "ManagedProcess",
           "ProcessGroup", "DomainLease", "wait_for_output", "PROJECT_ROOT"]
