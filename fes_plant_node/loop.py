"""The plant node's tick logic without ROS: :class:`PlantLoop` and its per-tick log.

:class:`PlantLoop` is the plant's side of a tick in both modes: which inputs belong to t_k,
when the plant may integrate, what is held and counted as a deadline miss, the publish ->
``stimulation/applied`` latency, and the per-tick log written at exit (NPZ,
:func:`read_plant_log`).  ``node.py`` beside it is the rclpy shell.

Nothing here grows with the length of a run: the log is spooled to disk in chunks
(:class:`~fes_plant_node.tick_log.TickLog`), the latencies are counted in a fixed-resolution
histogram (:class:`~fes_plant_node.latency.LatencyHistogram`) and the publish times are kept
for the last :data:`PUBLISH_WINDOW_TICKS` ticks only.
"""
from __future__ import annotations

from collections import OrderedDict
import math
import time

import numpy as np

from fes_msgs_py import auth
from fes_msgs_py.channels import N_CHANNELS
from fes_msgs_py.joints import JOINTS
from fes_msgs_py.plausible import Plausibility
from fes_msgs_py.signed import HANDLE_WRENCH
from fes_msgs_py.shoulder import ShoulderLoad
from fes_msgs_py.stimulation import StimulationCommand, zero_command
from fes_msgs_py.timebase import check_rate_hz, tick_ns, tick_seconds
from fes_msgs_py.validate import JOINT_ANGLE_MAX_RAD, JOINT_RATE_MAX_RAD_S, bounded
from fes_plant_node.integrator import DEFAULT_SCHEME, step_for_tick
from fes_plant_node.params import PlantParams
from fes_plant_node.plant import Plant, PlantOutput, SimulationDiverged
from fes_plant_node.latency import LatencyHistogram
from fes_plant_node.tick_log import CHUNK_ROWS, TickLog
from fes_stimulator.limits import DeviceLimits
from fes_stimulator.safety import command_problems

#: What any stimulator may deliver (RehaStim 2 ceilings): applied stimulation outside is refused.
DEVICE_LIMITS = DeviceLimits()

MODES: tuple[str, ...] = ("lockstep", "realtime")

#: How many of the newest ticks' publish times are kept: a stimulation/applied for an older tick
#: is not timed (counted in ``latency_expired``), a handle_wrench for one is not held (realtime).
#: 10.24 s at 100 Hz: an answer that late answers nothing.
PUBLISH_WINDOW_TICKS = 1024


