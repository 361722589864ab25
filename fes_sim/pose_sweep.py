"""`fes-study pose --out DIR`: the sweep that chooses the seated pose, the reference (its lean and
the rise's duration) and the arm model's assumed velocity normalisers.

MODEL.md [assumed, revised] leaves these to choose within documented ranges: the seated shank
inclination (feet placed back, 10-20 deg), the trunk lean (30-40 deg, hip flexion <= 125 deg),
and the arm model's input normalisers (MODEL.md "Assumed arm-model parameters move the
physiology": the x-velocity normaliser 0.10-0.30 m/s, the trunk-velocity normaliser
0.5-1.0 rad/s; the 82 N / 330 N / 78 N m limits are the paper's and stay) and the rise's
duration from 1.2 s (MODEL.md: "timed so that the body COM is over the base of support before
seat-off", the exact values by a documented sweep; 1.4 s was the earlier sweep's choice, made
with the x-velocity normaliser at 0.30 m/s).  The lean's timing (to 1.2 s) and the trunk's return
(from 1.4 s to 0.1 s after the shoulder arrives) stay the earlier sweep's: a coarse grid of GRID
(108 points, 216 runs) that finishes in a few minutes on two shared cores.  This sweep runs
arm-only and PDMR at every point and judges each point by the targets of TARGETS; it never
looks at one metric alone.

Rule (applied by `choose`, stated before the result): a point is admissible when the hip
flexion *achieved* in both runs (not the reference's) stays <= MAX_HIP_FLEXION_DEG and arm-only
stands with the knee flexed >= 15 deg (Fig. 5).  Among admissible points, the one that meets the
most targets wins; ties go to the point nearest the earlier defaults (CENTRE: shank 15 deg,
lean 35 deg, 0.30 m/s, 1.0 rad/s, a 1.4-s rise; each axis scaled by its width).  Without an
admissible point the rule says so and the table shows why.  The defaults of
`SeatParams.seated_shank_deg`, `ReferenceParams.lean_angle_rad`, `ReferenceParams.rise_end_s` and
`trunk_return_end_s` and the two `ArmParams` normalisers are that point (docs/POSE.md has the
table and the choice).

Writes DIR/pose_sweep.json (every point: case, metrics of both runs, targets met) and
DIR/pose_sweep.md (the table), DIR/runs.jsonl (the runs as they finish).  Progress on stderr.
"""
from __future__ import annotations

from dataclasses import dataclass
import itertools
import json
from pathlib import Path
import time

from fes_sim.cases import run_all

#: Seated shank inclination [deg] (MODEL.md: 10-20), trunk lean [deg] (MODEL.md 30-40, and 25:
#: the trunk overshoots its reference by 6-7 deg, so 30 already exceeds 125 deg achieved), the
#: arm model's x-velocity normaliser [m/s] and trunk-velocity normaliser [rad/s], the rise's
#: duration [s] from LEAN_END_S (slower rises lower the arms' peak and let the body hang further back).
GRID = {"seated_shank_deg": (15.0, 20.0), "lean_deg": (25.0, 30.0, 35.0),
        "x_velocity_norm_m_s": (0.10, 0.15, 0.30), "trunk_velocity_norm_rad_s": (0.5, 1.0),
        "rise_duration_s": (1.4, 1.7, 2.0)}
#: The tie-break's point, the earlier defaults (change the assumptions as little as the targets
#: allow), and the width each axis is scaled by.
CENTRE = {"seated_shank_deg": (15.0, 10.0), "lean_deg": (35.0, 10.0), "x_velocity_norm_m_s": (0.30, 0.2),
          "trunk_velocity_norm_rad_s": (1.0, 0.5), "rise_duration_s": (1.4, 0.6)}
#: "Below arm-only's" for the peak arm force: at most this fraction of it (two runs both at the
#: 330 N limit are no reduction) [-].
PEAK_BELOW = 0.95
#: The fixed timing (the earlier sweep's choice): lean ends and the rise starts at 1.2 s, the
#: trunk returns from 1.4 s to 0.1 s after the shoulder arrives.
LEAN_END_S = 1.2
TRUNK_RETURN_START_S = 1.4
MAX_HIP_FLEXION_DEG = 125.0
ARM_ONLY_KNEE_MIN_DEG = 15.0
#: The grid axes that are ArmParams fields (the rest: plant and reference).
ARM_AXES = ("x_velocity_norm_m_s", "trunk_velocity_norm_rad_s")


