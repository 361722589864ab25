"""`fes-study paper --out DIR`: the four strategies side by side and the paper's findings.

Writes DIR/study.json (metrics of every run, and `claims`: one entry per finding of Sec. IV-V
with `id`, `text`, `pass`, `measured`), DIR/study.md (a strategy x metric table and the claims)
and the figures of the paper's Figs. 3 (the arm's control plane), 7, 8 and 9.

Variations (all seeded, documented in `study.json["protocol"]`):
* robustness: the *inverse model's* segment masses, COM distances, inertias and every muscle
  group's F_max and l_opt are each multiplied by (1 + e u), u ~ U(-1, 1), for e = 10, 20, 30 %;
  the plant keeps the nominal values (the patient is what he is; the model is off);
* sensor noise (NoisySensor): noisy joint angles, rates differentiated from them, noisy handle
  loads (three levels), the plant and the arm unaffected;
* CHRELMS variations: the proportional reading of Fig. 6(a) (M_d = H M_hat, load sharing), the
  deficit reading without the low-pass on the fed-back activations (estimate_lowpass_s = 0),
  an integrating H(z) inside the default (wind-up), 100 % F_max.

The claims (fes_sim/claims.py) quote the paper and say how each is measured.
* another individual: `other_individual()` — both plant and inverse model use it.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import json
import math
from pathlib import Path
import sys
import time

import numpy as np

from arm_model_node.arm import ArmParams
from arm_model_node.reference import ReferenceParams
from fes_controller_node.strategies import make_strategy
from fes_controller_node.strategy import Measurement
from fes_msgs_py.shoulder import ShoulderLoad
from fes_plant_node.integrator import Integrator
from fes_plant_node.params import PlantParams
from fes_plant_node.patients import other_individual
from fes_sim.argtypes import positive_int
from fes_sim.claims import claims, count
from fes_sim.engine import failed, run_cases, table_csv
from fes_sim.metrics import RunArrays, compute_metrics, reflexion
from fes_sim.runner import RunConfig, run

ENGINE_HELP = """
Every subcommand runs its cases on Dask (fes_sim/engine.py): a local cluster, one worker process
per core (--workers N), or an existing scheduler's workers (--scheduler tcp://HOST:8786).  Each
finished run is appended to DIR/runs.jsonl at once (a failed run as a row with its error and
traceback) and reported on stderr.  `sweep` and `robustness` write DIR/table.csv, one line per
run sorted by id: the same seeds give the same bytes whatever the workers.  Exit status 1 if a
run failed (`paper`, `pose` and `buckle` need every run: they stop before their tables), 2 for bad input.
"""
ROBUSTNESS_LEVELS = (0.10, 0.20, 0.30)
ROBUSTNESS_RUNS = 10
#: Runs per level and strategy of `fes-study robustness` at most (the seeds of two levels,
#: 1000 x percent apart, must not meet).
MAX_ROBUSTNESS_RUNS = 10000
#: (angle sigma [deg], handle-load sigma [-]) of the sensor-noise levels (MODEL.md: goniometers
#: 0.5-2 deg, handle loads 5-15 %).
NOISE_LEVELS = ((0.5, 0.05), (1.0, 0.10), (2.0, 0.15))
#: Cut-off [Hz] of the low-pass after differentiating the noisy angles in the study's filtered
#: variation (NoisySensor; the claim uses the plain backward difference).
RATE_FILTER_HZ = 10.0
NOISE_RUNS = 3
DURATION_S = 5.0
RATE_HZ = 100.0


def perturbed(params: PlantParams, level: float, seed: int) -> PlantParams:
    """The inverse model's parameters off by up to +-level (uniform, seeded)."""
    rng = np.random.default_rng(seed)
    f = lambda n: tuple(1.0 + level * rng.uniform(-1.0, 1.0, n))  # noqa: E731
    s = params.segments
    seg = replace(s, mass_kg=tuple(np.multiply(s.mass_kg, f(3))), com_m=tuple(np.multiply(s.com_m, f(3))),
                  inertia_kgm2=tuple(np.multiply(s.inertia_kgm2, f(3))))
    fmax, lopt = f(9), f(9)
    muscles = tuple(replace(m, f_max_n=m.f_max_n * a, l_opt_m=m.l_opt_m * b)
                    for m, a, b in zip(params.muscles, fmax, lopt))
    return params.with_(segments=seg, muscles=muscles)


