"""Plant node (console script ``fes-plant-node``): the direct dynamic model in the graph.

Publishes, stamped t_k (lockstep: plant time since the start of the run, int ns; realtime: ROS
time, the wall clock when the answered copy of tick 0 was published + plant time,
``PlantLoop.stamp_ns``; the signed tags carry that start, ``fes_msgs_py.timebase.RunStart``):
``/clock`` (lockstep only, before everything else), ``joint_states``, ``shoulder_state``,
``plant/ground_reaction`` (torque.z = COP x * F_y), ``plant/seat_reaction``, ``plant/muscles``
(the nine muscle groups of params.MUSCLE_GROUPS), ``plant/stick_figure`` (at a viewer rate:
``stick_figure_period_s``, decided on plant time, so the same ticks in every run) and ``/diagnostics``.
With ``sensors:=imu`` the exact ``joint_states`` / ``shoulder_state`` go to ``plant/true_joint_states`` /
``plant/true_shoulder_state`` and the plant also publishes ``imu/shank``, ``imu/thigh``, ``imu/trunk``
(``fes_plant_node.imu``, parameters ``imu_*``; best-effort sensor QoS) for ``fes-imu-estimator``.
Subscribes ``handle_wrench`` and ``stimulation/applied``.  What the graph consumes
(``joint_states``, ``shoulder_state``, ``imu/*``) is signed with the run's key
(``fes_msgs_py.signed``); ``handle_wrench`` must be signed by the arm model (``input_trust``
signed, ``fes_graph.trust``) and within the arms' bounds (``handle_*_max_*``), else it is
counted and ignored.  All tick logic is
``fes_plant_node.loop.PlantLoop``; all conversion ``fes_msgs_py.convert``.

Modes (parameter ``mode``):

* ``lockstep``: publish t_k, wait for ``handle_wrench`` and ``stimulation/applied`` stamped t_k,
  integrate, repeat - as fast as the graph answers; a tick nobody answered within
  ``republish_s`` is published again (the other nodes answer a repeated stamp identically).
* ``realtime``: tick 0 is a lockstep handshake (so the graph is connected; each copy restamped with
  the wall clock, so the stamps do not trail it by the handshake), then a wall-clock
  timer at ``rate_hz`` integrates with whatever arrived (missing inputs held, counted as
  deadline misses) and publishes the next state - after a late timer callback the state of
  every caught-up tick, each stamped t_k; publish -> applied latency is measured.
* ``wait_for_recorder`` (set by ``fes-launch --record``): tick 0 waits for the recording
  handshake too, so a bag has every message from tick 0 (docs/GRAPH.md "Recording and replay").

Run alone::

    fes-plant-node --ros-args -p mode:=lockstep -p rate_hz:=100 -p duration_s:=5 \\
        -p log_path:=/tmp/plant.npz

At exit (SIGINT/SIGTERM) or when ``duration_s`` is reached it writes the per-tick log to
``log_path`` (NPZ, see ``PlantLoop.write_log``) and prints its statistics.  A run the plant
ends early (the integration diverged, or a joint left |phi| <= pi: the patient fell;
``PlantLoop``) is finished there: the same log and statistics, its ``/diagnostics`` ERROR
"finished early (why)".
"""
from __future__ import annotations

import math
import os
import sys
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from fes_msgs_py import auth, convert, signed
from fes_msgs_py import topics as T
from fes_msgs_py.figure import stick_figure
from fes_msgs_py.timebase import starts_period
from fes_graph.counting import PublishCounts
from fes_msgs_py.qos import flood_qos, qos_for
from fes_msgs_py.channels import MUSCLE_GROUPS
from fes_plant_node.patient_param import PATIENT_PARAM, patient_from_param
from fes_graph.diagnostics import DiagnosticsReporter, fmt_ms
from fes_graph.main import run_node
from fes_graph.names import PLANT_NODE
from fes_graph.params import ConfigError, RT_PRIORITY, Param, dataclass_from_params, declare_params, one_line, params_from_dataclass
from fes_graph.trust import LOAD_BOUND_PARAMS, TRUST_PARAMS, InputTrust, plausibility
from fes_plant_node.imu import ImuModel, ImuParams
from fes_plant_node.integrator import DEFAULT_SCHEME, MAX_STEP_S, SCHEMES
from fes_plant_node.loop import MODES, PlantLoop
from fes_plant_node.numba_start import load_cpu_target_without_blas_probe

