"""Metrics of a standing-up run, computed from a Trace (or a bag through the same arrays).

Definitions (t: tick times [s]; "last X s": ticks with t > t_end - X):

* `stood_up`: the hip left the seat and, over the last 0.5 s, the mean hip height is at least
  STAND_HIP_FRACTION of its upright height (shank + thigh) and the seat carries nothing.
* `seat_off_s`: first time the seat carries no force (None if never).
* `time_to_stand_s`: first time after which the hip stays above STAND_HIP_FRACTION of its
  upright height to the end of the run (None if never).
* `final_angles_deg`: mean joint angles over the last 0.5 s [deg] (ankle + plantarflexion,
  knee + flexion, hip + extension; 0 = upright).
* `arm_force_peak_n`: peak vertical shoulder force F_y [N]; `arm_force_mean_standing_n`: mean
  F_y over the last 1 s [N]; `arm_impulse_ns`: integral of |F_y| over the run [N s].
* `legs_body_weight_fraction_standing`: mean vertical ground reaction over the last 1 s divided
  by the half body weight; `..._rising`: the same mean between seat-off and time_to_stand
  (None without both).
* `knee_buckle_deg`: the largest re-flexion of the knee after it first came within 10 deg of
  full extension: max over t > t* of phi_K(t) - min_{t* <= s <= t} phi_K(s) [deg] (0 if the
  knee never got within 10 deg).  Over the whole run, so it mixes standing sway in; see the
  rising-window figures below (MODEL.md "Findings already measured").
* `upright_reached_s`: first time after seat-off at which the hip is above STAND_HIP_FRACTION of
  its upright height and the shoulder within STAND_SHOULDER_TOL_M of its upright position
  (above the ankle at shank + thigh + l_sh); None if never (or without segment lengths).
* `knee_buckle_rising_deg`, `knee_buckle_rising_s`: the largest re-flexion of the knee while
  rising, from seat-off until `upright_reached_s` (the end of the run if never upright):
  max_t phi_K(t) - min_{seat-off <= s <= t} phi_K(s) [deg], and the time of that maximum [s]
  (0 and None without seat-off or re-flexion).
* `standing_sway_deg`: the largest peak-to-peak range of a joint angle from `upright_reached_s`
  to the end [deg] (None if never upright).
* `com_behind_heel_max_m`: how far the body's centre of mass gets behind the heel after
  seat-off, max(0, max_t (-heel - x_COM(t))) [m] (0 if never; None without seat-off or
  without the COM).
* `ankle_range_deg`: {min, max} of phi_A over the run [deg] (+ plantarflexion).
* `hip_flexion_max_deg`: largest hip flexion, max_t -phi_H(t) [deg] (MODEL.md: <= 125 deg).
* `shoulder_tracking_rms_m`: RMS of the distance between shoulder and its reference [m].
* `cop_violation_s`: time during which the COP lies outside the foot, (A14) [s];
  `cop_outside_after_seat_off_s`: the same from seat-off on (None without seat-off): a foot
  could not hold a stance whose COP lies outside it.
* `legs_grf_fraction_standing` / `..._rising`: as `legs_body_weight_fraction_*` with the
  magnitude of the ground-reaction vector |(F_x, F_y)| (Fig. 8's measure) instead of its
  vertical component (None without F_x).
* `pw_step_max_standing_us`: over the last 1 s, the largest change of a channel's commanded
  pulse width (the controller's answer; where a source has no commands, e.g. the plant's tick
  log, the applied ones: the same unless the safety gate limits them) from one tick to the next
  [µs] (None without either): smooth standing stimulation.
* `cocontraction_standing`: co-contraction index over the last 1 s: the mean over ticks of
  sum over the antagonist pairs (triceps surae, tibialis) at the ankle and (quadriceps,
  hamstrings) at the knee of min(pw_a, pw_b) / PULSE_WIDTH_CEILING_US [-] (the same pulse
  widths; 0: no antagonists stimulated together; None without them).
* `stimulation_dose_ms`: the stimulation delivered, sum over channels and ticks of the applied
  pulse width x frequency x tick [us x 1/s x s = us], in ms: the pulses' total duration, a
  fatigue proxy (None without the applied stimulation).
* `gate_rejected_commands`: commands the stimulator's safety gate rejected (None where the
  source does not count them, e.g. a bag).
* `joint_accel_rms_deg_s2`: RMS over ticks and joints of the joint angular acceleration
  (second difference of the tick angles) [deg/s^2]: how smooth the movement is.
* `realtime_factor`: simulated seconds per wall second of the run.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from fes_msgs_py.channels import CHANNELS
from fes_msgs_py.figure import sagittal_points_m
from fes_stimulator.limits import PULSE_WIDTH_CEILING_US

#: Standing: hip above this fraction of its upright height (MODEL.md "Strategies": 93 %).
STAND_HIP_FRACTION = 0.93
KNEE_NEAR_EXTENSION_DEG = 10.0
#: Standing (for the rising window): the shoulder within this distance [m] of its upright
#: position (MODEL.md "Findings": "the shoulder within a few cm of upright").
STAND_SHOULDER_TOL_M = 0.05
#: Antagonist channel pairs of the co-contraction index (ankle, knee).
ANTAGONISTS = ((CHANNELS.index("triceps_surae"), CHANNELS.index("tibialis")),
               (CHANNELS.index("quadriceps"), CHANNELS.index("hamstrings")))


@dataclass(frozen=True)
class RunArrays:
    """The per-tick arrays the metrics and the figures need (from a Trace or from a bag).

    Row k is tick t_k.  The first block is what `compute_metrics` needs; the rest (all
    optional, None when the source does not have them) feed `fes_sim.plots`, and `chain_m`,
    `foot_m`, `com_x_m` also the geometric metrics (None without them).  Signs and units
    follow fes_msgs_py/joints.py: joint arrays (ankle, knee, hip), channel arrays
    `CHANNELS`, points (x, y) [m] from the ankle, forces on the body [N].
    """

    t_s: np.ndarray
    joint_angle_rad: np.ndarray        # (n, 3)
    hip_y_m: np.ndarray
    upright_hip_y_m: float
    seat_force_y_n: np.ndarray
    ground_force_y_n: np.ndarray
    shoulder_force_y_n: np.ndarray
    shoulder_xy_m: np.ndarray          # (n, 2)
    desired_xy_m: np.ndarray           # (n, 2)
    cop_ok: np.ndarray                 # bool (n,)
    half_body_weight_n: float
    wall_s: float
    # -- for the figures (optional) ------------------------------------------------------------
    #: l_shank, l_thigh, l_hip->shoulder [m] (the plant's chain; stick figures)
    chain_m: tuple[float, float, float] | None = None
    trunk_rad: np.ndarray | None = None            # theta3 [rad], + leaning forward (n,)
    desired_trunk_rad: np.ndarray | None = None    # reference theta3 [rad] (n,)
    shoulder_force_x_n: np.ndarray | None = None   # F_x [N], > 0 pushes forward (n,)
    shoulder_moment_nm: np.ndarray | None = None   # M [N m], > 0 turns the HAT forward (n,)
    seat_force_x_n: np.ndarray | None = None       # seat force on the hip, x [N] (n,)
    ground_force_x_n: np.ndarray | None = None     # ground reaction on the foot, x [N] (n,)
    cop_x_m: np.ndarray | None = None              # COP x from the ankle [m], nan if undefined
    foot_m: tuple[float, float] | None = None      # (heel behind, toes in front of the ankle) [m]
    applied_pulse_width_us: np.ndarray | None = None    # stimulation/applied (n, 5) [us]
    applied_frequency_hz: np.ndarray | None = None      # stimulation/applied (n, 5) [Hz]
    commanded_pulse_width_us: np.ndarray | None = None  # stimulation/command (n, 5) [us]
    #: chrelms' moment deficit per joint (n, 3) [N m] (Stimulation.debug "moment_deficit_nm")
    moment_deficit_nm: np.ndarray | None = None
    #: pdmr's required active moment per joint (n, 3) [N m] (debug "required_moment_nm")
    required_moment_nm: np.ndarray | None = None
    #: arm limits |F_x|, |F_y| [N], |M| [N m] (ArmParams, Sec. II-C) for the figures
    arm_limits: tuple[float, float, float] | None = None
    #: body centre of mass x from the ankle [m] (n,) (fes_plant_node.com.body_com_m)
    com_x_m: np.ndarray | None = None
    #: commands the safety gate rejected during the run (Trace.gate_rejected)
    gate_rejected: int | None = None

    @classmethod
    def from_trace(cls, trace, plant_params=None, arm_params=None) -> "RunArrays":
        from arm_model_node.arm import ArmParams
        from fes_plant_node.params import PlantParams
        from fes_plant_node.com import body_com_m
        p = plant_params or PlantParams()
        a = arm_params or ArmParams()
        outs = list(trace.outputs)          # made once (each pass over trace.outputs makes them anew)
        return cls(
            t_s=trace.t_s,
            joint_angle_rad=np.array([o.joint_angle_rad for o in outs]),
            hip_y_m=np.array([o.hip_m[1] for o in outs]),
            upright_hip_y_m=p.segments.length_m[0] + p.segments.length_m[1],
            seat_force_y_n=np.array([o.seat_force_n[1] for o in outs]),
            ground_force_y_n=np.array([o.ground_reaction_n[1] for o in outs]),
            shoulder_force_y_n=trace.load_array[:, 1].copy(),
            shoulder_xy_m=np.array([o.shoulder_m for o in outs]),
            desired_xy_m=trace.desired[:, :2].copy(),
            cop_ok=np.array([o.cop_ok for o in outs]),
            half_body_weight_n=sum(p.segments.mass_kg) * p.segments.gravity_m_s2,
            wall_s=trace.wall_s,
            chain_m=tuple(float(v) for v in outs[0].chain_m) if outs else None,
            trunk_rad=np.array([o.theta_rad[2] for o in outs]),
            desired_trunk_rad=trace.desired[:, 2].copy(),
            shoulder_force_x_n=trace.load_array[:, 0].copy(),
            shoulder_moment_nm=trace.load_array[:, 2].copy(),
            seat_force_x_n=np.array([o.seat_force_n[0] for o in outs]),
            ground_force_x_n=np.array([o.ground_reaction_n[0] for o in outs]),
            cop_x_m=np.array([o.cop_m for o in outs]),
            foot_m=(p.foot.heel_m, p.foot.toes_m),
            applied_pulse_width_us=np.array(trace.applied_pw_us, dtype=float).reshape(len(outs), -1),
            applied_frequency_hz=np.array(trace.applied_f_hz, dtype=float).reshape(len(outs), -1),
            commanded_pulse_width_us=np.array(trace.commanded_pw_us, dtype=float).reshape(len(outs), -1),
            moment_deficit_nm=trace.debug_series("moment_deficit_nm"),
            required_moment_nm=trace.debug_series("required_moment_nm"),
            arm_limits=(a.force_x_limit_n, a.force_y_limit_n, a.moment_limit_nm),
            com_x_m=body_com_m(np.array([o.theta_rad for o in outs]).reshape(-1, 3), p.segments)[:, 0],
            gate_rejected=trace.gate_rejected)

    def body_points_m(self) -> np.ndarray:
        """(n, 4, 2) points ankle, knee, hip, shoulder [m] from the joint angles and chain_m."""
        if self.chain_m is None:
            raise ValueError("RunArrays.chain_m is None: no segment lengths for body points")
        return sagittal_points_m(self.joint_angle_rad, self.chain_m)


def _first(mask: np.ndarray, t: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if idx.size else None


def _stays_from(mask: np.ndarray, t: np.ndarray) -> float | None:
    """First time from which mask holds to the end."""
    if not mask.size or not mask[-1]:
        return None
    bad = np.flatnonzero(~mask)
    return float(t[bad[-1] + 1]) if bad.size else float(t[0])


def reflexion(knee_deg: np.ndarray) -> tuple[float, int | None]:
    """(largest re-flexion max_t phi(t) - min_{s <= t} phi(s) [deg], its index; None if 0)."""
    if not knee_deg.size:
        return 0.0, None
    rise = knee_deg - np.minimum.accumulate(knee_deg)
    k = int(np.argmax(rise))
    return float(rise[k]), (k if rise[k] > 0 else None)


def knee_buckle_deg(knee_deg: np.ndarray) -> float:
    near = np.flatnonzero(knee_deg <= KNEE_NEAR_EXTENSION_DEG)
    if not near.size:
        return 0.0
    return reflexion(knee_deg[near[0]:])[0]


def upright_reached_s(r: RunArrays, seat_off: float | None) -> float | None:
    """First time after seat-off with the hip high and the shoulder near upright (see above)."""
    if seat_off is None or r.chain_m is None:
        return None
    upright = np.array([0.0, sum(r.chain_m)])
    near = np.linalg.norm(r.shoulder_xy_m - upright, axis=1) <= STAND_SHOULDER_TOL_M
    high = r.hip_y_m >= STAND_HIP_FRACTION * r.upright_hip_y_m
    return _first(near & high & (r.t_s >= seat_off), r.t_s)


def rising_figures(r: RunArrays, seat_off: float | None) -> dict:
    """The rising-window and standing metrics of the module docstring."""
    t, phi = r.t_s, np.degrees(r.joint_angle_rad)
    upright = upright_reached_s(r, seat_off)
    buckle, when = 0.0, None
    if seat_off is not None:
        window = np.flatnonzero((t >= seat_off) & (t <= (upright if upright is not None else t[-1])))
        buckle, k = reflexion(phi[window, 1])
        when = float(t[window[k]]) if k is not None else None
    sway = None
    if upright is not None:
        after = phi[t >= upright]
        sway = float(np.max(np.ptp(after, axis=0)))
    behind = None
    if seat_off is not None and r.com_x_m is not None and r.foot_m is not None:
        com = r.com_x_m[t >= seat_off]
        behind = float(max(0.0, np.max(-r.foot_m[0] - com)))
    return {"upright_reached_s": upright, "knee_buckle_rising_deg": buckle, "knee_buckle_rising_s": when,
            "standing_sway_deg": sway, "com_behind_heel_max_m": behind,
            "ankle_range_deg": {"min": float(np.min(phi[:, 0])), "max": float(np.max(phi[:, 0]))},
            "hip_flexion_max_deg": float(np.max(-phi[:, 2]))}


def stimulation_dose_ms(r: RunArrays) -> float | None:
    """sum_k sum_c pw_kc [us] f_kc [1/s] dt [s] / 1000 [ms] of the applied stimulation."""
    if r.applied_pulse_width_us is None or r.applied_frequency_hz is None or r.t_s.size < 2:
        return None
    dt = float(r.t_s[1] - r.t_s[0])
    return float(np.sum(r.applied_pulse_width_us * r.applied_frequency_hz) * dt / 1000.0)


def stimulation_figures(r: RunArrays, last1: np.ndarray) -> dict:
    """`pw_step_max_standing_us`, `cocontraction_standing`, `stimulation_dose_ms` and
    `gate_rejected_commands` of the module docstring."""
    pw = r.commanded_pulse_width_us if r.commanded_pulse_width_us is not None else r.applied_pulse_width_us
    counted = {"stimulation_dose_ms": stimulation_dose_ms(r), "gate_rejected_commands": r.gate_rejected}
    if pw is None or pw.shape[0] != r.t_s.size:
        return {"pw_step_max_standing_us": None, "cocontraction_standing": None, **counted}
    window = pw[last1]
    step = float(np.max(np.abs(np.diff(window, axis=0)))) if window.shape[0] > 1 else 0.0
    cci = sum(np.minimum(window[:, a], window[:, b]) for a, b in ANTAGONISTS) / PULSE_WIDTH_CEILING_US
    return {"pw_step_max_standing_us": step, "cocontraction_standing": float(np.mean(cci)), **counted}


def ground_figures(r: RunArrays, seat_off: float | None, rising: np.ndarray | None, last1: np.ndarray) -> dict:
    """COP outside the foot after seat-off and the |GRF| leg loads of the module docstring."""
    dt = float(r.t_s[1] - r.t_s[0]) if r.t_s.size > 1 else 0.0
    outside = None if seat_off is None else float(np.sum(~r.cop_ok[r.t_s >= seat_off]) * dt)
    if r.ground_force_x_n is None:
        return {"cop_outside_after_seat_off_s": outside, "legs_grf_fraction_standing": None,
                "legs_grf_fraction_rising": None}
    grf = np.hypot(r.ground_force_x_n, r.ground_force_y_n) / r.half_body_weight_n
    return {"cop_outside_after_seat_off_s": outside, "legs_grf_fraction_standing": float(np.mean(grf[last1])),
            "legs_grf_fraction_rising": None if rising is None else float(np.mean(grf[rising]))}


def compute_metrics(r: RunArrays, strategy: str) -> dict:
    t = r.t_s
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    duration = float(t[-1] + dt)
    last05 = t > t[-1] - 0.5 + 1e-12
    last1 = t > t[-1] - 1.0 + 1e-12
    off = r.seat_force_y_n <= 0.0
    high = r.hip_y_m >= STAND_HIP_FRACTION * r.upright_hip_y_m
    seat_off = _first(off, t)
    to_stand = _stays_from(high, t)
    stood = bool(seat_off is not None and np.mean(r.hip_y_m[last05]) >= STAND_HIP_FRACTION * r.upright_hip_y_m
                 and np.all(off[last05]))
    rising, sel = None, None
    if seat_off is not None and to_stand is not None and to_stand > seat_off:
        sel = (t >= seat_off) & (t < to_stand)
        rising = float(np.mean(r.ground_force_y_n[sel]) / r.half_body_weight_n)
    final = np.degrees(np.mean(r.joint_angle_rad[last05], axis=0))
    err = np.linalg.norm(r.shoulder_xy_m - r.desired_xy_m, axis=1)
    return {
        "strategy": strategy,
        "duration_s": duration,
        "stood_up": stood,
        "seat_off_s": seat_off,
        "time_to_stand_s": to_stand,
        "final_angles_deg": {"ankle": float(final[0]), "knee": float(final[1]), "hip": float(final[2])},
        "arm_force_peak_n": float(np.max(r.shoulder_force_y_n)),
        "arm_force_mean_standing_n": float(np.mean(r.shoulder_force_y_n[last1])),
        "arm_impulse_ns": float(np.sum(np.abs(r.shoulder_force_y_n)) * dt),
        "legs_body_weight_fraction_standing": float(np.mean(r.ground_force_y_n[last1]) / r.half_body_weight_n),
        "legs_body_weight_fraction_rising": rising,
        "knee_buckle_deg": knee_buckle_deg(np.degrees(r.joint_angle_rad[:, 1])),
        "shoulder_tracking_rms_m": float(math.sqrt(np.mean(err ** 2))),
        "cop_violation_s": float(np.sum(~r.cop_ok) * dt),
        "joint_accel_rms_deg_s2": float(np.sqrt(np.mean((np.diff(np.degrees(r.joint_angle_rad), 2, axis=0)
                                                        / dt ** 2) ** 2))) if t.size > 2 else 0.0,
        **rising_figures(r, seat_off),
        **ground_figures(r, seat_off, sel, last1),
        **stimulation_figures(r, last1),
        "realtime_factor": duration / r.wall_s if r.wall_s > 0 else None,
    }


def summary_text(m: dict) -> str:
    f = m["final_angles_deg"]
    fmt = lambda v, unit="": "-" if v is None else f"{v:.2f}{unit}"  # noqa: E731
    return "\n".join([
        f"strategy {m['strategy']}: {'stood up' if m['stood_up'] else 'did NOT stand up'} "
        f"(seat-off {fmt(m['seat_off_s'], ' s')}, standing from {fmt(m['time_to_stand_s'], ' s')})",
        f"  final angles: ankle {f['ankle']:.1f} deg, knee {f['knee']:.1f} deg, hip {f['hip']:.1f} deg",
        f"  arm force F_y: peak {m['arm_force_peak_n']:.0f} N, standing mean {m['arm_force_mean_standing_n']:.0f} N,"
        f" impulse {m['arm_impulse_ns']:.0f} N s",
        f"  legs carry {100 * m['legs_body_weight_fraction_standing']:.0f} % of half body weight standing"
        + ("" if m["legs_body_weight_fraction_rising"] is None
           else f", {100 * m['legs_body_weight_fraction_rising']:.0f} % rising"),
        f"  knee buckle while rising {m['knee_buckle_rising_deg']:.1f} deg"
        f" (at {fmt(m['knee_buckle_rising_s'], ' s')}), standing sway {fmt(m['standing_sway_deg'], ' deg')},"
        f" upright from {fmt(m['upright_reached_s'], ' s')}",
        f"  COM behind the heel after seat-off {fmt(m['com_behind_heel_max_m'], ' m')}, ankle"
        f" {m['ankle_range_deg']['min']:.1f} .. {m['ankle_range_deg']['max']:.1f} deg,"
        f" hip flexion max {m['hip_flexion_max_deg']:.1f} deg",
        f"  shoulder tracking RMS {100 * m['shoulder_tracking_rms_m']:.1f} cm,"
        f" COP outside the foot {m['cop_violation_s']:.2f} s",
        f"  real-time factor {fmt(m['realtime_factor'])}",
    ])
