"""``fes-launch``: run the whole node graph as separate processes, optionally record it, summarise.

    fes-launch [--strategy {none,open_loop,chrelms,pdmr}] [--mode {lockstep,realtime}]
               [--rate-hz 100] [--duration 5] [--params-file FILE.yaml] [--summary-json PATH]
               [--domain-id N] [--without plant|arm|controller|stimulator ...] [--sensors ideal|imu]
               [--discovery {localhost,subnet}] [--static-peer HOST ...]
               [--record PATH.mcap [--record-compression none|lz4|zstd]]
               [--tick-log PATH.npz] [--log-dir DIR [--clean-log-dir]] [--hang-timeout S]
               [--stall-timeout S]
               [--foxglove [PORT]] [--rt {auto,off,required}] [--cpu-affinity CPUS]
               [--keep-awake {off,dma-latency,idle-spinners}]

Starts ``fes-plant-node``, ``fes-arm-model-node``, ``fes-controller-node`` and
``fes-stimulator-driver`` (and ``fes-record`` with ``--record``; ``fes-imu-estimator`` with
``--sensors imu``: the plant then publishes its exact states on ``plant/true_joint_states`` /
``plant/true_shoulder_state`` and three IMUs on ``imu/*``, and the estimator publishes the
contract's ``joint_states`` / ``shoulder_state``; without the plant, real IMU drivers feed it),
each from where ``ros2 run`` finds it when a colcon install is sourced (``lib/<pkg>/<executable>``
through the ament index, ``docs/WORKSPACE.md``), else the venv's console script, each in its own process group
with the same ``ROS_DOMAIN_ID`` (leased unless given) and localhost-only discovery (unless
``--discovery subnet`` / ``--static-peer``); every child is killed if fes-launch dies, even by
SIGKILL (``PR_SET_PDEATHSIG``), but the stimulator driver, which gets SIGINT then: its controlled
stop ramps the stimulation down before it exits.  Waits until every node reports on ``/diagnostics``, runs until
the plant says it has simulated ``--duration`` seconds (without a plant: for ``--duration``
wall seconds), stops everything - the stimulator driver first, waiting for its controlled stop
(every channel ramps to zero over ``ramp_down_s``) while the plant and the recorder go on, then
the others (SIGINT, then SIGTERM, SIGKILL) - and prints the metrics of
``fes_sim.metrics.compute_metrics`` computed from the plant's per-tick log, plus ticks,
deadline misses and the publish -> applied latency.

Without the plant (``--without plant``: sensor drivers publish ``joint_states`` ...,
docs/HARDWARE.md) the graph runs realtime on the wall clock, and ``--strategy``,
``--domain-id`` (the drivers must join it) and ``--duration`` (wall seconds) must be given:
no default strategy, random domain or simulated duration is taken for a real patient;
``--mode lockstep`` is refused (the plant is the lockstep clock).

Before anything starts: the ``--params-file`` is checked (``fes_launch.config``: every key
declared by its node, every value of the right type and in range, none of the parameters
fes-launch sets itself (``LAUNCHER_OWNED``: ``use_sim_time``, ``auth_key_file``,
``estop_state_file``, the rate ...), no ``autostart: false`` for the driver, no driver
``watchdog_s`` above 0.5 s), and a ``--log-dir`` holding an earlier run is refused unless ``--clean-log-dir``
(``fes_launch.rundir``).  Each run makes a key file ``<run dir>/auth.key`` (mode 0600) for the
plant, arm model, IMU estimator, controller and driver (``auth_key_file``: what they publish is
signed, ``fes_msgs_py.auth`` / ``fes_msgs_py.signed``); the driver's ``estop_state_file`` is
``<run dir>/stimulator_driver.estop``.

Supervision: a node that exits, is killed or hangs (no ``/diagnostics`` for ``--hang-timeout``
wall seconds, default 3) is named with how (exit code, signal) and the graph stopped; so is an
intrusion a node reports (``fes_graph.trust``: a stranger publishing its input under
``input_trust: publishers``, a second ``/clock`` publisher): the topic and the stranger's node, exit 1.  In
lockstep a running plant without a new tick for ``--stall-timeout`` wall seconds (default 5) is a
stall: the input the plant waits for and the node that did not answer it are named
(``fes_launch.stall``), the graph stopped, exit 1.  The run
is finished only when the plant says so (its ``/diagnostics`` state, or exit code 0 with an exit
record saying finished): a plant that crashed, was killed or stopped from outside is a fault.

Scheduling (``--rt``, default ``auto``; docs/REALTIME.md): every node, the recorder and
fes-launch itself run SCHED_FIFO at their priority of ``fes_graph.realtime.PRIORITIES`` (the
deadline path first), memory locked, under an ``RLIMIT_RTTIME`` guard: a node that runs that
long without blocking is stopped by the kernel (SIGXCPU) and named here.  ``auto`` without the
privilege (CAP_SYS_NICE or an ``rtprio`` limit, ``memlock``) prints one warning line naming what
is missing and runs on the default scheduler; ``required`` refuses (exit 2, nothing started);
``off``: the default scheduler.  A node's ``rt_priority`` in the ``--params-file`` overrides
its priority.  The summary's ``graph.scheduling`` says how each process was scheduled.
``--keep-awake`` keeps the CPUs from halting while the run lasts (``fes_launch.keep_awake``:
the idle wake-up costs milliseconds on a VM).

Parameters: ``--params-file`` goes to every node (``/**:`` or per node name: ``plant``,
``arm_model``, ``controller``, ``stimulator_driver``); ``--mode``, ``--rate-hz``,
``--duration``, ``--patient`` and the run directory's files override it.  Without ``--strategy``
the controller's ``strategy`` of the file is run (e.g. ``fes-tune``'s ``best.yaml``); a
``--strategy`` that differs from it is refused (exit 2).

Exit codes: 0 done (whatever the patient did: a run in which the patient did not stand up is a
result, printed in the summary as "did NOT stand up", not a fault of the graph; so is a run the
plant ended early because the patient fell out of the model's range, printed as "the run ended
early" with the joint and the value); 1 a fault (a
node died, was killed, hung or stopped before the plant finished, a lockstep graph stalled, the
graph did not come up;
named on stderr) or another error; 2 bad options or configuration (nothing started); 3 with
``--expect-standing``: the run ended and the patient did not stand up; 130/143 interrupted by
SIGINT/SIGTERM (the graph is still stopped cleanly, a partial summary printed).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import secrets
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable

from fes_sim.argtypes import (FOXGLOVE_HOST, FOXGLOVE_PORT, domain_id, nonnegative_int, port_free, port_number,
                              positive_float)
from fes_graph.counting import RECORDER_ENV
from fes_graph.params import ConfigError
from fes_graph.realtime import (CPU_AFFINITY_ENV, DEFAULT_RT, PRIORITIES, RECORDER_LOCKSTEP_PRIORITY, RT_ENV, RT_MODES,
                                RTTIME_SOFT_US, RealtimeUnavailable, Scheduling, missing_privileges, parse_cpus,
                                rt_mode, schedule_process, unschedule)
from fes_graph.run_records import (RUN_DIR_ENV, exit_record_name, read_record, read_scheduling,
                                   scheduling_record_name, write_record)
from fes_graph.spin import DEFAULT_EXECUTOR, EXECUTOR_ENV, EXECUTORS, StopSignals, make_executor
from fes_launch.config import check_params_file
from fes_launch.executables import package_of, program_argv, ros_executable
from fes_launch.keep_awake import KEEP_AWAKE, KeepAwake
from fes_launch.processes import (FASTDDS_PROFILE_ENV, DomainLease, ManagedProcess, ProcessGroup, fastdds_profile,
                                  ros_env)
from fes_launch.rundir import prepare_log_dir
from fes_launch.shm import SHM_DIR, clean_dead_segments
from fes_launch.stall import STALL_TIMEOUT_S, StallWatch, stalled_input
from fes_launch.recording import (RECORDER_NODE, RECORDING, ready_when_matched, recording_connected, recording_gaps,
                                 recording_summary)

NODES = ("plant", "arm", "controller", "stimulator")
SENSORS = ("ideal", "imu")
#: node key -> (console script, module, ROS node name as in /diagnostics)
_EXEC = {
    "plant": ("fes-plant-node", "fes_plant_node.node", "plant"),
    "arm": ("fes-arm-model-node", "arm_model_node.node", "arm_model"),
    "controller": ("fes-controller-node", "fes_controller_node.node", "controller"),
    "stimulator": ("fes-stimulator-driver", "fes_stimulator.node", "stimulator_driver"),
    "estimator": ("fes-imu-estimator", "fes_imu_estimator.node", "imu_estimator"),
    "recorder": ("fes-record", "bags.recorder", None),
    "foxglove": ("fes-foxglove", "bags.live", None),
}
_KEY_OF = {ros_name: key for key, (_, _, ros_name) in _EXEC.items() if ros_name is not None}
#: node key -> the parameters fes-launch sets itself (its options, the run directory's files):
#: refused in a --params-file (exit 2), since a node given its own value would leave the run
#: fes-launch vouches for (a controller on the wall clock in a lockstep graph never ticks, a key
#: or an e-stop latch outside the run directory).  ``use_sim_time`` for every node (the plant
#: is the clock).  Every ``-p`` fes-launch gives after the params file is here
#: (tests/test_stop_params.py checks it).
LAUNCHER_OWNED: dict[str, tuple[str, ...]] = {
    "plant": ("use_sim_time", "sensors", "min_imu_subscribers", "mode", "rate_hz", "duration_s", "log_path",
              "min_joint_states_subscribers", "min_shoulder_state_subscribers", "min_handle_wrench_publishers",
              "min_applied_publishers", "wait_for_recorder",
              "recorder_node", "recording_token", "patient", "auth_key_file"),
    "arm": ("use_sim_time", "seated_pose_from_patient", "patient", "auth_key_file"),
    "controller": ("use_sim_time", "strategy", "rate_hz", "patient", "auth_key_file"),
    "stimulator": ("use_sim_time", "estop_state_file", "auth_key_file"),
    "estimator": ("use_sim_time", "patient", "auth_key_file"),
}
#: How much longer than its ramp_down_s the driver may take to exit on SIGINT [s] (its records).
DRIVER_STOP_MARGIN_S = 5.0
GRAPH_UP_TIMEOUT_S = 60.0
HANG_TIMEOUT_S = 3.0
DIAGNOSTICS_PERIOD_S = 0.5     # what fes-launch gives every node (a params file may change it)
#: A gap between two supervision loop passes longer than this [s]: fes-launch itself was not
#: scheduled, so the nodes' silence in that time is not theirs (the hang clocks restart).
LAUNCHER_STALL_S = 1.0
#: The supervision pass's period when no /diagnostics comes [s, steady].
SUPERVISE_PERIOD_S = 0.05
#: The driver's authentication budget per tick (``max_checked_commands_per_s`` = this x --rate-hz):
#: a tick's command, its republished copies and a margin (fes_stimulator/check_budget.py).
CHECKS_PER_TICK = 4.0
KEY_FILE = "auth.key"
PROG = "fes-launch"
#: --discovery -> ROS_AUTOMATIC_DISCOVERY_RANGE
DISCOVERY_RANGES = {"localhost": "LOCALHOST", "subnet": "SUBNET"}
#: What fes-launch takes when not told (none of them --without plant, see _resolve_defaults).
DEFAULTS = {"strategy": "none", "mode": "realtime", "duration": 5.0}


class LaunchError(RuntimeError):
    """An error to report in one line (exit code in .code)."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def _ros_name(key: str) -> str:
    """The ROS node name of a graph node's key (as in its /diagnostics status names)."""
    name = _EXEC[key][2]
    assert name is not None, f"{key} is not a graph node"
    return name


