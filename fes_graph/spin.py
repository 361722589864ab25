"""Which executor spins a process's nodes, and how a stop signal ends the spin without polling.

Every ROS process of the graph (the nodes' ``run_node``, ``fes-record``, ``fes-launch``'s own
node, ``fes-stim-control``) spins with rclpy's ``EventsExecutor``
(``rclpy.experimental.events_executor``: callbacks dispatched from the middleware's events, no
wait set rebuilt per callback) unless ``$FES_EXECUTOR`` (or ``fes-launch --executor``, which
sets it for its children) says ``single_threaded``: rclpy's ``SingleThreadedExecutor``, the
fallback.

:class:`StopSignals` replaces the old ``while not stop: spin_once(timeout)`` loops.  A Python
signal handler runs only when the main thread executes bytecode, and a spinning executor keeps
the main thread in C++ until an event comes, so the handler itself cannot end the spin in time;
nor may it call ``executor.shutdown()`` (it waits for the spin it interrupted: a deadlock) or
complete an rclpy ``Future`` (its lock may be held by the code the handler interrupted).  The
handler only records the signal.  ``signal.set_wakeup_fd`` makes the C-level handler write the
signal's number to a pipe at once, and a watcher thread reading that pipe completes the futures
the spins wait on (``spin_until_future_complete``): the ``EventsExecutor`` stops its event
queue, the ``SingleThreadedExecutor`` is woken through its guard condition (both thread-safe).
The process wakes when a signal comes, and never otherwise.
"""
from __future__ import annotations

import os
import signal
import threading
from typing import Any

from fes_graph.params import ConfigError

EXECUTOR_ENV = "FES_EXECUTOR"
EXECUTORS = ("events", "single_threaded")
DEFAULT_EXECUTOR = "events"
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: The longest single wait of a spin [s].  rclpy 7.1.6's EventsExecutor spun without a timeout
#: busy-waits (one core at 100 %, other threads starved of its queue's lock: measured), so
#: :meth:`StopSignals.spin` waits at most this long per call and calls again.
MAX_WAIT_S = 60.0


def executor_name(name: str | None = None) -> str:
    """The executor to use: ``name``, else ``$FES_EXECUTOR``, else ``events``; ConfigError naming
    the choices for anything else."""
    chosen = name or os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR
    if chosen not in EXECUTORS:
        src = "executor" if name else EXECUTOR_ENV
        raise ConfigError(f"{src} {chosen!r}: must be one of {', '.join(EXECUTORS)}")
    return chosen


def make_executor(name: str | None = None, context: Any = None) -> Any:
    """A new executor of :func:`executor_name` (name) on context (default: rclpy's)."""
    if executor_name(name) == "events":
        from rclpy.experimental.events_executor import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


class StopSignals:
    """SIGINT / SIGTERM -> :attr:`signum` (the first one's number) and every :meth:`spin` ends.

    A context manager: it installs the handlers (also when the process started with SIGINT
    ignored, as a shell's background job) and the wake-up pipe; on exit it leaves SIGINT and
    SIGTERM ignored (``restore=False``: a node must not die of a second signal while it writes
    its records; interpreter finalisation would reset a Python handler to the default) or puts
    the previous handlers back (``restore=True``).  Use it from the main thread.
    """

    def __init__(self, restore: bool = False) -> None:
        self.signum: int | None = None
        self.restore = restore
        self.event = threading.Event()          # set once a signal came (for plain waits)
        self._futures: list[tuple[Any, Any]] = []     # (executor or None, future)
        self._lock = threading.Lock()
        self._old: dict[int, Any] = {}
        self._old_fd = -1
        self._pipe: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._until_signal: Any = None

    @property
    def name(self) -> str | None:
        """The first signal's name (``SIGINT``), None before any."""
        return None if self.signum is None else signal.Signals(self.signum).name

    def __enter__(self) -> "StopSignals":
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.uninstall()

    def install(self) -> "StopSignals":
        """The handlers and the wake-up pipe (what ``with`` does on entry)."""
        r, w = os.pipe()
        os.set_blocking(w, False)
        self._pipe = (r, w)
        for s in STOP_SIGNALS:
            self._old[s] = signal.signal(s, self._on_signal)
        self._old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._watch, name="stop-signals", daemon=True)
        self._thread.start()
        return self

    def uninstall(self) -> None:
        """SIGINT / SIGTERM ignored or restored, the pipe closed (what ``with`` does on exit)."""
        for s in STOP_SIGNALS:
            signal.signal(s, self._old[s] if self.restore else signal.SIG_IGN)
        signal.set_wakeup_fd(self._old_fd)
        assert self._pipe is not None and self._thread is not None
        os.close(self._pipe[1])                 # the watcher reads EOF and ends
        self._thread.join()
        os.close(self._pipe[0])

    def _on_signal(self, signum: int, _frame: object) -> None:
        # Runs between two bytecodes of the main thread: record only (see the module doc).
        if self.signum is None:
            self.signum = signum

    def _watch(self) -> None:
        assert self._pipe is not None
        while True:
            data = os.read(self._pipe[0], 64)
            if not data:
                return
            got = [b for b in data if b in STOP_SIGNALS]
            if not got:
                continue
            with self._lock:
                if self.signum is None:
                    self.signum = got[0]
                futures = list(self._futures)
            for ex, f in futures:
                if ex is None:
                    _complete(f)
                else:     # completed in the executor's own thread (see the module doc)
                    ex.create_task(_complete, f)
            self.event.set()      # after the hand-over: whoever saw the event, the spins' tasks are queued

    def future(self, executor: Any = None) -> Any:
        """An rclpy Future completed when a signal comes (at once when one came already; by a
        task of executor, the one that will spin on it); a spin's other reasons to end may
        complete it too (``set_result`` from a callback of that executor)."""
        from rclpy.task import Future
        f = Future()
        with self._lock:
            self._futures.append((executor, f))
            came = self.signum is not None
        if came:
            f.set_result(None)
        return f

    def spin(self, executor: Any, future: Any = None, timeout_sec: float | None = None) -> None:
        """Spin executor until a signal, future (from :meth:`future` (executor)) done, or
        timeout_sec (None: no limit)."""
        import time

        if future is None:
            if self._until_signal is None:
                self._until_signal = self.future(executor)
            future = self._until_signal
        end = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not future.done() and executor.context.ok():
            left = MAX_WAIT_S if end is None else min(MAX_WAIT_S, end - time.monotonic())
            if left <= 0:
                return
            executor.spin_until_future_complete(future, timeout_sec=left)

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to timeout_s [s], woken at once by a signal; True if one came."""
        return self.event.wait(max(0.0, timeout_s))


def _complete(future: Any) -> None:
    if not future.done():
        future.set_result(None)
