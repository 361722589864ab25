"""fes_graph.spin: the executor choice and the stop signals that end a spin without polling.

Each spin test runs in its own ROS context and domain (``rclpy_context``); the signal is sent
to this process, with StopSignals' handlers installed for the duration of the test only.
"""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from fes_graph.params import ConfigError
from fes_graph.spin import EXECUTOR_ENV, EXECUTORS, StopSignals, executor_name, make_executor

#: A spin's limit in these tests [s]: a spin that ends before it was ended by the signal.
LIMIT_S = 60.0


def test_executor_name_default_env_and_explicit(monkeypatch):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_name() == "events"
    monkeypatch.setenv(EXECUTOR_ENV, "single_threaded")
    assert executor_name() == "single_threaded"
    assert executor_name("events") == "events"
    monkeypatch.setenv(EXECUTOR_ENV, "multi")
    with pytest.raises(ConfigError, match=r"FES_EXECUTOR 'multi': must be one of events, single_threaded"):
        executor_name()
    with pytest.raises(ConfigError, match=r"executor 'bogus'"):
        executor_name("bogus")


def _node(ctx, name):
    import rclpy
    return rclpy.create_node(name, context=ctx)


@pytest.mark.parametrize("kind", EXECUTORS)
def test_signal_ends_an_idle_spin(rclpy_context, kind):
    """No callback at all while the spin waits (a recorder before its first message): the
    signal alone wakes it; the handlers are put back after."""
    node = _node(rclpy_context, "spin_idle")
    ex = make_executor(kind, context=rclpy_context)
    ex.add_node(node)
    before = signal.getsignal(signal.SIGTERM)
    sender = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM))
    try:
        with StopSignals(restore=True) as stop:
            sender.start()
            t0 = time.monotonic()
            stop.spin(ex, timeout_sec=LIMIT_S)
            elapsed = time.monotonic() - t0
            assert stop.name == "SIGTERM" and stop.event.is_set()
            assert elapsed < LIMIT_S, "the spin ran to its limit: the signal did not end it"
            t1 = time.monotonic()
            stop.spin(ex, timeout_sec=LIMIT_S)     # a later spin ends at once: the signal came
            assert time.monotonic() - t1 < LIMIT_S
    finally:
        sender.cancel()
        ex.shutdown()
        node.destroy_node()
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("kind", EXECUTORS)
def test_callbacks_run_until_the_signal_and_not_after(rclpy_context, kind):
    """A steady timer's callbacks run while the spin waits; the one that sends SIGINT is the
    last (the spin ends after it); with restore=False SIGINT stays ignored after."""
    from rclpy.clock import Clock, ClockType

    node = _node(rclpy_context, "spin_timer")
    ex = make_executor(kind, context=rclpy_context)
    ex.add_node(node)
    ticks = []

    def on_timer():
        ticks.append(time.monotonic())
        if len(ticks) == 5:
            os.kill(os.getpid(), signal.SIGINT)
            # the watcher thread hands the spin its stop: on a busy machine it ran after the next
            # timer callback had started (6 callbacks); the event says the hand-over is done
            assert stop.event.wait(30.0)

    node.create_timer(0.01, on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
    before = signal.getsignal(signal.SIGINT)
    try:
        with StopSignals() as stop:
            stop.spin(ex, timeout_sec=LIMIT_S)
            assert stop.name == "SIGINT"
            assert len(ticks) == 5, f"{len(ticks)} timer callbacks: the spin went on after the signal"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
        ex.shutdown()
        node.destroy_node()


def test_a_future_completed_by_a_callback_ends_the_spin(rclpy_context):
    """The spin's other reason to end (fes-launch: the run finished): a future from
    StopSignals.future, completed in a callback; no signal involved."""
    from rclpy.clock import Clock, ClockType

    node = _node(rclpy_context, "spin_future")
    ex = make_executor("events", context=rclpy_context)
    ex.add_node(node)
    with StopSignals(restore=True) as stop:
        done = stop.future(ex)
        node.create_timer(0.01, lambda: done.done() or done.set_result(7),
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        stop.spin(ex, done, timeout_sec=LIMIT_S)
        assert done.done() and done.result() == 7 and stop.signum is None
    ex.shutdown()
    node.destroy_node()
