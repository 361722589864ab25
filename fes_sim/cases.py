"""One study run from a JSON-able case, and every case on the engine: the floor under
`fes-study paper`, `robustness`, `sweep`, `pose` and `buckle` (fes_sim.study and the sweep modules
import it; it imports none of them).

A case is a dict: `id`, `strategy`, and optionally `options` (the strategy's), `individual`
("other"), `force_scale`, `seated_shank_deg`, `reference` (ReferenceParams fields, `lean_deg` in
degrees), `arm` (ArmParams fields), `error_level` + `seed` (inverse-model errors, `perturbed`),
`noise` [angle deg, load fraction] + `seed` (+ `rate_filter_hz`: NoisySensor), `keep_trace`.
"""
from __future__ import annotations

from dataclasses import replace
import math
from pathlib import Path

import numpy as np

from arm_model_node.arm import ArmParams
from arm_model_node.reference import ReferenceParams
from fes_controller_node.strategies import make_strategy
from fes_plant_node.integrator import Integrator
from fes_plant_node.params import PlantParams
from fes_plant_node.patients import other_individual
from fes_sim.engine import failed, run_cases
from fes_sim.metrics import RunArrays, compute_metrics, reflexion
from fes_sim.runner import RunConfig, run
from fes_sim.sensor_noise import NoisySensor

#: Every study run: its simulated duration [s] and control rate [Hz].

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