SENSORS: tuple[str, ...] = ("ideal", "imu")

PARAMETERS: tuple[Param, ...] = (
    Param("mode", "lockstep", "lockstep (the plant is the clock and waits for its inputs) or realtime "
          "(wall-clock ticks, missing inputs held and counted)", choices=MODES),
    Param("rate_hz", 100.0, "control tick rate [Hz]; the tick must be a whole number of ms", 1.0, 1000.0),
    Param("duration_s", 0.0, "simulated duration [s]; 0 = run until stopped", 0.0, 3600.0),
    PATIENT_PARAM,
    Param("dt_s", 0.0, "internal integration step [s]; 0 = the convergence study's for this tick "
          "(docs/INTEGRATOR.md; it must divide the tick and the 25 ms stimulation delay)", 0.0, MAX_STEP_S),
    Param("integrator", DEFAULT_SCHEME, "fixed-step scheme (docs/INTEGRATOR.md)", choices=tuple(SCHEMES)),
    Param("log_path", "", "per-tick log (NPZ) written when the run ends or the node stops; '' = none"),
    Param("republish_s", 0.5, "lockstep / start handshake: publish the waiting tick again after "
          "this many wall seconds without both answers", 0.01, 60.0),
    Param("min_joint_states_subscribers", 1, "start ticking once joint_states has this many "
          "subscribers (controller, recorder)", 0, 100),
    Param("min_shoulder_state_subscribers", 1, "start ticking once shoulder_state has this many "
          "subscribers (arm model, recorder)", 0, 100),
    Param("min_handle_wrench_publishers", 0, "start ticking once handle_wrench has this many matched "
          "publishers (the arm model; fes-launch --wait-for-publishers adds external ones)", 0, 100),
    Param("min_applied_publishers", 0, "start ticking once stimulation/applied has this many matched "
          "publishers (the driver; fes-launch --wait-for-publishers adds external ones)", 0, 100),
    Param("wait_for_recorder", False, "also wait for a recorder before tick 0: fes-launch's "
          "recording handshake (a subscriber on the hidden topic " + T.RECORDING_READY + "/<recording_token>) "
          "and, on every topic the plant publishes, the node recorder_node among the subscribers and every "
          "known subscriber matched (fes-launch --record sets it)"),
    Param("recording_token", "", "wait_for_recorder: this run's handshake token (a lower-case letter, then "
          "[a-z0-9_]; fes-launch draws one per run); required with wait_for_recorder"),
    Param("recorder_node", "fes_recorder", "wait_for_recorder: the recorder's node name"),
    Param("start_timeout_s", 30.0, "start anyway after this many wall seconds (with a warning); never with "
          "wait_for_recorder (a recorded run does not start unrecorded: fes-launch stops it)", 0.0, 3600.0),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s, steady clock]", 0.01, 60.0),
    RT_PRIORITY,
    Param("stick_figure_period_s", 0.04, "plant/stick_figure at a viewer rate: on tick 0 and the first tick of "
          "every period of plant time (fes_msgs_py.timebase.starts_period) [s]; 0 = every tick", 0.0, 60.0),
    Param("device_timeout_s", 1.0, "realtime: the emulated stimulator stops (zero stimulation) after this "
          "long without a valid stimulation/applied [s, monotonic clock] (RehaStim 2: about 1 s; at most 2 s)", 0.01, 2.0),
    Param("max_applied_age_s", 0.25, "refuse a stimulation/applied signed longer ago than this [s; plant time "
          "in lockstep, wall time in realtime] (at most 0.5 s)", 0.001, 0.5),
    Param("max_applied_future_s", 0.5, "refuse a stimulation/applied signed further ahead than this [s]",
          0.001, 0.5),
    Param("auth_key_file", "", "per-run key (fes_msgs_py.auth, 64 hex, mode 0600) that authorises "
          "stimulation messages; fes-launch makes one; required"),
    Param("sensors", "ideal", "ideal: the exact states on joint_states / shoulder_state; imu: the exact states on "
          "plant/true_joint_states / plant/true_shoulder_state and three IMUs on imu/* (for fes-imu-estimator)", choices=SENSORS),
    Param("min_imu_subscribers", 1, "sensors imu: start ticking once every imu/* topic has this many subscribers "
          "(the estimator, recorder)", 0, 100),
    *params_from_dataclass(ImuParams, "imu_"),
    *(p for p in TRUST_PARAMS if p.name != "clock_publisher"),      # the plant is the clock
    *LOAD_BOUND_PARAMS,
)