#: What a params file may not give (ROS node name -> parameters): the launcher-owned ones but the
#: controller's `strategy`, which a file may name (``fes-tune``'s best.yaml): it then is the run's
#: --strategy (``_resolve_defaults``: a different --strategy is exit 2), set after the file as the same value.
FILE_REFUSED: dict[str, tuple[str, ...]] = {
    _ros_name(k): tuple(n for n in names if (k, n) != ("controller", "strategy")) for k, names in LAUNCHER_OWNED.items()}


#: The line printed for every child started, with its program (parsed back by `launched_children`,
#: `launched_programs`).
STARTED_LINE = re.compile(r"started (\w+) \(pid (\d+)\): (.+)")


def launched_children(output: str) -> dict[str, int]:
    """{node key: pid} of the children a fes-launch output says it started."""
    return {name: int(pid) for name, pid, _ in STARTED_LINE.findall(output)}


def launched_programs(output: str) -> dict[str, str]:
    """{node key: program} of the children a fes-launch output says it started (the executable,
    or ``python -m module``)."""
    return {name: program for name, _, program in STARTED_LINE.findall(output)}


def _argv(key: str, *args: str) -> list[str]:
    script, module, _ = _EXEC[key]
    return program_argv(script, module, *args)


@dataclass(frozen=True)
class NodeCommand:
    """One graph node as fes-launch starts it: what ``ros2 run`` and a launch file's ``Node`` take.

    key: fes-launch's name of the node (``plant``); package / executable: ``lib/<package>/<executable>``
    of the colcon route; ros_args: everything after ``--ros-args`` (``-p name:=value``, ``--params-file``).
    """

    key: str
    package: str
    executable: str
    ros_args: tuple[str, ...]

    def argv(self) -> list[str]:
        """The command line fes-launch runs (:func:`fes_launch.executables.program_argv`)."""
        return _argv(self.key, "--ros-args", *self.ros_args)


