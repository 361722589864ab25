"""``main()`` of every graph node: own SIGINT / SIGTERM handling, one-line errors, exit codes
0 / 1 runtime error / 2 bad configuration, and the node's exit record in the run directory."""
from __future__ import annotations

import gc
import os
import sys
from typing import Any, Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from fes_graph.params import ConfigError, Param, one_line, param_help
from fes_graph.realtime import (CPU_AFFINITY_ENV, RealtimeUnavailable, Scheduling, parse_cpus, rt_mode,
                                schedule_process, unschedule, warning_line)
from fes_graph.run_records import exit_record_name, scheduling_record_name, write_record
from fes_graph.spin import StopSignals, make_executor


def wants_help(args: list[str]) -> bool:
    """-h / --help among the program's own arguments (before ``--ros-args``)."""
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    return "-h" in own or "--help" in own


def schedule(prog: str, priority: int) -> Scheduling:
    """This process scheduled by ``fes_graph.realtime.schedule_process`` (priority; the mode of
    ``$FES_RT``, the CPUs of ``$FES_CPU_AFFINITY``), one warning line on stderr when it got less
    than it asked for, its run record ``<prog>.scheduling`` written; ConfigError (exit 2) for a
    bad ``$FES_RT`` / ``$FES_CPU_AFFINITY`` or when ``required`` cannot be met."""
    try:
        sched = schedule_process(priority, rt_mode(), parse_cpus(os.environ.get(CPU_AFFINITY_ENV)))
    except (ValueError, RealtimeUnavailable) as exc:
        raise ConfigError(one_line(exc)) from None
    line = warning_line(prog, sched)
    if line:
        print(line, file=sys.stderr, flush=True)
    write_record(scheduling_record_name(prog), {"prog": prog, "pid": os.getpid(), **sched.as_dict()})
    return sched


def run_node(prog: str, factory: Callable[[], Any], argv: list[str] | None = None,
             params: tuple[Param, ...] = (), about: str = "") -> int:
    """Boilerplate main of a graph node.

    ``-h`` / ``--help``: print :func:`fes_graph.params.param_help` (`about`: the node module's
    docstring; `params`: what the node declares) and exit 0 without starting the node.

    rclpy without its signal handlers; the node spins on the executor of ``$FES_EXECUTOR``
    (``fes_graph.spin``: ``events`` by default, ``single_threaded``) until SIGINT / SIGTERM
    (``StopSignals``: no polling), so the node's ``close()`` (if any: final logs, per-tick
    files) runs before the context shuts down; then its exit record (``fes_graph.run_records``:
    pid, exit code, ``stopped_by`` (the signal's name, or None), its ``publish_counts``, its
    ``final_state()`` if it has one) goes to the run directory.  ConfigError (also a bad ``$FES_EXECUTOR``) -> one line on stderr,
    exit 2; any other error -> one line, exit 1.

    Once the node is built (its kernels loaded) and on its executor, the process schedules itself
    (:func:`schedule`: its ``rt_priority`` parameter, 0 = the default scheduler) and goes back to
    SCHED_OTHER when its spin ends (its close and records are not real-time work).

    ``gc.freeze()`` once the node is built and again at the end: the cyclic collector then never
    walks the objects of the start-up.  With numba's registries and kernels loaded a process
    tracks about 130,000 objects; a full collection of them takes about 0.1 s on the 2-core VM
    (a stall, should one fall into a tick), and the interpreter's collections at exit took 0.42 s
    of the plant's exit (0.06 s frozen), on every run's path.
    """
    args = sys.argv if argv is None else argv
    if wants_help(args):
        print(param_help(prog, about, params))
        return 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # bad --ros-args syntax, unreadable params file
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    node = None
    executor = None
    code = 0
    stop = StopSignals()    # also when started with SIGINT ignored (a shell's background job)
    try:
        with stop:          # on leaving, SIGINT / SIGTERM are ignored to the end of the process:
            try:            # a second one must not kill the node half-way through its log
                node = factory()
                executor = make_executor()
                executor.add_node(node)
                gc.freeze()     # the start-up's objects are never walked again (see above)
                schedule(prog, node.get_parameter("rt_priority").value if node.has_parameter("rt_priority") else 0)
                stop.spin(executor)
            except ConfigError as exc:
                print(f"{prog}: error: {exc}", file=sys.stderr)
                code = 2
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            except Exception as exc:  # a runtime failure: one line, non-zero exit
                print(f"{prog}: error: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
                code = 1
    finally:
        unschedule()
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as exc:
                    print(f"{prog}: warning: at exit: {one_line(exc)}", file=sys.stderr)
                    code = code or 1
            node.publish_counts.wait_for_all_acked()
            final = getattr(node, "final_state", None)
            write_record(exit_record_name(prog), {"prog": prog, "pid": os.getpid(), "exit_code": code,
                                                  "stopped_by": stop.name,
                                                  **node.publish_counts.record(),
                                                  "final": final() if final is not None else None})
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
        gc.freeze()             # nor by the interpreter's collections at exit
    return code