@dataclass(frozen=True)
class Target:
    """One target: a name, its text, and a test on (pdmr metrics, arm-only metrics)."""

    name: str
    text: str
    test: object  # Callable[[dict, dict], bool]


def _aligned(m: dict) -> bool:
    return bool(m["stood_up"]) and all(abs(v) <= 10.0 for v in m["final_angles_deg"].values())


TARGETS: tuple[Target, ...] = (
    Target("pdmr_aligned", "PDMR stands with |ankle|, |knee|, |hip| <= 10 deg", lambda p, n: _aligned(p)),
    Target("pdmr_legs_standing", "PDMR legs >= 90 % standing",
           lambda p, n: p["legs_body_weight_fraction_standing"] >= 0.9),
    Target("pdmr_legs_rising", "PDMR legs >= 50 % from seat-off to standing",
           lambda p, n: (p["legs_body_weight_fraction_rising"] or 0.0) >= 0.5),
    Target("pdmr_peak_force", f"PDMR peak F_y <= {PEAK_BELOW:.0%} of arm-only's (both at the limit: no reduction)",
           lambda p, n: p["arm_force_peak_n"] <= PEAK_BELOW * n["arm_force_peak_n"]),
    Target("pdmr_tracking", "PDMR shoulder tracking RMS <= 8 cm", lambda p, n: p["shoulder_tracking_rms_m"] <= 0.08),
    Target("pdmr_com", "PDMR COM <= 10 cm behind the heel after seat-off",
           lambda p, n: p["com_behind_heel_max_m"] is not None and p["com_behind_heel_max_m"] <= 0.10),
    Target("pdmr_ankle", "PDMR ankle never beyond +30 deg plantarflexion",
           lambda p, n: p["ankle_range_deg"]["max"] <= 30.0),
    Target("arm_only_knee", "arm-only stands with the knee flexed >= 15 deg",
           lambda p, n: bool(n["stood_up"]) and n["final_angles_deg"]["knee"] >= ARM_ONLY_KNEE_MIN_DEG),
)


def points() -> list[dict]:
    """Every grid point as a dict of GRID's axes."""
    return [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]


def case_for(point: dict, strategy: str) -> dict:
    """The study case (fes_sim.cases.run_case) of a grid point."""
    rise_end = LEAN_END_S + point["rise_duration_s"]
    return {"id": f"pose_{strategy}_" + "_".join(f"{v:g}" for v in point.values()), "strategy": strategy,
            "seated_shank_deg": point["seated_shank_deg"], "arm": {k: point[k] for k in ARM_AXES},
            "reference": {"lean_deg": point["lean_deg"], "lean_end_s": LEAN_END_S, "rise_start_s": LEAN_END_S,
                          "rise_end_s": rise_end, "trunk_return_start_s": TRUNK_RETURN_START_S,
                          "trunk_return_end_s": rise_end + 0.1}}


def admissible(pdmr: dict, none: dict) -> bool:
    """Achieved hip flexion of both runs within MAX_HIP_FLEXION_DEG, arm-only standing with the
    knee >= ARM_ONLY_KNEE_MIN_DEG."""
    return (max(pdmr["hip_flexion_max_deg"], none["hip_flexion_max_deg"]) <= MAX_HIP_FLEXION_DEG
            and bool(none["stood_up"]) and none["final_angles_deg"]["knee"] >= ARM_ONLY_KNEE_MIN_DEG)


def judge(point: dict, pdmr: dict, none: dict) -> dict:
    """The row of one point: targets met (by name) and the figures the table shows."""
    met = {t.name: bool(t.test(pdmr, none)) for t in TARGETS}
    return {"point": point, "admissible": admissible(pdmr, none), "targets": met, "met": sum(met.values()),
            "pdmr": pdmr, "none": none}