def _mono_ns() -> int:
    return time.monotonic_ns()


class PlantNode(Node):
    """Thin shell over PlantLoop (kwargs go to rclpy's Node, e.g. context)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(PLANT_NODE, **kwargs)
        self.publish_counts = PublishCounts()
        self.params = declare_params(self, PARAMETERS)
        p = self.params
        load_cpu_target_without_blas_probe()       # about 0.5 s less start-up (numba_start.py)
        try:
            self.loop = PlantLoop(p["mode"], p["rate_hz"], p["duration_s"], patient_from_param(p).params,
                                  dt_s=p["dt_s"] or None, scheme=p["integrator"], device_timeout_s=p["device_timeout_s"],
                                  log_dir=os.path.dirname(os.path.abspath(p["log_path"])) if p["log_path"] else None)
            key = auth.load_key(str(p["auth_key_file"]))
            self.loop.applied_verifier = auth.Verifier(key, auth.APPLIED,
                                                       float(p["max_applied_age_s"]), float(p["max_applied_future_s"]))
            self.loop.plausibility = plausibility(p)
            self._gate_topic = T.recording_ready_topic(p["recording_token"]) if p["wait_for_recorder"] else None
        except ValueError as exc:
            raise ConfigError(one_line(exc)) from None
        self._figure_dims = self.loop.plant.params.figure_dims(self.loop.out.joint_angle_rad)   # seated at t = 0
        self._figure_msg = convert.stick_figure_msg(stick_figure(self.loop.out.joint_angle_rad, self._figure_dims), 0)
        self._figure_period_ns = convert.seconds_to_ns(p["stick_figure_period_s"])
        self.imu = (ImuModel(dataclass_from_params(ImuParams, p, "imu_"), self.loop.out.chain_m,
                             self.loop.plant.params.segments.gravity_m_s2) if p["sensors"] == "imu" else None)
        self._plant_started = False
        self._plant_reported_end = False
        self._plant_wait_start_ns = _mono_ns()
        self._state_topics = ((T.JOINT_STATES, T.SHOULDER_STATE) if self.imu is None
                              else (T.TRUTH_JOINT_STATES, T.TRUTH_SHOULDER_STATE))
        self._imu_topics = () if self.imu is None else tuple(T.IMU_TOPICS.values())
        # what the graph consumes is signed (fes_msgs_py.signed); plant/true_* only go to the record
        self._signers = {topic: auth.Signer(key, topic) for topic in (T.JOINT_STATES, T.SHOULDER_STATE,
                                                                      *self._imu_topics)}
        self.trust = InputTrust(self, p, (T.HANDLE_WRENCH,), key, False, self._signing_clock_ns)
        self._pubs = {topic: self.publish_counts.counted(self, self.create_publisher(T.msg_type(topic), topic, qos_for(topic))) for topic in (
            T.CLOCK, *self._state_topics, T.GROUND_REACTION, T.SEAT_REACTION, T.MUSCLES,
            T.STICK_FIGURE, *self._imu_topics)}
        self._plant_subs = [     # raw: a flood is sorted out from the header (PlantLoop.sorted_out)
            self.create_subscription(convert.WrenchStamped, T.HANDLE_WRENCH, self._on_wrench,
                                     flood_qos(T.HANDLE_WRENCH, self.loop.mode == "lockstep"), raw=True),
            self.create_subscription(convert.JointState, T.STIM_APPLIED, self._on_applied,
                                     flood_qos(T.STIM_APPLIED), raw=True),
        ]
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._plant_poll = self.create_timer(0.02, self._on_poll, clock=steady)
        self._plant_tick_timer = None
        self.diagnostics = DiagnosticsReporter(self, "plant", self._status, p["diagnostics_period_s"],
                                               stamp_ns=self._signing_clock_ns)
        self.get_logger().info(f"ready: mode={p['mode']} rate_hz={p['rate_hz']:g} "
                               f"duration_s={p['duration_s']:g}")

    # ------------------------------------------------------------------------ publishing
    def _publish_state(self) -> None:
        o, t = self.loop.out, self.loop.stamp_ns
        pub = self._pubs
        if self.loop.mode == "lockstep":
            pub[T.CLOCK].publish(convert.clock_msg(t))
        if self.imu is not None:
            ip = self.imu.params
            for topic, sample in zip(self._imu_topics, self.imu.sample(o.theta_rad, o.theta_dot_rad_s,
                                                                       o.theta_ddot_rad_s2, t)):
                pub[topic].publish(self._signed(topic, convert.imu_msg(
                    sample, t, orientation_std_rad=ip.orientation_noise_std_rad, gyro_std_rad_s=ip.gyro_noise_std_rad_s,
                    accel_std_m_s2=ip.accel_noise_std_m_s2)))
        js, sh = self._state_topics
        pub[js].publish(self._signed(js, convert.joint_state_msg(o.joint_angle_rad, o.joint_rate_rad_s, t)))
        pub[sh].publish(self._signed(sh, convert.shoulder_state_msg(o.shoulder_state, t)))
        self.loop.published(_mono_ns())
        self._publish_observables(o, t)

    def _signed(self, topic: str, msg):
        """msg signed for topic if the graph consumes it (a republished tick gets a new seq), with
        the run's start (the stamp of tick 0) the nodes count their run time from."""
        signer = self._signers.get(topic)
        return msg if signer is None else signed.sign(signer, msg, self._signing_clock_ns(), self.loop.stamp_epoch_ns)

    def _publish_observables(self, o, t: int) -> None:
        """plant/* for the recorder and viewers: built only while one is matched (``wanted``)."""
        pub = self._pubs
        if pub[T.GROUND_REACTION].wanted():
            fx, fy = o.ground_reaction_n
            cop = o.cop_m if math.isfinite(o.cop_m) else None     # no floor contact: no COP
            pub[T.GROUND_REACTION].publish(convert.reaction_msg(fx, fy, t, cop_x_m=cop))
        if pub[T.SEAT_REACTION].wanted():
            pub[T.SEAT_REACTION].publish(convert.reaction_msg(*o.seat_force_n, t))
        if pub[T.MUSCLES].wanted():
            pub[T.MUSCLES].publish(convert.muscles_msg(o.activation, o.fitness, o.muscle_force_n, t,
                                                       names=MUSCLE_GROUPS))
        if pub[T.STICK_FIGURE].wanted() and starts_period(self.loop.k, self.loop.rate_hz, self._figure_period_ns):
            fig = stick_figure(o.joint_angle_rad, self._figure_dims)
            pub[T.STICK_FIGURE].publish(convert.stick_figure_update(self._figure_msg, fig, t))

    def _advance_and_publish(self, n: int = 1) -> None:
        """Advance n ticks, publishing the state of every tick reached.

        n > 1 only in realtime, when a timer callback came late and ticks are caught up: each
        caught-up tick's state is still published (stamped t_k), so subscribers and a bag see
        every tick; its inputs cannot have arrived in time (counted as deadline misses).
        """
        for _ in range(n):
            if self.loop.advance(_mono_ns()) is None:
                self._on_finished()
                return
            self._publish_state()

    def _on_realtime_tick(self) -> None:
        self._advance_and_publish(self.loop.realtime_due(_mono_ns()))

    # ------------------------------------------------------------------------- callbacks
    def _on_wrench(self, raw: bytes) -> None:
        head = convert.raw_header(raw)
        if head is not None and self.loop.sorted_out(head[0]):
            return
        got = self.trust.checked(T.HANDLE_WRENCH, convert.shoulder_load_from_msg,
                                 convert.from_raw(raw, convert.WrenchStamped))
        if isinstance(got, ValueError):  # a bad or unauthorised packet is counted, never fatal
            return self.loop.reject_input(T.HANDLE_WRENCH, one_line(got))
        self._after_input(self.loop.on_load(*got, _mono_ns()))

    def _on_applied(self, raw: bytes) -> None:
        head = convert.raw_header(raw)
        if head is not None and self.loop.sorted_out(*head):
            return
        msg = convert.from_raw(raw, convert.JointState)
        self._after_input(self.loop.on_applied(convert.stim_command_from_msg(msg, check=False), _mono_ns(),
                                               convert.auth_tag(msg), self._signing_clock_ns()))

    def _signing_clock_ns(self) -> int:
        """The graph's clock as the plant sees it: plant time (lockstep), wall time (realtime); the
        driver's signing clock and the stamp of the plant's /diagnostics."""
        return self.loop.t_ns if self.loop.mode == "lockstep" else time.time_ns()

    def _after_input(self, ready: bool) -> None:
        if ready and (self.loop.mode == "lockstep" or self.loop.k == 0):
            self._advance_and_publish()
            if self.loop.mode == "realtime" and self._plant_tick_timer is None and not self.loop.finished:
                self._plant_tick_timer = self.create_timer(self.loop.tick_s, self._on_realtime_tick,
                                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
                self.get_logger().info("start handshake answered: realtime ticks from now")

    def _on_poll(self) -> None:
        """Start once the graph is connected; republish a tick nobody answered (lockstep/handshake)."""
        now = _mono_ns()
        if not self._plant_started:
            timed_out = (not self.params["wait_for_recorder"]      # a recorded run never starts unrecorded
                         and (now - self._plant_wait_start_ns) / 1e9 > self.params["start_timeout_s"])
            if self._graph_connected() or timed_out:
                if not self._graph_connected():
                    self.get_logger().warning("start timeout: starting without every subscriber and input publisher")
                self._plant_started = True
                if self.loop.mode == "realtime":       # stamps are ROS time from here
                    self.loop.start_stamps(time.time_ns())
                self.get_logger().info("graph connected: ticking")
                self._publish_state()
            return
        waiting = self.loop.mode == "lockstep" or self.loop.k == 0
        if waiting and not self.loop.finished and self.loop.waiting_s(now) > self.params["republish_s"]:
            if self.loop.mode == "realtime":       # tick 0 restamped: the stamps stay on the wall clock
                self.loop.start_stamps(max(time.time_ns(), self.loop.stamp_epoch_ns + 1))
            self._publish_state()

    def _graph_connected(self) -> bool:
        """Every needed subscriber and input publisher is matched (:meth:`_graph_missing`)."""
        return not self._graph_missing()

    def _graph_missing(self) -> list[str]:
        """What tick 0 still waits for ("joint_states subscribers 1/2", "the recording"): DDS-matched
        counts of the plant's own writers and readers, not the graph cache (a node the graph lists
        may not be matched yet); empty once the graph is connected."""
        p = self.params
        js, sh = self._state_topics
        wrench, applied = self._plant_subs
        counts = [(f"{js} subscribers", self._pubs[js].get_subscription_count(), p["min_joint_states_subscribers"]),
                  (f"{sh} subscribers", self._pubs[sh].get_subscription_count(), p["min_shoulder_state_subscribers"]),
                  *((f"{i} subscribers", self._pubs[i].get_subscription_count(), p["min_imu_subscribers"])
                    for i in self._imu_topics),
                  ("handle_wrench publishers", wrench.get_publisher_count(), p["min_handle_wrench_publishers"]),
                  ("stimulation/applied publishers", applied.get_publisher_count(), p["min_applied_publishers"])]
        missing = [f"{what} {n}/{want}" for what, n, want in counts if n < want]
        if not missing and p["wait_for_recorder"] and not self._recorder_ready():
            missing.append("the recording")
        return missing

    def _recorder_ready(self) -> bool:
        """The recording is connected both ways (fes-launch's handshake subscription exists)
        and the recorder is among the matched subscribers of every topic the plant publishes."""
        if self.count_subscribers(self._gate_topic) < 1:
            return False
        for pub in self._pubs.values():
            known = self.get_subscriptions_info_by_topic(pub.topic_name)
            if not any(i.node_name == self.params["recorder_node"] for i in known):
                return False
            if pub.get_subscription_count() < len(known):
                return False
        return True

    # -------------------------------------------------------------------------- reporting
    def _status(self) -> tuple[int, str, dict]:
        s = self.loop.stats()
        state = "finished" if s["finished"] else ("running" if self._plant_started else "waiting for the graph")
        values = {k: ("-" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in s.items()}
        values["state"] = state
        values["graph_waiting_for"] = "-" if self._plant_started else ", ".join(self._graph_missing()) or "-"
        level = convert.DIAG_WARN if (s["deadline_misses"] or s["applied_rejected"] or s["inputs_rejected"]
                                      or s["device_timeouts"]) else convert.DIAG_OK
        head = state if values["graph_waiting_for"] == "-" else f"{state} ({values['graph_waiting_for']})"
        if s["ended_early"]:                 # diverged, or fell out of the model's range
            level, head = convert.DIAG_ERROR, f"{state} early ({s['ended_early']})"
        msg = (f"{head}: t = {s['t_s']:.3f} s, {s['ticks']} ticks, {s['deadline_misses']} deadline misses, "
               f"latency p50/p99/max {fmt_ms(s['latency_p50_ms'])}/{fmt_ms(s['latency_p99_ms'])}/"
               f"{fmt_ms(s['latency_max_ms'])} ms; rejected applied {s['applied_rejected']}, "
               f"other inputs {s['inputs_rejected']}; device timeouts {s['device_timeouts']}")
        return self.trust.with_status((level, msg, values))

    def _on_finished(self) -> None:
        if self._plant_tick_timer is not None:
            self.destroy_timer(self._plant_tick_timer)
            self._plant_tick_timer = None
        self._report_end()
        self.diagnostics.publish()

    def _report_end(self) -> None:
        if self._plant_reported_end:
            return
        self._plant_reported_end = True
        if self.params["log_path"]:
            self.loop.write_log(self.params["log_path"])
        self.get_logger().info(self._status()[1])

    def final_state(self) -> dict:
        """The exit record's final state: PlantLoop's statistics and the input trust's values."""
        return {**self.loop.stats(), **self.trust.status()[2]}

    def close(self) -> None:
        """At exit: the per-tick log and the statistics (if not written at the end of the run)."""
        self._report_end()


def main(argv: list[str] | None = None) -> int:
    return run_node("fes-plant-node", PlantNode, argv, params=PARAMETERS, about=__doc__ or "")


if __name__ == "__main__":
    sys.exit(main())