class NoisySensor:
    """Sensor noise as a real system sees it (MODEL.md "Findings already measured"), seeded.

    * joint angles: goniometer noise, Gaussian, sigma `angle_deg` [deg];
    * joint rates: differentiated from the noisy angles as a real controller does: backward
      difference at the control rate, optionally followed by a first-order low-pass at
      `rate_filter_hz` (None: none) - the plant's true rates are not used;
    * handle loads (CHRELMS's input): each component times (1 + e), e Gaussian with sigma
      `load_fraction` [-].
    """

    def __init__(self, angle_deg: float, load_fraction: float, seed: int, rate_hz: float = 100.0,
                 rate_filter_hz: float | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.angle, self.load = math.radians(angle_deg), float(load_fraction)
        self.dt = 1.0 / rate_hz
        self.alpha = 0.0 if rate_filter_hz is None else math.exp(-2.0 * math.pi * rate_filter_hz * self.dt)
        self.previous: np.ndarray | None = None
        self.rate = np.zeros(3)

    def __call__(self, m: Measurement) -> Measurement:
        a = np.asarray(m.joint_angle_rad) + self.rng.normal(0.0, self.angle, 3)
        raw = np.zeros(3) if self.previous is None else (a - self.previous) / self.dt
        self.previous = a
        self.rate = self.alpha * self.rate + (1.0 - self.alpha) * raw
        h = m.handle
        e = 1.0 + self.rng.normal(0.0, self.load, 3)
        handle = ShoulderLoad(h.force_x_n * e[0], h.force_y_n * e[1], h.moment_nm * e[2])
        return Measurement(m.t_s, tuple(a), tuple(self.rate), handle)


def case_plant(case: dict) -> PlantParams:
    """The patient of a case: the paper's (or `individual: other`), with `force_scale` and
    `seated_shank_deg` overrides."""
    plant = other_individual() if case.get("individual") == "other" else PlantParams()
    if "force_scale" in case:
        plant = plant.with_(force_scale=case["force_scale"])
    if "seated_shank_deg" in case:
        plant = plant.with_(seat=replace(plant.seat, seated_shank_deg=case["seated_shank_deg"]))
    return plant


def case_reference(case: dict) -> ReferenceParams:
    """ReferenceParams with a case's `reference` overrides (`lean_deg` given in degrees)."""
    changes = dict(case.get("reference", {}))
    if "lean_deg" in changes:
        changes["lean_angle_rad"] = math.radians(changes.pop("lean_deg"))
    return replace(ReferenceParams(), **changes)


def case_arm(case: dict) -> ArmParams:
    """ArmParams with a case's `arm` overrides (field names of ArmParams, their units)."""
    return replace(ArmParams(), **case.get("arm", {}))


def run_case(case: dict) -> dict:
    """One run described by a JSON-able dict; returns its metrics (+ the case).  Optional keys
    `scheme` with `step_s` [s] (the plant's integrator; default: the convergence study's) and
    `duration_s` [s] (default DURATION_S); `keep_angles` adds the joint angles per tick [deg]."""
    plant = case_plant(case)
    inverse = plant
    if "error_level" in case:
        inverse = perturbed(plant, case["error_level"], case["seed"])
    options = dict(case.get("options", {}), plant_params=inverse)   # given to strategies that need it
    sensor = (NoisySensor(*case["noise"], case["seed"], rate_hz=RATE_HZ, rate_filter_hz=case.get("rate_filter_hz"))
              if "noise" in case else None)
    integrator = Integrator(case["scheme"], case["step_s"]) if "scheme" in case else None
    trace = run(make_strategy(case["strategy"], **options), RunConfig(case.get("duration_s", DURATION_S), RATE_HZ),
                plant_params=plant, reference_params=case_reference(case), sensor=sensor, arm_params=case_arm(case),
                integrator=integrator)
    arrays = RunArrays.from_trace(trace, plant)
    metrics = compute_metrics(arrays, case["strategy"])
    result = {"case": case, "metrics": metrics, "extra": _extra(arrays, metrics)}
    if case.get("keep_trace"):
        result["arrays"] = _arrays_for_plots(trace, plant)
    if case.get("keep_angles"):                     # the convergence study's per-tick comparison
        result["joint_angle_deg"] = np.degrees(arrays.joint_angle_rad)
    return result


#: The paper's rising window for the PDMR leg load (Sec. IV-B: "during rising (t = 2.2 ... 3.0 s)").
PAPER_RISING_WINDOW_S = (2.2, 3.0)
#: A channel counts as saturated at or above this pulse width [µs] (the inverse ramp tops at 487).
SATURATED_US = 480.0


def _extra(r: RunArrays, m: dict) -> dict:
    """Study-only figures of a run (fes_sim.claims uses them):

    * legs_fraction_paper_window: mean ground reaction / half body weight in the paper's rising
      window PAPER_RISING_WINDOW_S;
    * peak_force_s: time of the peak vertical arm force [s];
    * arm_force_dip_n: the largest drop of F_y below its running maximum while rising (seat-off
      to upright) [N] - the paper's "temporary reduction of vertical arm forces";
    * saturated_fraction: share of tick x channel samples with the applied pulse width at or
      above SATURATED_US (wind-up);
    * hyperextension_deg: over the last second, the largest hyperextension of knee (phi_K < 0)
      or hip (phi_H > 0) [deg];
    * trunk_error_rms_deg: RMS of trunk inclination minus its reference [deg];
    * the early-rising figures of `early_rising` and the knee-deficit and ankle figures of
      `knee_deficit_figures` and `ankle_after_buckle`.
    """
    lo, hi = PAPER_RISING_WINDOW_S
    t = r.t_s
    sel = (t >= lo) & (t < hi)
    fy = r.shoulder_force_y_n
    dip = 0.0
    if m["seat_off_s"] is not None:
        end = m["upright_reached_s"] if m["upright_reached_s"] is not None else t[-1]
        w = fy[(t >= m["seat_off_s"]) & (t <= end)]
        dip = float(np.max(np.maximum.accumulate(w) - w)) if w.size else 0.0
    phi = np.degrees(r.joint_angle_rad[t > t[-1] - 1.0 + 1e-12])
    pw = r.applied_pulse_width_us
    return {"legs_fraction_paper_window": float(np.mean(r.ground_force_y_n[sel]) / r.half_body_weight_n),
            "peak_force_s": float(t[int(np.argmax(fy))]), "arm_force_dip_n": dip,
            "saturated_fraction": float(np.mean(pw >= SATURATED_US)) if pw is not None else 0.0,
            "hyperextension_deg": float(max(0.0, np.max(-phi[:, 1]), np.max(phi[:, 2]))),
            "trunk_error_rms_deg": float(np.degrees(np.sqrt(np.mean((r.trunk_rad - r.desired_trunk_rad) ** 2)))),
            **early_rising(r, m), **knee_deficit_figures(r, m), **ankle_after_buckle(r, m)}


def _rising_end(r: RunArrays, m: dict) -> float:
    return m["upright_reached_s"] if m["upright_reached_s"] is not None else float(r.t_s[-1])


def early_rising(r: RunArrays, m: dict) -> dict:
    """The first half of rising, seat-off to halfway to `upright_reached_s` (the run's end if
    never upright): early_window_s [s, s]; early_ankle_range_deg (peak to peak of phi_A) [deg];
    early_knee_extension_deg (phi_K at its start minus at its end) and early_hip_extension_deg
    (phi_H at its end minus at its start) [deg]; early_sync, the correlation of the knee's and
    the hip's extension rates (-dphi_K, dphi_H) [-]; legs_fraction_early and
    legs_grf_fraction_early, the mean vertical and |GRF| ground reaction / half body weight [-].
    All None without seat-off or with fewer than 3 ticks in the window."""
    keys = ("early_window_s", "early_ankle_range_deg", "early_knee_extension_deg", "early_hip_extension_deg",
            "early_sync", "legs_fraction_early", "legs_grf_fraction_early")
    if m["seat_off_s"] is None:
        return dict.fromkeys(keys)
    start = m["seat_off_s"]
    mid = start + 0.5 * (_rising_end(r, m) - start)
    w = (r.t_s >= start) & (r.t_s <= mid)
    if np.count_nonzero(w) < 3:
        return dict.fromkeys(keys)
    phi = np.degrees(r.joint_angle_rad[w])
    knee_rate, hip_rate = -np.diff(phi[:, 1]), np.diff(phi[:, 2])
    sync = (float(np.corrcoef(knee_rate, hip_rate)[0, 1])
            if np.std(knee_rate) > 0 and np.std(hip_rate) > 0 else None)
    grf = (None if r.ground_force_x_n is None
           else float(np.mean(np.hypot(r.ground_force_x_n[w], r.ground_force_y_n[w])) / r.half_body_weight_n))
    return dict(zip(keys, ([start, mid], float(np.ptp(phi[:, 0])), float(phi[0, 1] - phi[-1, 1]),
                           float(phi[-1, 2] - phi[0, 2]), sync,
                           float(np.mean(r.ground_force_y_n[w]) / r.half_body_weight_n), grf)))


#: After the knee deficit turns positive, the window [s] in which the knee's re-flexion is measured.
KNEE_FLEXION_WINDOW_S = 0.5


def knee_deficit_figures(r: RunArrays, m: dict) -> dict:
    """knee_deficit_positive_s: the first time from seat-off to the end of rising at which
    CHRELMS's knee moment deficit (+ flexion) is positive after having been <= 0 [s];
    knee_flexion_after_deficit_deg: the knee's largest re-flexion within KNEE_FLEXION_WINDOW_S
    after it [deg].  None without a deficit trace, seat-off or a sign change."""
    none = {"knee_deficit_positive_s": None, "knee_flexion_after_deficit_deg": None}
    if r.moment_deficit_nm is None or m["seat_off_s"] is None:
        return none
    t = r.t_s
    idx = np.flatnonzero((t >= m["seat_off_s"]) & (t <= _rising_end(r, m)))
    knee = r.moment_deficit_nm[idx, 1]
    up = np.flatnonzero((knee[1:] > 0) & (knee[:-1] <= 0))
    if not up.size:
        return none
    k = idx[up[0] + 1]
    w = (t >= t[k]) & (t <= t[k] + KNEE_FLEXION_WINDOW_S + 1e-9)
    return {"knee_deficit_positive_s": float(t[k]),
            "knee_flexion_after_deficit_deg": reflexion(np.degrees(r.joint_angle_rad[w, 1]))[0]}


#: After the peak of PDMR's rising re-flexion, how long [s] the ankle's way back is followed.
ANKLE_AFTER_BUCKLE_S = 0.3


def ankle_after_buckle(r: RunArrays, m: dict) -> dict:
    """ankle_dorsiflexion_after_buckle_deg: from the onset of the largest rising re-flexion (the
    knee's minimum before it) to ANKLE_AFTER_BUCKLE_S after its peak, phi_A at the onset minus
    its minimum [deg] (+: towards dorsiflexion); None without a rising re-flexion."""
    if m["seat_off_s"] is None or m["knee_buckle_rising_s"] is None:
        return {"ankle_dorsiflexion_after_buckle_deg": None}
    t, phi = r.t_s, np.degrees(r.joint_angle_rad)
    rising = np.flatnonzero((t >= m["seat_off_s"]) & (t <= m["knee_buckle_rising_s"]))
    onset = rising[int(np.argmin(phi[rising, 1]))]
    after = (t >= t[onset]) & (t <= m["knee_buckle_rising_s"] + ANKLE_AFTER_BUCKLE_S + 1e-9)
    return {"ankle_dorsiflexion_after_buckle_deg": float(phi[onset, 0] - np.min(phi[after, 0]))}


def _arrays_for_plots(trace, plant) -> dict:
    """Plain arrays of a run for the comparison figures (pickle-friendly)."""
    return {"t_s": trace.t_s, "joint_angle_deg": np.degrees(trace.series(lambda o: o.joint_angle_rad)),
            "ground_force_n": trace.series(lambda o: o.ground_reaction_n),
            "shoulder_force_n": trace.load_array[:, :2].copy(),
            "deficit_nm": trace.deficit_nm(),
            "points_m": trace.series(lambda o: (0.0, 0.0, *o.knee_m, *o.hip_m, *o.shoulder_m)),
            "half_body_weight_n": sum(plant.segments.mass_kg) * plant.segments.gravity_m_s2,
            "foot_m": (plant.foot.heel_m, plant.foot.toes_m)}


def robustness_cases(runs: int, width: int = 0) -> list[dict]:
    """`runs` runs per strategy (PDMR, CHRELMS) and error level, run k of level e seeded
    1000 * (e in %) + k (so k < MAX_ROBUSTNESS_RUNS); `width` zero-pads k in the ids."""
    if not 1 <= runs <= MAX_ROBUSTNESS_RUNS:
        raise ValueError(f"runs must be 1 ... {MAX_ROBUSTNESS_RUNS}, got {runs}")
    return [{"id": f"robust_{s}_{int(100 * e)}_{k:0{width}d}", "strategy": s, "error_level": e,
             "seed": 1000 * int(100 * e) + k}
            for s in ("pdmr", "chrelms") for e in ROBUSTNESS_LEVELS for k in range(runs)]


def cases() -> list[dict]:
    main = [{"id": s, "strategy": s, "keep_trace": True} for s in ("none", "open_loop", "chrelms", "pdmr")]
    extra = [
        {"id": "chrelms_proportional", "strategy": "chrelms", "options": {"structure": "proportional"},
         "keep_trace": True},
        {"id": "chrelms_unfiltered", "strategy": "chrelms", "options": {"estimate_lowpass_s": 0.0}},
        {"id": "pdmr_fmax100", "strategy": "pdmr", "force_scale": 1.0},
        {"id": "chrelms_fmax100", "strategy": "chrelms", "force_scale": 1.0},
        {"id": "chrelms_integrator", "strategy": "chrelms", "options": {"h": "integrator"}},
        {"id": "pdmr_hold", "strategy": "pdmr", "options": {"hold_when_standing": True}},
        {"id": "other_chrelms", "strategy": "chrelms", "individual": "other"},
        {"id": "other_pdmr", "strategy": "pdmr", "individual": "other"},
        {"id": "other_none", "strategy": "none", "individual": "other"},
    ]
    robust = robustness_cases(ROBUSTNESS_RUNS)
    noise = [{"id": f"noise_{s}_{i}_{k}", "strategy": s, "noise": list(lv), "seed": 77 + 10 * i + k}
             for s in ("pdmr", "chrelms") for i, lv in enumerate(NOISE_LEVELS) for k in range(NOISE_RUNS)]
    noise += [{"id": f"noise_filtered_{s}_{k}", "strategy": s, "noise": list(NOISE_LEVELS[-1]),
               "rate_filter_hz": RATE_FILTER_HZ, "seed": 97 + k} for s in ("pdmr", "chrelms") for k in range(NOISE_RUNS)]
    return main + extra + robust + noise


def _standing_ok(m: dict) -> bool:
    f = m["final_angles_deg"]
    return bool(m["stood_up"] and f["knee"] <= 10.0 and abs(f["hip"]) <= 15.0 and abs(f["ankle"]) <= 15.0)


def _noise_summary(ms: list[dict], **label) -> dict:
    return {**label, "runs": len(ms), "success_rate": sum(m["stood_up"] for m in ms) / len(ms),
            "arm_force_mean_standing_n": float(np.mean([m["arm_force_mean_standing_n"] for m in ms])),
            "final_knee_deg": float(np.mean([m["final_angles_deg"]["knee"] for m in ms])),
            "shoulder_tracking_rms_m": float(np.mean([m["shoulder_tracking_rms_m"] for m in ms])),
            "joint_accel_rms_deg_s2": float(np.mean([m["joint_accel_rms_deg_s2"] for m in ms]))}


def _robust_summary(ms: list[dict]) -> dict:
    return {"runs": len(ms), "success_rate": sum(m["stood_up"] for m in ms) / len(ms),
            "aligned_rate": sum(_standing_ok(m) for m in ms) / len(ms),
            "arm_force_mean_standing_n": float(np.mean([m["arm_force_mean_standing_n"] for m in ms])),
            "arm_impulse_ns": float(np.mean([m["arm_impulse_ns"] for m in ms]))}


def summarise_groups(results: list[dict]) -> dict:
    """Robustness per strategy and error level; noise per strategy and level (plain backward
    difference), plus `noise_filtered`: the top level with a RATE_FILTER_HZ low-pass on the rates."""
    rob, noise, filtered = {}, {}, {}
    for s in ("pdmr", "chrelms"):
        for e in ROBUSTNESS_LEVELS:
            ms = [x["metrics"] for x in results if x["case"].get("error_level") == e and x["case"]["strategy"] == s]
            rob[f"{s}_{int(100 * e)}pct"] = _robust_summary(ms)
        mine = [x for x in results if x["case"]["strategy"] == s and "noise" in x["case"]]
        noise[s] = [_noise_summary([x["metrics"] for x in mine if x["case"]["noise"] == list(lv)
                                    and "rate_filter_hz" not in x["case"]], angle_sigma_deg=lv[0], load_sigma=lv[1])
                    for lv in NOISE_LEVELS]
        filtered[s] = _noise_summary([x["metrics"] for x in mine if "rate_filter_hz" in x["case"]],
                                     angle_sigma_deg=NOISE_LEVELS[-1][0], load_sigma=NOISE_LEVELS[-1][1],
                                     rate_filter_hz=RATE_FILTER_HZ)
    return {"robustness": rob, "noise": noise, "noise_filtered": filtered}


TABLE_KEYS = (("stood_up", "stood up"), ("seat_off_s", "seat-off [s]"), ("time_to_stand_s", "standing from [s]"),
              ("final_knee", "knee [deg]"), ("final_hip", "hip [deg]"), ("final_ankle", "ankle [deg]"),
              ("arm_force_peak_n", "peak F_y [N]"), ("arm_force_mean_standing_n", "standing F_y [N]"),
              ("arm_impulse_ns", "arm impulse [N s]"), ("legs_body_weight_fraction_standing", "legs standing"),
              ("legs_body_weight_fraction_rising", "legs rising"),
              ("legs_grf_fraction_standing", "legs standing, abs(GRF)"), ("legs_grf_fraction_rising", "legs rising, abs(GRF)"),
              ("knee_buckle_rising_deg", "knee buckle rising [deg]"), ("knee_buckle_rising_s", "buckle at [s]"),
              ("standing_sway_deg", "standing sway [deg]"), ("upright_reached_s", "upright from [s]"),
              ("com_behind_heel_max_m", "COM behind heel [m]"), ("ankle_max", "ankle max [deg]"),
              ("hip_flexion_max_deg", "hip flexion max [deg]"),
              ("shoulder_tracking_rms_m", "tracking RMS [m]"), ("cop_violation_s", "COP outside [s]"),
              ("cop_outside_after_seat_off_s", "COP outside after seat-off [s]"),
              ("pw_step_max_standing_us", "largest PW step, last 1 s [us]"),
              ("cocontraction_standing", "co-contraction, last 1 s"),
              ("joint_accel_rms_deg_s2", "joint accel RMS [deg/s^2]"),
              ("realtime_factor", "real-time factor"))


def _cell(m: dict, key: str) -> str:
    v = (m["final_angles_deg"][key[6:]] if key.startswith("final_")
         else m["ankle_range_deg"]["max"] if key == "ankle_max" else m[key])
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def markdown(by_id: dict, claim_list: list[dict], groups: dict) -> str:
    cols = ["none", "open_loop", "chrelms", "pdmr", "chrelms_proportional", "chrelms_unfiltered", "pdmr_fmax100",
            "chrelms_integrator", "pdmr_hold", "other_chrelms", "other_pdmr"]
    lines = ["# Study: the paper's strategies side by side", "",
             "| metric | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for key, label in TABLE_KEYS:
        lines.append(f"| {label} | " + " | ".join(_cell(by_id[c], key) for c in cols) + " |")
    counts = count(claim_list)
    for kind, title in (("paper", "The paper's claims"), ("interpretation", "This project's interpretations")):
        passed, total = counts.get(kind, (0, 0))
        lines += ["", f"## {title}: {passed} of {total} reproduced", "",
                  "| claim | paper (section) | measured here | verdict | reason |", "|---|---|---|---|---|"]
        for c in claim_list:
            if c["kind"] == kind:
                cells = (f"`{c['id']}`", f"\"{c['paper']}\" ({c['section']})",
                         f"{c['criterion']}: `{json.dumps(_rounded(c['measured']))}`", "PASS" if c["pass"] else "FAIL",
                         c.get("reason", ""))
                lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
    return "\n".join(lines) + "\n"


def _rounded(v):
    """v with every float (numpy scalars too) to 3 significant digits (the table stays readable)."""
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_rounded(x) for x in v]
    if isinstance(v, (bool, np.bool_)) or v is None or isinstance(v, str):
        return bool(v) if isinstance(v, np.bool_) else v
    return float(f"{float(v):.3g}")


class RunsFailed(RuntimeError):
    """Runs a study cannot do without failed (their rows, with the error, are in runs.jsonl)."""

    def __init__(self, failed: list[dict], jsonl: Path) -> None:
        super().__init__(f"{len(failed)} run(s) failed (rows in {jsonl}): "
                         + "; ".join(f"{r['case']['id']}: {r['error']}" for r in failed[:3]))


def run_all(todo: list[dict], jsonl: Path, scheduler: str | None, workers: int | None) -> list[dict]:
    """Every case on the engine (fes_sim.engine); raises RunsFailed if any failed."""
    results = run_cases(run_case, todo, jsonl, scheduler, workers)
    bad = failed(results)
    if bad:
        raise RunsFailed(bad, jsonl)
    return results


def run_study(out: Path, workers: int | None, scheduler: str | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    results = run_all(cases(), out / "runs.jsonl", scheduler, workers)
    by_id = {r["case"]["id"]: r["metrics"] for r in results}
    groups = summarise_groups(results)
    claim_list = claims(by_id, groups, {r["case"]["id"]: r["extra"] for r in results})
    study = {"protocol": {"duration_s": DURATION_S, "rate_hz": 100.0, "robustness_levels": ROBUSTNESS_LEVELS,
                          "robustness_runs_per_level": ROBUSTNESS_RUNS, "noise_levels_deg_deg_s": NOISE_LEVELS,
                          "noise_runs_per_level": NOISE_RUNS, "doc": __doc__},
             "runs": [{"case": r["case"], "metrics": r["metrics"], "extra": r["extra"]} for r in results],
             "groups": groups, "claims": claim_list, "wall_s": time.perf_counter() - start}
    (out / "study.json").write_text(json.dumps(study, indent=2, default=float))
    (out / "study.md").write_text(markdown(by_id, claim_list, groups))
    traces = {r["case"]["id"]: r["arrays"] for r in results if "arrays" in r}
    _figures(out, traces)
    return study


def robustness_summary(results: list[dict]) -> list[dict]:
    """Per strategy and error level (the order of robustness_cases): runs, failed, the paper
    group's success and aligned rates and standing arm force, and mean / sd (ddof 1; None for
    one run) of the final knee angle and the peak and standing arm forces."""
    out = []
    for s in ("pdmr", "chrelms"):
        for e in ROBUSTNESS_LEVELS:
            mine = sorted((r for r in results if r["case"]["strategy"] == s and r["case"]["error_level"] == e),
                          key=lambda r: r["case"]["id"])
            ms = [r["metrics"] for r in mine if "metrics" in r]
            row = {"strategy": s, "error_pct": int(100 * e), "failed": len(mine) - len(ms)}
            if ms:
                row.update(_robust_summary(ms))
                for name, values in (("final_knee_deg", [m["final_angles_deg"]["knee"] for m in ms]),
                                     ("arm_force_peak_n", [m["arm_force_peak_n"] for m in ms]),
                                     ("arm_force_mean_standing_n", [m["arm_force_mean_standing_n"] for m in ms])):
                    row[name] = {"mean": float(np.mean(values)),
                                 "sd": float(np.std(values, ddof=1)) if len(values) > 1 else None}
            out.append(row)
    return out


def robustness_markdown(summary: list[dict], runs: int) -> str:
    def ms(v: dict | None) -> str:
        return "-" if v is None else f"{v['mean']:.1f}" + ("" if v["sd"] is None else f" ± {v['sd']:.1f}")
    lines = [f"# Robustness: the inverse model off by up to ±10, 20, 30 % ({runs} runs per level and strategy)", "",
             "| strategy | error | runs | failed | stood up | aligned | final knee [deg] | peak F_y [N] | "
             "standing F_y [N] |", "|---|---|---|---|---|---|---|---|---|"]
    for r in summary:
        rate = (lambda k: f"{100 * r[k]:.0f} %") if "runs" in r else (lambda k: "-")
        lines.append(f"| {r['strategy']} | {r['error_pct']} % | {r.get('runs', 0)} | {r['failed']} | "
                     f"{rate('success_rate')} | {rate('aligned_rate')} | {ms(r.get('final_knee_deg'))} | "
                     f"{ms(r.get('arm_force_peak_n'))} | {ms(r.get('arm_force_mean_standing_n'))} |")
    return "\n".join(lines) + "\n"


def run_robustness(out: Path, runs: int, scheduler: str | None, workers: int | None) -> dict:
    """`runs` runs per strategy (PDMR, CHRELMS) and inverse-model error level (10, 20, 30 %: the
    inverse model's segment masses, COM distances, inertias, F_max and l_opt each off by up to
    +-level, uniform, run k of level e seeded 1000 * (e in %) + k; the plant nominal).  Writes
    DIR/runs.jsonl (streamed), DIR/table.csv (sorted by id), DIR/robustness.json and
    DIR/robustness.md (per level and strategy: stood up, aligned, final knee angle, peak and
    standing arm force, mean and sd)."""
    todo = robustness_cases(runs, width=len(str(runs - 1)))
    out.mkdir(parents=True, exist_ok=True)
    results = run_cases(run_case, todo, out / "runs.jsonl", scheduler, workers)
    summary = robustness_summary(results)
    (out / "table.csv").write_text(table_csv(results))
    result = {"protocol": {"duration_s": DURATION_S, "rate_hz": RATE_HZ, "levels": ROBUSTNESS_LEVELS,
                           "runs_per_level_and_strategy": runs,
                           "seeds": "run k of level e: 1000 * (e in %) + k", "perturbation": perturbed.__doc__},
              "summary": summary, "failed": [{"id": r["case"]["id"], "error": r["error"]} for r in failed(results)]}
    (out / "robustness.json").write_text(json.dumps(result, indent=2))
    (out / "robustness.md").write_text(robustness_markdown(summary, runs))
    return result


def _figures(out: Path, traces: dict) -> None:
    from arm_model_node.plots import plot_control_plane
    from fes_sim.study_plots import plot_paper_figures
    plot_control_plane(out / "fig3_control_plane.png")
    plot_paper_figures(traces, out)


def _engine_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, type=Path, help="output folder (created)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="worker processes of the local Dask cluster (default: one per core)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None,
                   help="run on this existing Dask scheduler's workers instead of a local cluster")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="fes-study", description=__doc__ + ENGINE_HELP,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="which", required=True)
    _engine_options(sub.add_parser("paper", help="the comparison of the paper's Sec. IV and its claims"))
    _engine_options(sub.add_parser("pose", help="the sweep that chooses the seated pose and the reference "
                                                "(docs/POSE.md)"))
    _engine_options(sub.add_parser("buckle", help="PDMR's knee buckle and its delay against CHRELMS over the "
                                                  "assumed arm and reference parameters (docs/STRATEGIES.md)"))
    from fes_sim import sweep
    s = sub.add_parser("sweep", help="patients x strategies x parameters x seeds from a YAML spec",
                       description=sweep.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("spec", type=Path, help="the sweep's YAML spec (docs/examples/sweep.yaml)")
    _engine_options(s)
    r = sub.add_parser("robustness", help="N runs per inverse-model error level (10, 20, 30 %%) and strategy "
                                          "(PDMR, CHRELMS)", description=run_robustness.__doc__)
    r.add_argument("--runs", type=positive_int, required=True,
                   help=f"runs per level and strategy (at most {MAX_ROBUSTNESS_RUNS})")
    _engine_options(r)
    args = ap.parse_args(argv)
    if args.scheduler is not None and args.workers is not None:
        ap.error("--workers sizes the local cluster; an existing --scheduler brings its own workers")
    if args.scheduler is not None and "://" not in args.scheduler:
        ap.error(f"--scheduler: expected an address like tcp://HOST:8786, got {args.scheduler!r}")
    engine = (args.scheduler, args.workers)
    try:
        if args.which == "sweep":
            try:
                spec_cases = sweep.sweep_cases(sweep.load_spec(args.spec))
            except sweep.SpecError as exc:
                ap.error(f"{args.spec}: {exc}")
            return _report_runs(sweep.run_spec(spec_cases, args.out, *engine), args.out)
        if args.which == "robustness":
            if args.runs > MAX_ROBUSTNESS_RUNS:
                ap.error(f"--runs must be <= {MAX_ROBUSTNESS_RUNS}, got {args.runs}")
            rob = run_robustness(args.out, args.runs, *engine)
            print(f"summary in {args.out / 'robustness.md'}")
            return 1 if rob["failed"] else 0
        if args.which == "buckle":
            from fes_sim.buckle_scan import run_scan
            scan = run_scan(args.out, args.workers, args.scheduler)
            print(f"ranges: {json.dumps(scan['ranges'])}; table in {args.out / 'buckle_scan.md'}")
            return 0
        if args.which == "pose":
            from fes_sim.pose_sweep import run_sweep
            result = run_sweep(args.out, args.workers, args.scheduler)
            print(f"chosen: {json.dumps(result['chosen'])}; table in {args.out / 'pose_sweep.md'}")
            return 0
        study = run_study(args.out, args.workers, args.scheduler)
    except RunsFailed as exc:
        print(f"fes-study: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        if args.scheduler is None:
            raise
        print(f"fes-study: --scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 1
    counts = count(study["claims"])
    print("; ".join(f"{kind}: {p}/{n} claims reproduced" for kind, (p, n) in counts.items())
          + f"; see {args.out / 'study.md'}")
    for c in study["claims"]:
        print(f"  {'PASS' if c['pass'] else 'FAIL'} {c['id']} ({c['kind']}, Sec. {c['section']})"
              + (f": {c['reason']}" if not c["pass"] else ""))
    return 0


def _report_runs(results: list[dict], out: Path) -> int:
    """One line: runs, failed, where the table is; exit status 1 if any run failed."""
    bad = failed(results)
    print(f"{len(results)} runs, {len(bad)} failed; table in {out / 'table.csv'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