class PlantLoop:
    """The plant node's tick logic (no ROS); times are int ns.

    Tick k is at plant time t_k = ``tick_ns(k, rate_hz)``; its stamp (:attr:`stamp_ns`, the
    key inputs are matched by) is ``stamp_epoch_ns + t_k``: plant time in lockstep (epoch 0,
    sim time), ROS time in realtime (:meth:`start_stamps`: the wall clock as tick 0 is published,
    and again as it is republished - plant time stands still during the start handshake, and
    restamping each copy of tick 0 keeps the stamps on the wall clock; an answer to an earlier
    copy is stale, and the run goes on from the copy answered).  The per-tick log is in plant time (``t_ns``, and
    ``input_stamp_ns`` minus the epoch); ``stats()['stamp_epoch_ns']`` gives the epoch.

    Tick k: :meth:`state` gives the output at t_k to publish, :meth:`published` marks it sent
    (wall time now_ns, a monotonic clock), inputs arrive by :meth:`on_load` /
    :meth:`on_applied`, and :meth:`advance` integrates [t_k, t_k+1).

    * lockstep: only inputs stamped t_k that arrive after the state of t_k was published count
      (an answer cannot precede its question: anything else is stale and counted); the plant
      advances when both are there (:meth:`ready`), never before.
    * realtime: :meth:`advance` is called by the wall-clock timer; a missing input is held from
      the last one received (applied: the newest message in arrival order - e.g. a watchdog
      zero; load: the newest stamped <= t_k) and counted as a deadline miss.

    Latency = arrival (first, by stamp) of ``stimulation/applied`` for t_k minus the publish of
    t_k's state, both on the plant's monotonic clock; tick 0 (the start handshake) is excluded.
    Only the newest :data:`PUBLISH_WINDOW_TICKS` ticks can be timed (an older one counts in
    ``latency_expired``); one that arrives after its row was spooled to disk (a full chunk of
    ``log_chunk_rows`` rows is spooled as the next row is logged) is in the statistics but not
    in the log's ``latency_ns`` column (-1 there; counted in ``latency_after_flush``).  The statistics' percentiles come from
    :class:`~fes_plant_node.latency.LatencyHistogram` (its resolution is stated there).

    Inputs are trusted only when valid: ``stimulation/applied`` must carry the driver's tag
    (``applied_verifier``, ``fes_msgs_py.auth``) and lie within the device limits
    (``fes_stimulator.safety.command_problems``); anything else is counted and ignored
    (:meth:`on_applied`), like an undecodable handle_wrench (:meth:`reject_input`).

    **The emulated device stops by itself** (realtime): with no valid ``stimulation/applied``
    for ``device_timeout_s`` of the monotonic clock, the stimulation integrated is zero (as a
    RehaStim 2 stops when its host goes silent) until a valid one arrives; counted in
    ``device_timeouts`` (events) and ``device_timeout_ticks``.  In lockstep the plant does not
    advance without its inputs, so no time passes for the patient.
    """

    def __init__(self, mode: str, rate_hz: float, duration_s: float = 0.0,
                 plant_params: PlantParams | None = None, dt_s: float | None = None, *,
                 scheme: str = DEFAULT_SCHEME,
                 applied_verifier: auth.Verifier | None = None, device_timeout_s: float = 1.0,
                 log_dir: str | None = None, log_chunk_rows: int = CHUNK_ROWS) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        check_rate_hz(rate_hz)
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s must be >= 0 s, got {duration_s!r}")
        if not (math.isfinite(device_timeout_s) and device_timeout_s > 0):
            raise ValueError(f"device_timeout_s must be > 0 s, got {device_timeout_s!r}")
        self.rate_hz = float(rate_hz)
        self.applied_verifier = applied_verifier
        self.plausibility: Plausibility | None = None   # bounds of handle_wrench (fes_msgs_py.plausible)
        self.device_timeout_ns = round(device_timeout_s * 1e9)
        self._last_valid_applied_ns: int | None = None
        self._device_stopped = False
        self.device_timeouts = 0
        self.device_timeout_ticks = 0
        self.applied_rejected = 0
        self.applied_last_rejection = ""
        self.inputs_rejected: dict[str, int] = {}
        self.last_input_rejection = ""
        self.total_ticks = round(duration_s * rate_hz) if duration_s > 0 else 0   # 0: run until stopped
        self.tick_s = 1.0 / self.rate_hz
        if dt_s is None:                     # the convergence study's step for this tick
            dt_s = step_for_tick(self.tick_s, (plant_params or PlantParams()).activation.t_delay_s)
        self.plant = Plant(plant_params, dt_s=dt_s, scheme=scheme)
        # a throwaway tick loads (or compiles) the integrator before the first real tick
        Plant(plant_params, dt_s=dt_s, scheme=scheme).step(np.zeros(N_CHANNELS), np.zeros(N_CHANNELS),
                                                           ShoulderLoad(), 1.0 / rate_hz)
        self.k = 0
        self.stamp_epoch_ns = 0              # the stamp of tick 0 [ns] (start_stamps)
        self.out: PlantOutput = self.plant.output()
        self.finished = False
        self.ended_early = ""                # why the run ended before its duration ('' if it did not)
        # stamp -> [wall ns of the state publish, tick k, timed?]: the newest PUBLISH_WINDOW_TICKS
        self._published: OrderedDict[int, list] = OrderedDict()
        self._published_any = False
        self._last_publish_ns: int | None = None
        self._load: dict[int, ShoulderLoad] = {}
        self._applied: dict[int, StimulationCommand] = {}
        self._held_load: tuple[int, ShoulderLoad] = (-1, ShoulderLoad())
        self._held_applied: StimulationCommand = zero_command(0)
        self.latency = LatencyHistogram()
        self._latency_now: int = -1          # latency of the current tick's row, before it is logged [ns]
        self.latency_after_flush = 0
        self.latency_expired = 0
        self.stale = 0
        self.misses_load = 0
        self.misses_applied = 0
        self.deadline_misses = 0               # ticks with at least one input missing
        self.republished = 0
        self.overruns = 0
        self.started_wall_ns: int | None = None
        self.finished_wall_ns: int | None = None
        self.log = TickLog(log_dir, log_chunk_rows)

    # ------------------------------------------------------------------------ tick state
    @property
    def t_ns(self) -> int:
        """Plant time of tick k since the start of the run [ns]."""
        return tick_ns(self.k, self.rate_hz)

    @property
    def stamp_ns(self) -> int:
        """The header stamp of tick k [ns]: plant time (lockstep) or ROS time (realtime)."""
        return self.stamp_epoch_ns + self.t_ns

    def start_stamps(self, wall_ns: int) -> None:
        """realtime: stamp tick k with wall_ns + t_k (wall_ns: the wall clock [ns] as tick 0 is
        published or republished); while the run is at tick 0 only, with a start after the last."""
        if self.mode != "realtime" or self.k != 0 or self.started_wall_ns is not None:
            raise RuntimeError("start_stamps: realtime only, while tick 0 is not answered")
        if self._published_any and wall_ns <= self.stamp_epoch_ns:
            raise RuntimeError(f"start_stamps: {wall_ns} ns is not after the last start {self.stamp_epoch_ns} ns")
        self.stamp_epoch_ns = int(wall_ns)

    def published(self, now_ns: int) -> None:
        known = self.stamp_ns in self._published
        if known or (self._published_any and self.k == 0):     # tick 0 again: restamped in realtime
            self.republished += 1
        self._last_publish_ns = now_ns
        self._published_any = True
        if known:
            return
        self._published[self.stamp_ns] = [now_ns, self.k, False]
        while len(self._published) > PUBLISH_WINDOW_TICKS:
            self._published.popitem(last=False)

    # ---------------------------------------------------------------------------- inputs
    def on_load(self, load: ShoulderLoad, stamp_ns: int, now_ns: int) -> bool:
        """handle_wrench arrived; returns :meth:`ready`.  A load beyond :attr:`plausibility`'s
        bounds is counted (:meth:`reject_input`) and changes nothing."""
        problem = None if self.plausibility is None else self.plausibility.load_problem(load)
        if problem is not None:
            self.reject_input(HANDLE_WRENCH, f"implausible: {problem}")
            return self.ready()
        if self._accept(stamp_ns):
            self._load.setdefault(stamp_ns, load)
        if self.mode == "realtime" and stamp_ns in self._published and stamp_ns >= self._held_load[0]:
            self._held_load = (stamp_ns, load)
        return self.ready()

    def on_applied(self, cmd: StimulationCommand, now_ns: int, tag: str = "", clock_ns: int = 0) -> bool:
        """stimulation/applied arrived (tag: its authentication tag; clock_ns: the time base the
        driver signs with - plant time in lockstep, wall time in realtime); returns :meth:`ready`.
        An invalid or unauthorised message is counted and changes nothing."""
        problem = self._applied_problem(cmd, tag, clock_ns)
        if problem is not None:
            self.applied_rejected += 1
            self.applied_last_rejection = bounded(problem)
            return self.ready()
        self._last_valid_applied_ns = now_ns
        stamp = cmd.stamp_ns
        self._time_applied(stamp, now_ns)
        if self._accept(stamp):
            self._applied.setdefault(stamp, cmd)
        if self.mode == "realtime":
            self._held_applied = cmd
        return self.ready()

    def _time_applied(self, stamp: int, now_ns: int) -> None:
        """The latency of tick `stamp` at its first valid stimulation/applied (tick 0 excluded)."""
        entry = self._published.get(stamp)
        if entry is None:
            if self._published and self.stamp_epoch_ns <= stamp < next(iter(self._published)):
                self.latency_expired += 1       # published, but older than the window
            return
        sent, k, timed = entry
        if timed or k == 0:
            return
        entry[2] = True
        latency = now_ns - sent
        self.latency.add(latency)
        if k == self.log.rows:                  # its row is not logged yet
            self._latency_now = latency
        elif not self.log.set("latency_ns", k, latency):
            self.latency_after_flush += 1

    def _applied_problem(self, cmd: StimulationCommand, tag: str, clock_ns: int) -> str | None:
        if self.applied_verifier is not None:
            problem = auth.stimulation_problem(self.applied_verifier, cmd, tag, clock_ns)
            if problem is not None:
                return problem
        problems = command_problems(cmd, DEVICE_LIMITS)
        return "; ".join(problems) if problems else None

    def reject_input(self, topic: str, reason: str) -> None:
        """An input that could not be decoded (e.g. a NaN in handle_wrench): counted, ignored."""
        self.inputs_rejected[topic] = self.inputs_rejected.get(topic, 0) + 1
        self.last_input_rejection = bounded(f"{topic}: {reason}")

    def _device_applied(self, applied: StimulationCommand, now_ns: int) -> StimulationCommand:
        """realtime: zero once no valid stimulation/applied came for device_timeout_s."""
        last = self._last_valid_applied_ns
        silent = self.mode == "realtime" and last is not None and now_ns - last > self.device_timeout_ns
        if silent and not self._device_stopped:
            self.device_timeouts += 1
        self._device_stopped = silent
        if not silent:
            return applied
        self.device_timeout_ticks += 1
        return zero_command(applied.stamp_ns)

    def answers_tick(self, stamp_ns: int) -> bool:
        """Does an input stamped stamp_ns answer the current tick (after its publish)?"""
        return not self.finished and stamp_ns == self.stamp_ns and stamp_ns in self._published

    def _accept(self, stamp_ns: int) -> bool:
        if self.answers_tick(stamp_ns):
            return True
        self.stale += 1      # lockstep: ignored; realtime: too late for its tick (or unknown)
        return False

    def sorted_out(self, stamp_ns: int, unsigned_applied: bool = False) -> bool:
        """A flood's message sorted out from its header alone (``convert.raw_header``), before it is
        deserialized or its tag computed: True (counted) for a ``stimulation/applied`` without a
        tag (unsigned, as :meth:`on_applied` would reject it); in both modes for any input before
        tick 0 is published (nothing was asked yet, so nothing can answer: stale, as
        :meth:`_accept` would count it - a flood that came before the graph was connected was
        decoded in full and its backlog starved the plant's timers, fes-launch then named it
        hung); and in lockstep for any input not stamped with the current tick (stale, not
        decoded: a malformed one is then counted stale, not rejected; realtime holds the newest
        applied whatever its stamp)."""
        if unsigned_applied:
            self.applied_rejected += 1
            self.applied_last_rejection = "unsigned: no authentication tag"
            return True
        if not self._published_any:
            self.stale += 1
            return True
        if self.mode == "lockstep" and not self.answers_tick(stamp_ns):
            self.stale += 1
            return True
        return False

    def ready(self) -> bool:
        """Both inputs of t_k are there (lockstep: the condition to advance)."""
        t = self.stamp_ns
        return not self.finished and t in self._published and t in self._load and t in self._applied

    def waiting_s(self, now_ns: int) -> float:
        """Wall seconds since the state of t_k was last published (0 before the first)."""
        sent = self._last_publish_ns
        return 0.0 if sent is None else (now_ns - sent) / 1e9

    def realtime_due(self, now_ns: int) -> int:
        """realtime: how many advances are due at wall time now_ns (monotonic ns).

        Advance k (integrating [t_k, t_k+1)) is due at start + k * tick, start being the first
        advance (end of the tick-0 handshake): plant time keeps pace with the wall clock even
        when a timer callback comes late (the ticks caught up are counted in ``overruns``; their
        inputs are normally missing, so they also count as deadline misses).
        """
        if self.started_wall_ns is None or self.finished:
            return 0
        target = (now_ns - self.started_wall_ns) // round(self.tick_s * 1e9) + 1
        due = max(0, target - self.k)
        self.overruns += max(0, due - 1)
        return due

    # --------------------------------------------------------------------------- advance
    def advance(self, now_ns: int) -> PlantOutput | None:
        """Integrate [t_k, t_k+1) with t_k's inputs (held if missing: realtime only).

        Returns the output at t_k+1 to publish, or None when the run is finished.
        """
        if self.finished:
            return None
        t = self.stamp_ns
        if self.mode == "lockstep" and not self.ready():
            raise RuntimeError(f"lockstep advance at t = {t} ns without both inputs")
        if self.started_wall_ns is None:
            self.started_wall_ns = now_ns       # the start handshake (tick 0) is over
        load = self._load.get(t)
        applied = self._applied.get(t)
        miss_l, miss_a = load is None, applied is None
        if miss_l:
            load = self._held_load[1]
            self.misses_load += 1
        if miss_a:
            applied = self._held_applied
            self.misses_applied += 1
        if miss_l or miss_a:
            self.deadline_misses += 1
        applied = self._device_applied(applied, now_ns)
        self._log(self.out, load, applied, miss_l, miss_a)
        self._load = {s: v for s, v in self._load.items() if s > t}
        self._applied = {s: v for s, v in self._applied.items() if s > t}
        try:
            out = self.plant.step(applied.pulse_width_us, applied.frequency_hz, load, self.tick_s)
            early = beyond_contract(out)
        except SimulationDiverged as exc:
            early = str(exc)
        if early:
            self._finish(now_ns, early)
            return None
        self.out = out
        self.k += 1
        if self.total_ticks and self.k >= self.total_ticks:
            self._finish(now_ns)
            return None
        return self.out

    def _finish(self, now_ns: int, early: str = "") -> None:
        """The run is over (``early``: why before its duration); nothing more advances."""
        self.finished, self.finished_wall_ns, self.ended_early = True, now_ns, early

    def _log(self, o: PlantOutput, load: ShoulderLoad, applied: StimulationCommand, miss_l: bool,
             miss_a: bool) -> None:
        latency, self._latency_now = self._latency_now, -1
        self.log.append((self.t_ns, o.joint_angle_rad, o.joint_rate_rad_s, o.theta_rad, o.hip_m,
                         o.shoulder_m, o.seat_force_n, o.ground_reaction_n, o.cop_m, o.cop_ok,
                         (load.force_x_n, load.force_y_n, load.moment_nm), applied.pulse_width_us,
                         applied.frequency_hz, miss_l, miss_a, latency, applied.stamp_ns - self.stamp_epoch_ns))

    # ------------------------------------------------------------------------- reporting
    def waiting_for(self) -> list[str]:
        """The inputs of the current tick not there yet (``handle_wrench``, ``stimulation/applied``):
        what a lockstep plant waits for (empty once finished or before tick 0 is published)."""
        t = self.stamp_ns
        if self.finished or t not in self._published:
            return []
        return [name for name, got in (("handle_wrench", self._load), ("stimulation/applied", self._applied))
                if t not in got]

    def stats(self) -> dict:
        lat = self.latency
        wall = None
        if self.started_wall_ns is not None:
            end = self.finished_wall_ns if self.finished_wall_ns is not None else time.monotonic_ns()
            wall = (end - self.started_wall_ns) / 1e9
        n = self.log.rows
        rtf = (n - 1) * self.tick_s / wall if wall and n > 1 else None
        return {"mode": self.mode, "rate_hz": self.rate_hz, "ticks": n, "ticks_total": self.total_ticks,
                "t_s": tick_seconds(self.t_ns), "finished": self.finished, "ended_early": self.ended_early or None,
                "deadline_misses": self.deadline_misses, "missed_handle_wrench": self.misses_load,
                "missed_applied": self.misses_applied,
                "deadline_miss_fraction": self.deadline_misses / n if n else 0.0,
                "latency_samples": lat.count, "latency_p50_ms": lat.percentile_ms(50),
                "latency_p99_ms": lat.percentile_ms(99),
                "latency_max_ms": lat.max_ns / 1e6 if lat.count else None,
                "latency_after_flush": self.latency_after_flush, "latency_expired": self.latency_expired,
                "republished": self.republished, "overruns": self.overruns, "stale_inputs": self.stale, "wall_s": wall,
                "realtime_factor": rtf, "applied_rejected": self.applied_rejected,
                "applied_last_rejection": self.applied_last_rejection,
                "inputs_rejected": sum(self.inputs_rejected.values()),
                "last_input_rejection": self.last_input_rejection,
                "device_timeouts": self.device_timeouts, "device_timeout_ticks": self.device_timeout_ticks,
                "device_stopped": self._device_stopped, "started_monotonic_ns": self.started_wall_ns,
                "stamp_epoch_ns": self.stamp_epoch_ns, "stamp_ns": self.stamp_ns,
                "waiting_for": ", ".join(self.waiting_for()) or "-"}

    def log_arrays(self) -> dict[str, np.ndarray]:
        """The per-tick log read back whole (tests, short runs)."""
        return self.log.arrays()

    def write_log(self, path: str) -> None:
        """Per-tick log + stats (JSON string) as NPZ, streamed from the spool, written atomically
        (tmp file + rename); the spool is removed."""
        self.log.write_npz(path, self.stats())
        self.log.close()


def beyond_contract(o: PlantOutput) -> str:
    """Why o's joint state is outside what ``joint_states`` carries (|phi| <= pi rad, |phi_dot| <=
    100 rad/s, ``fes_msgs_py.validate``), naming the joint and the value; '' if it is inside."""
    for what, values, limit, unit in (("phi", o.joint_angle_rad, JOINT_ANGLE_MAX_RAD, "rad"),
                                      ("phi_dot", o.joint_rate_rad_s, JOINT_RATE_MAX_RAD_S, "rad/s")):
        for joint, value in zip(JOINTS, values):
            if not abs(value) <= limit:
                return (f"the state left the model's range at t = {o.t_s:.3f} s: {joint} {what} = "
                        f"{value:.4f} {unit}, beyond +-{limit:.4g} {unit} (the patient fell)")
    return ""