def _versions() -> dict[str, str]:
    out = {}
    for name in ("fes-standing-up", "ros-jazzy-rclpy", "numpy", "scipy", "numba", "mcap"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    from fes_controller_node.strategies import strategy_names
    ap.add_argument("--strategy", choices=strategy_names(),
                    help="stimulation strategy (default: the --params-file controller's strategy, else none; "
                         "required with --without plant)")
    ap.add_argument("--patient", default="paper", metavar="NAME|FILE",
                    help="the patient (a named set of fes_plant_node.patients or a .toml / .json patient "
                         "file): plant, controller and arm reference get the same parameters (default paper)")
    ap.add_argument("--mode", choices=("lockstep", "realtime"),
                    help="lockstep (sim time, the plant is the clock) or realtime (default; the only "
                         "mode --without plant)")
    ap.add_argument("--rate-hz", type=positive_float, default=100.0, help="control tick rate [Hz] (default 100)")
    ap.add_argument("--duration", type=positive_float,
                    help="simulated seconds (default 5); --without plant: wall seconds from graph up (required)")
    ap.add_argument("--params-file", help="ROS 2 parameter YAML passed to every node")
    ap.add_argument("--summary-json", metavar="PATH", help="write the summary as JSON")
    ap.add_argument("--expect-standing", action="store_true",
                    help="exit 3 when the run ended and the patient did not stand up (stood_up of the summary; "
                         "default: exit 0, the summary says so)")
    ap.add_argument("--domain-id", type=domain_id, help="ROS_DOMAIN_ID (default: lease a free one in 1..101; "
                    "required with --without plant)")
    ap.add_argument("--discovery", choices=tuple(DISCOVERY_RANGES), default="localhost",
                    help="ROS_AUTOMATIC_DISCOVERY_RANGE of every node: localhost (default: nothing outside "
                         "this machine joins) or subnet (sensor drivers or a stimulator on another machine)")
    ap.add_argument("--static-peer", action="append", default=[], metavar="HOST",
                    help="ROS_STATIC_PEERS entry (repeatable): a host discovered whatever --discovery says")
    ap.add_argument("--without", action="append", default=[], choices=NODES, metavar="NODE",
                    help=f"leave a node out (repeatable; one of {', '.join(NODES)})")
    ap.add_argument("--sensors", choices=SENSORS, default="ideal",
                    help="ideal: the plant publishes its exact joint_states / shoulder_state; imu: it publishes "
                         "three IMUs (imu/shank, imu/thigh, imu/trunk) and its exact states on plant/true_*, and "
                         "fes-imu-estimator publishes joint_states / shoulder_state from the IMUs (kept "
                         "--without plant, for real IMU drivers; docs/SENSORS.md) (default ideal)")
    ap.add_argument("--record", metavar="PATH.mcap", help="record the graph's topics to an MCAP bag")
    ap.add_argument("--record-compression", choices=("none", "lz4", "zstd"), default="none",
                    help="chunk compression of the --record bag (default none, as rosbag2)")
    ap.add_argument("--tick-log", metavar="PATH.npz", help="keep the plant's per-tick log (NPZ)")
    ap.add_argument("--log-dir", metavar="DIR", help="keep every process's output here; refused if it holds "
                    "an earlier run (default: a temporary directory, removed unless something failed)")
    ap.add_argument("--clean-log-dir", action="store_true",
                    help="empty --log-dir of an earlier run first (a latched *.estop is kept)")
    ap.add_argument("--hang-timeout", type=positive_float, default=HANG_TIMEOUT_S, metavar="S",
                    help=f"a node that was up and sends no /diagnostics for S wall seconds is hung: the graph "
                         f"is stopped, exit 1 (default {HANG_TIMEOUT_S:g})")
    ap.add_argument("--stall-timeout", type=positive_float, default=STALL_TIMEOUT_S, metavar="S",
                    help=f"lockstep: a running plant without a new tick for S wall seconds is a stalled graph: "
                         f"the input it waits for and the node that did not answer are named, the graph is "
                         f"stopped, exit 1 (default {STALL_TIMEOUT_S:g}: ten unanswered republishes)")
    ap.add_argument("--foxglove", type=port_number, nargs="?", const=FOXGLOVE_PORT, default=None, metavar="PORT",
                    help=f"also start fes-foxglove: every graph topic live in Foxglove on ws://127.0.0.1:PORT "
                         f"(default {FOXGLOVE_PORT}; layout docs/foxglove/fes_layout.json)")
    ap.add_argument("--executor", choices=EXECUTORS, default=os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR,
                    help=f"the rclpy executor of every node and of fes-launch (${EXECUTOR_ENV} of the children; "
                         f"default ${EXECUTOR_ENV} or {DEFAULT_EXECUTOR}; single_threaded: the fallback)")
    ap.add_argument("--rt", choices=RT_MODES, default=None,
                    help=f"real-time scheduling of every node, the recorder and fes-launch (SCHED_FIFO at "
                         f"fes_graph.realtime.PRIORITIES, memory locked, RLIMIT_RTTIME guard): auto falls "
                         f"back to the default scheduler with one warning line naming the missing privilege, "
                         f"required refuses with exit 2 without it, off never asks (default ${RT_ENV}, else "
                         f"{DEFAULT_RT}; docs/REALTIME.md)")
    ap.add_argument("--cpu-affinity", metavar="CPUS", default=None,
                    help="pin every process of the graph to these CPUs (e.g. 1 or 0-1; default: every CPU)")
    ap.add_argument("--keep-awake", choices=KEEP_AWAKE, default="off",
                    help="keep the CPUs from halting while the run lasts: dma-latency (hold /dev/cpu_dma_latency "
                         "at 0, bare metal) or idle-spinners (a SCHED_IDLE busy loop per CPU, also on a VM); "
                         "both cost a busy core's power (default off; docs/REALTIME.md)")
    for option, who, where, why in (
            ("--wait-for-subscribers", "subscribers", "its state topics (joint_states and shoulder_state; "
             "plant/true_* with --sensors imu)", "an external monitor or logger that must see the run from its start"),
            ("--wait-for-publishers", "publishers", "its inputs (handle_wrench and stimulation/applied)",
             "a fault injector or replayer whose messages must reach the plant from its first tick")):
        ap.add_argument(option, type=nonnegative_int, default=0, metavar="N",
                        help=f"the plant publishes tick 0 only once N {who} besides the graph's own are matched on "
                             f"each of {where}: {why}; one that never comes delays the start by the plant's "
                             f"start_timeout_s (30 s), then the run goes on with a warning (default 0)")
    ap.add_argument("--graph-timeout", type=positive_float, default=GRAPH_UP_TIMEOUT_S,
                    help=f"seconds to wait for every node and, with --record, as long again from then for the "
                         f"recording to connect (default {GRAPH_UP_TIMEOUT_S:g})")
    return ap


def _tail(proc: ManagedProcess, n: int = 6) -> str:
    lines = [ln for ln in proc.output().splitlines() if ln.strip()]
    return "\n".join("    " + ln for ln in lines[-n:])


def discovery_env(discovery: str, static_peers: list[str]) -> dict[str, str]:
    """The discovery variables of every child: ROS_AUTOMATIC_DISCOVERY_RANGE of --discovery and
    ROS_STATIC_PEERS of the --static-peer hosts; LaunchError (exit 2) for a bad host entry."""
    bad = [h for h in static_peers if not h.strip() or ";" in h or h != h.strip()]
    if bad:
        raise LaunchError(f"--static-peer must be one host name or address each, got {bad[0]!r}", 2)
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": DISCOVERY_RANGES[discovery], "ROS_STATIC_PEERS": ";".join(static_peers)}


def _file_strategy(path: str) -> str | None:
    """The controller's `strategy` in a params file (section controller), None when it gives none
    or cannot be read (the file's check reports that, exit 2)."""
    from fes_msgs_py.paramspec import read_sections
    from fes_sim.params_file import CONTROLLER_SECTIONS
    try:
        sections = read_sections(path)
    except ConfigError:
        return None
    found = [v["strategy"] for k, v in sections.items() if k in CONTROLLER_SECTIONS and "strategy" in v]
    return str(found[-1]) if found else None


def _resolve_defaults(args: argparse.Namespace) -> None:
    """Fill in --strategy (else the --params-file controller's strategy), --mode and --duration;
    LaunchError (exit 2) when --strategy and the file's differ, --without plant when one of
    --strategy, --domain-id, --duration is missing or --mode lockstep is asked for."""
    from_file = _file_strategy(args.params_file) if args.params_file and Path(args.params_file).is_file() else None
    if from_file is not None:
        from fes_sim.params_file import ControllerParams, resolve_strategy
        try:
            args.strategy = resolve_strategy(args.strategy, ControllerParams(from_file, {}))
        except ConfigError as exc:
            raise LaunchError(str(exc), 2) from None
    if "plant" in args.without:
        if args.mode == "lockstep":
            raise LaunchError("--without plant: --mode lockstep needs the plant (it is the graph's clock); "
                              "without it the graph runs realtime", 2)
        missing = [opt for opt, value in (("--strategy", args.strategy), ("--domain-id", args.domain_id),
                                          ("--duration", args.duration)) if value is None]
        if missing:
            raise LaunchError(f"--without plant needs {', '.join(missing)}: the strategy the patient gets, the "
                              f"domain the sensor drivers join, the wall seconds to run (no defaults for a real "
                              f"patient)", 2)
    for name, value in DEFAULTS.items():
        if getattr(args, name) is None:
            setattr(args, name, value)


class Launch:
    def __init__(self, args: argparse.Namespace) -> None:
        from fes_sim.run_config import RunConfig
        _resolve_defaults(args)
        discovery_env(args.discovery, args.static_peer)      # a bad --static-peer: exit 2 before anything
        try:
            RunConfig(args.duration, args.rate_hz)
        except ValueError as exc:
            raise LaunchError(str(exc), 2) from None
        if args.params_file and not Path(args.params_file).is_file():
            why = "not a regular file" if Path(args.params_file).exists() else "no such file"
            raise LaunchError(f"--params-file {args.params_file!r}: {why}", 2)
        if args.clean_log_dir and not args.log_dir:
            raise LaunchError("--clean-log-dir needs --log-dir", 2)
        if args.hang_timeout < 2 * DIAGNOSTICS_PERIOD_S:
            raise LaunchError(f"--hang-timeout must be at least {2 * DIAGNOSTICS_PERIOD_S:g} s (two /diagnostics "
                              f"periods), got {args.hang_timeout:g}", 2)
        if args.stall_timeout < 2 * DIAGNOSTICS_PERIOD_S:
            raise LaunchError(f"--stall-timeout must be at least {2 * DIAGNOSTICS_PERIOD_S:g} s (two of the plant's "
                              f"/diagnostics periods), got {args.stall_timeout:g}", 2)
        if args.foxglove:
            why = port_free(FOXGLOVE_HOST, args.foxglove)
            if why:
                raise LaunchError(f"--foxglove {args.foxglove}: cannot listen on {FOXGLOVE_HOST}:{args.foxglove} ({why})", 2)
        try:
            self.cpus = parse_cpus(args.cpu_affinity)
        except ValueError as exc:
            raise LaunchError(f"--cpu-affinity: {exc}", 2) from None
        try:
            args.rt = rt_mode(args.rt)           # --rt, else $FES_RT, else auto
        except ValueError as exc:
            raise LaunchError(f"--rt: {exc}", 2) from None
        #: what --rt auto lacks (nothing asked for with off); --rt required refuses it here, before anything starts
        self.rt_missing = missing_privileges(max(PRIORITIES.values())) if args.rt != "off" else ()
        if self.rt_missing and args.rt == "required":
            raise LaunchError(f"--rt required: missing {'; '.join(self.rt_missing)} (docs/REALTIME.md)", 2)
        from fes_plant_node.patients import resolve_patient
        try:
            self.patient = resolve_patient(args.patient)
        except ValueError as exc:
            raise LaunchError(str(exc), 2) from None
        self.args = args
        self.nodes = [n for n in NODES if n not in args.without]
        if not self.nodes:
            raise LaunchError("--without leaves no node to run", 2)
        if args.sensors == "imu":
            self.nodes.append("estimator")
        from fes_stimulator.ramps import RampParams
        self.ramp_down_s = RampParams().ramp_down_s      # the driver's controlled stop [s], or the params file's
        if args.params_file:
            self.ramp_down_s = float(self._check_params_file().get(_ros_name("stimulator"), {}).get(
                "ramp_down_s", self.ramp_down_s))
        self.lockstep = args.mode == "lockstep"
        self.keep_logs = args.log_dir is not None
        if args.log_dir:
            try:
                prepare_log_dir(Path(args.log_dir), args.clean_log_dir)
            except (ConfigError, OSError) as exc:
                raise LaunchError(str(exc), 2) from None
        self.run_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="fes-launch-"))
        self.plant_log = self.run_dir / "plant_ticks.npz"
        from fes_msgs_py.auth import load_key, new_key_file
        self.key_file = new_key_file(self.run_dir / KEY_FILE).resolve()
        try:     # as the nodes will read it (a log dir on a file system without modes: 0777), before any starts
            load_key(self.key_file)
        except ValueError as exc:
            raise LaunchError(str(exc), 2) from None
        self.estop_file = (self.run_dir / "stimulator_driver.estop").resolve()
        self.recording_token = f"r{secrets.token_hex(8)}"    # this run's recording gate (topics.recording_ready_topic)
        self.patient_file = self.run_dir / "patient.json"      # the whole set, given to every node
        self.patient_file.write_text(json.dumps(self.patient.as_dict()["params"]))
        self.group = ProcessGroup()
        self.procs: dict[str, ManagedProcess] = {}
        self.diag: dict[str, dict] = {}          # ROS node name -> last status values
        self.diag_msg: dict[str, str] = {}
        self.diag_at: dict[str, float] = {}      # ROS node name -> when its last /diagnostics came [s, monotonic]
        self.failed = False
        self.stall = StallWatch(args.stall_timeout)
        self._after_diag: Callable[[], None] | None = None     # the supervision pass, once it runs
        self.t_start = time.monotonic()
        self.keep_awake = KeepAwake(args.keep_awake, self.cpus)
        self.scheduling: Scheduling | None = None     # fes-launch's own, once the nodes are started
        self.graph_up_s: float | None = None     # from the start of the run to every node's /diagnostics [s]

    def _check_params_file(self) -> dict[str, dict[str, object]]:
        """Every key of --params-file declared by its node, every value valid (returns the values per
        ROS node name): else exit 2."""
        a = self.args
        nodes = {_ros_name(k): _EXEC[k][1] for k in (*NODES, "estimator")}
        running = {_ros_name(k) for k in self.nodes}
        try:
            return check_params_file(a.params_file, nodes, running, a.hang_timeout, FILE_REFUSED)
        except ConfigError as exc:
            raise LaunchError(str(exc), 2) from None

    # ------------------------------------------------------------------------ commands
    def _ros_args(self, key: str) -> list[str]:
        a = self.args
        sim = "true" if self.lockstep else "false"
        pre: list[str] = ["-p", f"diagnostics_period_s:={DIAGNOSTICS_PERIOD_S!r}",    # defaults a params file may change
                          "-p", f"rt_priority:={self._rt_priority(key)}"]
        post: list[str] = []      # what the launch options decide
        if key == "plant":
            imu = a.sensors == "imu"       # the plant's exact states go to plant/true_*, read by the recorder only
            n_js = (not imu and "controller" in self.nodes) + bool(a.record) + a.wait_for_subscribers
            n_sh = (not imu and "arm" in self.nodes) + bool(a.record) + a.wait_for_subscribers
            post += ["-p", f"sensors:={a.sensors}", "-p", f"min_imu_subscribers:={imu + bool(a.record)}",
                     "-p", f"mode:={a.mode}", "-p", f"rate_hz:={a.rate_hz!r}", "-p", f"duration_s:={a.duration!r}",
                     "-p", f"log_path:={self.plant_log}", "-p", f"min_joint_states_subscribers:={n_js}",
                     "-p", f"min_shoulder_state_subscribers:={n_sh}",
                     "-p", f"min_handle_wrench_publishers:={('arm' in self.nodes) + a.wait_for_publishers}",
                     "-p", f"min_applied_publishers:={('stimulator' in self.nodes) + a.wait_for_publishers}"]
            if a.record:      # tick 0 only once the recorder has matched every publisher
                post += ["-p", "wait_for_recorder:=true", "-p", f"recorder_node:={RECORDER_NODE}",
                         "-p", f"recording_token:={self.recording_token}"]
        elif key == "estimator":
            post += ["-p", f"use_sim_time:={sim}"]
        elif key == "controller":
            post += ["-p", f"strategy:={a.strategy}", "-p", f"rate_hz:={a.rate_hz!r}", "-p", f"use_sim_time:={sim}"]
        elif key == "stimulator":
            pre += ["-p", f"watchdog_s:={max(0.1, 3.0 / a.rate_hz)!r}",   # as fes_sim.runner
                    "-p", f"max_checked_commands_per_s:={max(40.0, CHECKS_PER_TICK * a.rate_hz)!r}"]
            post += ["-p", f"use_sim_time:={sim}", "-p", f"estop_state_file:={self.estop_file}"]
        elif key == "arm":    # the arm solves the run's seated pose from patient.json itself: not
            # fes-launch before the nodes start (about 2 s of imports and solve on the start's path)
            post += ["-p", f"use_sim_time:={sim}", "-p", "seated_pose_from_patient:=true"]
        if key in ("plant", "controller", "arm", "estimator"):
            post += ["-p", f"patient:={self.patient_file}"]
        if key in ("plant", "controller", "stimulator", "arm", "estimator"):    # what they publish is signed
            post += ["-p", f"auth_key_file:={self.key_file}"]
        params = ["--params-file", str(Path(self.args.params_file).resolve())] if self.args.params_file else []
        return [*pre, *params, *post]

    def commands(self) -> list[NodeCommand]:
        """The graph's nodes in start order with their package, executable and ROS arguments:
        what fes-launch starts and what ``standing_up.launch.py`` gives ``launch_ros``."""
        return [NodeCommand(key, package_of(_EXEC[key][1]), ros_executable(_EXEC[key][0]), tuple(self._ros_args(key)))
                for key in self.nodes]

    def child_env(self) -> dict[str, str]:
        """What fes-launch adds to every node's environment beyond ROS's own variables: the run
        directory (run records), the executor, the --rt mode and CPUs, the Fast DDS profile (the
        shell's, else the graph's: ``fes_launch.processes.fastdds_profile``) and, with --record,
        the recorder's node name."""
        env = {RUN_DIR_ENV: str(self.run_dir), EXECUTOR_ENV: self.args.executor, RT_ENV: self.args.rt,
               FASTDDS_PROFILE_ENV: fastdds_profile(os.environ)}
        if self.cpus:
            env[CPU_AFFINITY_ENV] = ",".join(map(str, self.cpus))
        if self.args.record:     # the nodes count what they publish before they matched the recorder
            env[RECORDER_ENV] = RECORDER_NODE
        return env

    def _rt_priority(self, key: str) -> int:
        """The SCHED_FIFO priority fes-launch gives a process (0 with --rt off; the recorder in
        lockstep above the nodes, ``fes_graph.realtime.RECORDER_LOCKSTEP_PRIORITY``)."""
        if self.args.rt == "off":
            return 0
        return RECORDER_LOCKSTEP_PRIORITY if key == "recorder" and self.lockstep else PRIORITIES[key]

    def _metadata(self) -> dict:
        a = self.args
        text = Path(a.params_file).read_text() if a.params_file else ""
        from dataclasses import asdict

        from fes_plant_node.seated_pose import patient_seated_pose
        return {"strategy": a.strategy, "patient": self.patient.as_dict(),
                "seated_pose": asdict(patient_seated_pose(self.patient.params)), "mode": a.mode, "rate_hz": a.rate_hz, "duration_s": a.duration,
                "params_file": a.params_file or "", "params": text, "without": a.without,
                "sensors": a.sensors, "versions": _versions(), "launched_by": PROG,
                "rt": a.rt, "rt_priorities": {k: self._rt_priority(k) for k in ("launcher", "recorder", *self.nodes)},
                "cpu_affinity": list(self.cpus) if self.cpus else None, "keep_awake": a.keep_awake}

    def _start(self, key: str, argv: list[str]) -> ManagedProcess:
        # fes-launch killed (SIGKILL): the kernel sends every child SIGKILL, the driver SIGINT, so
        # that it ramps the stimulation down (its controlled stop), then exits
        death = signal.SIGINT if key == "stimulator" else signal.SIGKILL
        p = self.group.start(argv, env=self.base_env, name=key,
                             log_path=self.run_dir / f"{key}.log", death_signal=death)
        self.procs[key] = p
        program = argv[:3] if argv[1:2] == ["-m"] else argv[:1]     # python -m module, or the executable
        print(f"{PROG}: started {key} (pid {p.pid}): {' '.join(program)}", flush=True)
        return p

    # ---------------------------------------------------------------------------- run
    def run(self, stop: StopSignals) -> int:
        a = self.args
        lease = None if a.domain_id is not None else DomainLease()
        self.domain_id = a.domain_id if a.domain_id is not None else lease.domain_id
        self.base_env = ros_env(self.domain_id, extra=discovery_env(a.discovery, a.static_peer))
        self.base_env["ROS_LOG_DIR"] = str(self.run_dir / "ros_logs")
        self.base_env.pop(RECORDER_ENV, None)
        self.base_env.pop(CPU_AFFINITY_ENV, None)
        self.base_env.update(self.child_env())
        print(f"{PROG}: strategy {a.strategy}, patient {self.patient.name}, mode {a.mode}, {a.rate_hz:g} Hz, {a.duration:g} s, "
              f"ROS_DOMAIN_ID {self.domain_id}, discovery {a.discovery}"
              + (f" + static peers {';'.join(a.static_peer)}" if a.static_peer else "")
              + f", logs in {self.run_dir}", flush=True)
        dead, freed = clean_dead_segments()
        if dead:
            print(f"{PROG}: removed {dead} shared-memory segments ({freed / 1e6:.1f} MB) that killed DDS "
                  f"participants left in {SHM_DIR} (fes_launch.shm)", flush=True)
        if self.rt_missing:
            print(f"{PROG}: warning: --rt auto: real-time scheduling not available, missing "
                  f"{'; '.join(self.rt_missing)}: the graph runs on the default scheduler "
                  f"(docs/REALTIME.md)", file=sys.stderr, flush=True)
        code = 1
        ctx = None
        self.t_start = time.monotonic()
        try:
            if a.record:
                meta = self.run_dir / "metadata.json"
                meta.write_text(json.dumps(self._metadata(), indent=1))
                rec_args = ["-o", str(Path(a.record).resolve()), "--metadata-file", str(meta),
                            "--compression", a.record_compression, "--node-name", RECORDER_NODE,
                            "--rt-priority", str(self._rt_priority("recorder")),
                            "--ready-when-matched", *ready_when_matched(self.nodes, a.sensors)]
                rec = self._start("recorder", _argv("recorder", *rec_args, *(["--use-sim-time"] if self.lockstep else [])))
                self._wait_record(RECORDING, 30.0, stop)
            if a.foxglove is not None:
                self._start("foxglove", _argv("foxglove", "--port", str(a.foxglove)))
            try:
                held = self.keep_awake.start(self.group, self.base_env, self.run_dir)
            except OSError as exc:
                raise LaunchError(f"--keep-awake {a.keep_awake}: {exc}", 2) from None
            if held:
                print(f"{PROG}: keep-awake: {held}", flush=True)
            for cmd in self.commands():
                if stop.signum is None:
                    self._start(cmd.key, cmd.argv())
            if stop.signum is None:
                ctx, node = self._ros()
                self.scheduling = self._schedule_self()     # after its imports: none at real-time priority
                code = self._supervise(ctx, node, stop)
        except LaunchError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr, flush=True)
            code = exc.code
        finally:
            unschedule()         # stopping the graph and the summary are not real-time work
            self.keep_awake.stop()
            self._stop_driver_first()
            codes = self.group.stop_all(10.0, 3.0, last=("recorder",))   # the recorder once the nodes are gone
            if ctx is not None:
                ctx.try_shutdown()
            if lease is not None:
                lease.release()
        bad = {k: c for k, c in codes.items() if c not in (0, None) and k in self.procs}
        for k, c in bad.items():
            if not self.failed:
                print(f"{PROG}: {'error' if c > 0 else 'warning'}: {k} exited with code {c} when stopped",
                      file=sys.stderr)
        if code == 0 and any(c > 0 for c in bad.values()):      # a node reported an error at its exit
            code = 1
        if stop.signum is not None:
            print(f"{PROG}: interrupted by {signal.Signals(stop.signum).name}: graph stopped", file=sys.stderr)
            code = 128 + stop.signum
        summary = self._summary()
        if a.expect_standing and code == 0 and summary is not None and not summary.get("metrics", {}).get("stood_up"):
            print(f"{PROG}: error: --expect-standing: the patient did not stand up", file=sys.stderr)
            code = 3
        if a.record and "recorder" in self.procs:
            last = [ln for ln in self.procs["recorder"].output().splitlines() if ln.strip()][-1:]
            print(f"{PROG}: bag {a.record}" + (f" ({last[0].strip()})" if last else ""))
            rec = recording_summary(self.run_dir, {k: _EXEC[k][0] for k in self.procs if _EXEC[k][2] is not None})
            if rec:
                n_early = sum(rec["early"].values())
                total = sum(rec["published"].values()) - n_early
                early = (f" (and {sum(rec['early_recorded'].values())} of the {n_early} they published "
                         f"before discovery had matched them with the recorder)" if n_early else "")
                if rec["outside_graph"]:
                    print(f"{PROG}: the bag also holds, from publishers outside the graph: " + ", ".join(
                        f"{t} {n}" for t, n in sorted(rec["outside_graph"].items())))
                if not rec["lost"] and not rec["more_than_published"]:
                    print(f"{PROG}: the bag holds every one of the {total} messages the nodes "
                          f"published after discovery{early}")
                else:
                    print(f"{PROG}: warning: recorded != published: lost " + ", ".join(
                        f"{t} {n}" for t, n in sorted(rec["lost"].items())) + "; more than published "
                        + ", ".join(f"{t} {n}" for t, n in sorted(rec["more_than_published"].items())),
                        file=sys.stderr)
                if summary is not None:
                    summary["recording"] = rec
        if summary is not None and a.summary_json:
            Path(a.summary_json).write_text(json.dumps(summary, indent=2, default=_json_default))
            print(f"{PROG}: summary written to {a.summary_json}")
        if a.tick_log and self.plant_log.exists():
            shutil.copyfile(self.plant_log, a.tick_log)
        if not self.keep_logs:
            if code == 0:
                shutil.rmtree(self.run_dir, ignore_errors=True)
            else:
                print(f"{PROG}: process logs kept in {self.run_dir}", file=sys.stderr)
        return code

    def _stop_driver_first(self) -> None:
        """The controlled stop: SIGINT to the stimulator driver alone, and its ramp to zero
        (``ramp_down_s``) waited for while the plant and the recorder go on, then the rest.  A
        driver that does not exit within ``ramp_down_s`` + DRIVER_STOP_MARGIN_S gets SIGTERM,
        then SIGKILL (the device timeout then); a driver that died or was killed is not waited for."""
        p = self.procs.get("stimulator")
        if p is None or not p.running():
            return
        t0 = time.monotonic()
        code = p.stop(sigint_timeout_s=self.ramp_down_s + DRIVER_STOP_MARGIN_S, sigterm_timeout_s=3.0)
        print(f"{PROG}: stimulator stopped in {time.monotonic() - t0:.2f} s (controlled stop: ramp to zero over "
              f"{self.ramp_down_s:g} s), exit code {code}", flush=True)

    def _schedule_self(self) -> Scheduling:
        """fes-launch's own scheduling (``PRIORITIES["launcher"]``), its record in the run directory
        (the children start on SCHED_OTHER: ``fes_launch.processes``; each schedules itself)."""
        try:
            sched = schedule_process(self._rt_priority("launcher"), self.args.rt, self.cpus)
        except RealtimeUnavailable as exc:
            raise LaunchError(f"--rt required: {exc}", 2) from None
        write_record(scheduling_record_name(PROG), {"prog": PROG, "pid": os.getpid(), **sched.as_dict()},
                     self.run_dir)
        return sched

    def _wait_record(self, name: str, timeout_s: float, stop: StopSignals) -> None:
        deadline = time.monotonic() + timeout_s
        while read_record(self.run_dir, name) is None:
            self._check_exits()
            if stop.signum is not None:
                return
            if time.monotonic() > deadline:
                raise LaunchError(f"no run record {name!r} within {timeout_s:g} s")
            stop.wait(0.05)

    def _ros(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.signals import SignalHandlerOptions

        from fes_msgs_py import convert
        from fes_msgs_py import topics as T
        from fes_msgs_py.qos import qos_for

        env = self.base_env
        for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "AMENT_PREFIX_PATH",
                  FASTDDS_PROFILE_ENV):
            os.environ[k] = env[k]
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        ctx = Context()
        rclpy.init(args=["fes_launch"], context=ctx, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("fes_launch", context=ctx)

        def on_diag(msg) -> None:
            for s in convert.diagnostics_from_msg(msg):
                name = s.name.split(":", 1)[0]
                self.diag[name] = s.values
                self.diag_msg[name] = s.message
                self.diag_at[name] = time.monotonic()
            if self._after_diag is not None:
                self._after_diag()

        node.create_subscription(convert.DiagnosticArray, T.DIAGNOSTICS, on_diag, qos_for(T.DIAGNOSTICS))
        return ctx, node

    def _exit_record(self, key: str) -> dict[str, Any]:
        """The child's exit record (``fes_graph.main.run_node``), {} if it wrote none."""
        return read_record(self.run_dir, exit_record_name(_EXEC[key][0])) or {}

    def _plant_exited_finished(self) -> bool:
        """The plant exited with code 0 and its exit record says the run was finished."""
        p = self.procs.get("plant")
        if p is None or p.running() or p.returncode != 0:
            return False
        return bool((self._exit_record("plant").get("final") or {}).get("finished"))

    def _how_it_ended(self, key: str, p: ManagedProcess) -> str:
        """'died: killed by SIGKILL', 'died with exit code 1', 'exited with code 0 on SIGTERM from outside'."""
        rc = p.returncode
        assert rc is not None
        if rc < 0:
            sig = signal.Signals(-rc)
            if sig == signal.SIGXCPU:      # only RLIMIT_RTTIME's soft limit sends it here (no RLIMIT_CPU is set)
                # the priority it asked for: a spin may start before its scheduling record is written
                sched = read_record(self.run_dir, scheduling_record_name(_EXEC[key][0])) or {}
                prio = sched.get("priority") or self._rt_priority(key)
                return (f"died: killed by SIGXCPU: RLIMIT_RTTIME, it ran {RTTIME_SOFT_US // 1000} ms at "
                        f"real-time priority {prio} without blocking (a spinning thread)")
            return f"died: killed by {sig.name}"
        if rc > 0:
            return f"died with exit code {rc}"
        by = self._exit_record(key).get("stopped_by")
        return f"exited with code 0 on {by} from outside" if by else "exited with code 0"

    def _check_exits(self) -> bool:
        """True when the plant exited after finishing the run; LaunchError naming the first other
        child no longer running, and how (exit code, signal), otherwise False."""
        for key, p in self.procs.items():
            if p.running():
                continue
            if key == "plant" and self._plant_exited_finished():
                return True
            self.failed = True
            unfinished = " before the run finished" if key == "plant" else ""
            raise LaunchError(f"{key} (pid {p.pid}) {self._how_it_ended(key, p)}{unfinished}; "
                              f"last output:\n{_tail(p)}")
        return False

    def _check_hangs(self, now: float) -> None:
        """LaunchError naming a node that was up and sent no /diagnostics for --hang-timeout
        seconds [wall]; the node is killed first (a hung process cannot stop cleanly)."""
        for name, t in self.diag_at.items():
            key = _KEY_OF.get(name)
            if key not in self.procs or now - t <= self.args.hang_timeout:
                continue
            p = self.procs[key]
            p.send_signal(signal.SIGKILL)
            self.failed = True
            raise LaunchError(f"{key} (pid {p.pid}) hung: no /diagnostics for {now - t:.1f} s "
                              f"(--hang-timeout {self.args.hang_timeout:g} s); killed")

    def _check_intrusions(self) -> None:
        """LaunchError (exit 1) naming the topic and the stranger's node of the first intrusion a
        node reports in /diagnostics (``fes_graph.trust``: that node has stopped its output)."""
        for name, values in self.diag.items():
            text = values.get("intrusion", "-")
            if text != "-":
                self.failed = True
                raise LaunchError(f"intrusion on {values.get('intrusion_topic', '?')} by node "
                                  f"{values.get('intrusion_node', '?')}, reported by {name}: {text}")

    def _check_stall(self, now: float, running: set[str]) -> None:
        """Lockstep: LaunchError naming the input the plant waits for when no tick came for
        --stall-timeout seconds (``fes_launch.stall``)."""
        plant = self.diag.get("plant")
        if not self.lockstep or plant is None:
            return
        silent = self.stall.stalled_s(plant, now)
        if silent is not None:
            self.failed = True
            raise LaunchError(f"lockstep stalled: no tick for {silent:.1f} s (--stall-timeout "
                              f"{self.args.stall_timeout:g} s): {stalled_input(plant, self.diag, running)}")

    def _supervise(self, ctx, node, stop: StopSignals) -> int:
        """Spin fes-launch's node until the run is finished (0), a signal came (1) or a fault
        (LaunchError, raised by a pass).  A pass runs after every /diagnostics message and every
        SUPERVISE_PERIOD_S [s] (a steady timer: child exits and hangs have no message)."""
        from rclpy.clock import Clock, ClockType

        a = self.args
        ex = make_executor(a.executor, context=ctx)
        ex.add_node(node)
        expected = {_EXEC[k][2] for k in self.nodes}
        done = stop.future(ex)
        t0 = time.monotonic()
        st: dict[str, Any] = {"up_at": None, "last_print": 0.0, "last_pass": t0,
                              "gate": None if a.record else False}    # the recording handshake (None: still closed)

        def supervise() -> None:
            if done.done():
                return
            try:
                code = self._pass(node, expected, t0, st)
            except LaunchError as exc:     # raised after the spin, not through the executor
                code = exc
            if code is not None:
                done.set_result(code)

        self._after_diag = supervise
        node.create_timer(SUPERVISE_PERIOD_S, supervise, clock=Clock(clock_type=ClockType.STEADY_TIME))
        stop.spin(ex, done)
        if stop.signum is not None:
            return 1
        if isinstance(done.result(), LaunchError):
            raise done.result()
        return done.result()

    def _pass(self, node, expected: set[str], t0: float, st: dict[str, Any]) -> int | None:
        """One supervision pass: 0 when the run is finished, None to go on; LaunchError on a fault."""
        a = self.args
        if self._check_exits():
            print(f"{PROG}: run finished: the plant exited after the end of the run", flush=True)
            return 0
        now = time.monotonic()
        if now - st["last_pass"] > LAUNCHER_STALL_S:      # we were not scheduled: not the nodes' silence
            self.diag_at = dict.fromkeys(self.diag_at, now)
            self.stall.restart(now)
        st["last_pass"] = now
        self._check_hangs(now)
        self._check_intrusions()
        if st["gate"] is None and recording_connected(self.run_dir, self.diag, expected):
            from std_msgs.msg import Empty

            from fes_msgs_py.topics import recording_ready_topic
            st["gate"] = node.create_subscription(Empty, recording_ready_topic(self.recording_token),
                                                  lambda _m: None, 1)
            print(f"{PROG}: recording connected after {now - t0:.1f} s (the recorder and every "
                  f"publisher matched): the plant may start", flush=True)
        if st["up_at"] is None:
            if expected <= set(self.diag):
                st["up_at"] = now
                self.graph_up_s = now - self.t_start
                print(f"{PROG}: graph up after {self.graph_up_s:.1f} s: {', '.join(sorted(expected))}", flush=True)
            elif now - t0 > a.graph_timeout:
                missing = sorted(expected - set(self.diag))
                raise LaunchError(f"graph not up within {a.graph_timeout:g} s: no /diagnostics from "
                                  f"{', '.join(missing)}")
            return None
        if a.record and st["gate"] is None and now - st["up_at"] > a.graph_timeout:    # the plant waits for it
            gaps = recording_gaps(self.run_dir, self.diag, expected)
            raise LaunchError(f"recording not connected within {a.graph_timeout:g} s of graph up (nothing was "
                              f"run): {'; '.join(gaps[:4])}{'; ...' if len(gaps) > 4 else ''}")
        self._check_stall(now, expected)       # from graph up: tick 0 waits for the graph's matching before
        if "plant" in self.nodes:
            plant = self.diag.get("plant", {})
            if plant.get("state") == "finished":
                print(f"{PROG}: run finished: {self.diag_msg.get('plant', '')}", flush=True)
                return 0
            if now - st["last_print"] >= 1.0:
                st["last_print"] = now
                print(f"{PROG}: {self.diag_msg.get('plant', 'waiting for the plant')}", flush=True)
        else:
            if now - st["up_at"] >= a.duration:
                print(f"{PROG}: {a.duration:g} wall seconds elapsed (no plant)", flush=True)
                return 0
            if now - st["last_print"] >= 1.0:
                st["last_print"] = now
                print(f"{PROG}: running without plant: {now - st['up_at']:.1f} / {a.duration:g} s", flush=True)
        return None

    # -------------------------------------------------------------------------- summary
    def _summary(self) -> dict | None:
        if "plant" not in self.nodes:
            print(f"{PROG}: no plant in the graph: no metrics")
            return None
        if not self.plant_log.exists():
            print(f"{PROG}: the plant wrote no per-tick log: no metrics", file=sys.stderr)
            return None
        from fes_plant_node.tick_log import read_plant_log
        from fes_sim.plant_log import run_arrays_from_log
        from fes_sim.metrics import compute_metrics, summary_text

        cols, stats = read_plant_log(str(self.plant_log))
        stats["scheduling"] = self._scheduling_summary()
        summary: dict = {"strategy": self.args.strategy, "mode": self.args.mode, "rate_hz": self.args.rate_hz,
                         "executor": self.args.executor, "rt": self.args.rt,
                         "keep_awake": self.args.keep_awake, "graph_up_s": self.graph_up_s,
                         "graph": stats}
        if not stats["finished"]:
            print(f"{PROG}: partial run: the plant stopped at t = {stats['t_s']:.3f} s of {self.args.duration:g} s")
        elif stats.get("ended_early"):
            print(f"{PROG}: the run ended early at t = {stats['t_s']:.3f} s of {self.args.duration:g} s: "
                  f"{stats['ended_early']}")
        if stats["ticks"] >= 2:
            arrays = run_arrays_from_log(cols, self.patient.params, wall_s=stats["wall_s"] or 0.0)
            metrics = compute_metrics(arrays, self.args.strategy)
            metrics["realtime_factor"] = stats["realtime_factor"]   # from the end of the start handshake
            summary["metrics"] = metrics
            print(summary_text(metrics))
        else:
            print(f"{PROG}: only {stats['ticks']} ticks: no metrics")
        g = stats
        wall = "-" if g["wall_s"] is None else f"{g['wall_s']:.2f}"
        lat = "/".join("-" if g[k] is None else f"{g[k]:.3f}" for k in ("latency_p50_ms", "latency_p99_ms",
                                                                           "latency_max_ms"))
        print(f"  scheduling: {scheduling_text(stats['scheduling'])}")
        print(f"  graph: {g['ticks']} ticks ({g['mode']}, {g['rate_hz']:g} Hz) in {wall} s wall, "
              f"republished {g['republished']}, late timer ticks caught up {g.get('overruns', 0)}\n"
              f"  deadline misses {g['deadline_misses']} ({100 * g['deadline_miss_fraction']:.1f} % of ticks; "
              f"handle_wrench {g['missed_handle_wrench']}, stimulation/applied {g['missed_applied']})\n"
              f"  latency state -> stimulation/applied p50/p99/max {lat} ms over {g['latency_samples']} ticks",
              flush=True)
        return summary


    def _scheduling_summary(self) -> dict[str, dict]:
        """node key (and "launcher") -> its scheduling record (none for a process that wrote none)."""
        by_prog = read_scheduling(self.run_dir)
        out = {"launcher": by_prog[PROG]} if PROG in by_prog else {}
        for key in self.procs:
            rec = by_prog.get(_EXEC[key][0])
            if rec is not None:
                out[key] = rec
        return out


def scheduling_text(scheduling: dict[str, dict]) -> str:
    """'plant FIFO 60, controller FIFO 56, ..., launcher FIFO 40 (memory locked)' or with OTHER."""
    parts = [f"{k} {'FIFO ' + str(r['priority']) if r['policy'] == 'SCHED_FIFO' else 'OTHER'}"
             for k, r in scheduling.items()]
    locked = all(r["memory_locked"] for r in scheduling.values())
    return ", ".join(parts) + (" (memory locked)" if locked else "")


def _json_default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with StopSignals(restore=True) as stop:   # also when started with SIGINT ignored
            return Launch(args).run(stop)
    except LaunchError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.code
    except Exception as exc:  # no traceback for the user; the logs have the details
        print(f"{PROG}: error: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