def _distance(point: dict) -> float:
    return sum(((point[k] - c) / w) ** 2 for k, (c, w) in CENTRE.items())


def choose(rows: list[dict]) -> dict:
    """The rule of the module docstring; raises if no point is admissible."""
    candidates = [r for r in rows if r["admissible"]]
    if not candidates:
        raise ValueError("no admissible point in the sweep")
    return min(candidates, key=lambda r: (-r["met"], _distance(r["point"])))


def markdown(rows: list[dict], chosen: dict | None) -> str:
    """The sweep table, one row a point, the chosen one in bold."""
    head = ("| shank [deg] | lean [deg] | x-vel. norm. [m/s] | trunk-vel. norm. [rad/s] | rise [s] | adm. | targets | PDMR "
            "peak / arm-only [N] | legs rising | RMS [cm] | COM behind heel [cm] | ankle max [deg] | hip flex. max "
            "PDMR / arm-only [deg] | final a/k/h [deg] | arm-only knee [deg] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        p, m, n = r["point"], r["pdmr"], r["none"]
        f = m["final_angles_deg"]
        cells = [f"{p['seated_shank_deg']:g}", f"{p['lean_deg']:g}", f"{p['x_velocity_norm_m_s']:g}",
                 f"{p['trunk_velocity_norm_rad_s']:g}", f"{p['rise_duration_s']:g}", "yes" if r["admissible"] else "no",
                 f"{r['met']}/{len(TARGETS)}",
                 f"{m['arm_force_peak_n']:.0f} / {n['arm_force_peak_n']:.0f}",
                 f"{100 * (m['legs_body_weight_fraction_rising'] or 0):.0f} %",
                 f"{100 * m['shoulder_tracking_rms_m']:.1f}",
                 "-" if m["com_behind_heel_max_m"] is None else f"{100 * m['com_behind_heel_max_m']:.1f}",
                 f"{m['ankle_range_deg']['max']:.1f}",
                 f"{m['hip_flexion_max_deg']:.0f} / {n['hip_flexion_max_deg']:.0f}",
                 f"{f['ankle']:.1f} / {f['knee']:.1f} / {f['hip']:.1f}",
                 f"{n['final_angles_deg']['knee']:.1f}"]
        if r is chosen:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    if chosen is None:
        lines += ["", f"No admissible point: every point's achieved hip flexion exceeds {MAX_HIP_FLEXION_DEG:g} deg "
                      f"or arm-only's knee ends below {ARM_ONLY_KNEE_MIN_DEG:g} deg (see the columns)."]
        return "\n".join(lines) + "\n"
    missed = [t.text for t in TARGETS if not chosen["targets"][t.name]]
    lines += ["", f"Chosen: {json.dumps(chosen['point'])} ({chosen['met']}/{len(TARGETS)} targets).",
              "Targets it misses: " + ("; ".join(missed) if missed else "none") + "."]
    return "\n".join(lines) + "\n"


def run_sweep(out: Path, workers: int | None, scheduler: str | None = None) -> dict:
    """Run every point (arm-only and PDMR) on the study's engine (rows in DIR/runs.jsonl), write
    the JSON and the table, return the result."""
    out.mkdir(parents=True, exist_ok=True)
    grid = points()
    todo = [case_for(p, s) for p in grid for s in ("none", "pdmr")]
    start = time.perf_counter()
    metrics = [r["metrics"] for r in run_all(todo, out / "runs.jsonl", scheduler, workers)]
    rows = [judge(p, metrics[2 * i + 1], metrics[2 * i]) for i, p in enumerate(grid)]
    try:
        chosen: dict | None = choose(rows)
    except ValueError:
        chosen = None
    result = {"grid": GRID, "rule": __doc__, "targets": [t.text for t in TARGETS], "rows": rows,
              "chosen": None if chosen is None else chosen["point"], "wall_s": time.perf_counter() - start}
    (out / "pose_sweep.json").write_text(json.dumps(result, indent=2, default=float))
    (out / "pose_sweep.md").write_text(markdown(rows, chosen))
    return result
