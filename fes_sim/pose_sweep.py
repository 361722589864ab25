"""`fes-study pose --out DIR`: the sweep that chooses the seated pose and the reference.

MODEL.md [assumed, revised] leaves four things to choose within physiological ranges: the
seated shank inclination (feet placed back, 10-20 deg), the trunk lean (30-40 deg, hip
flexion <= 125 deg), and the timing of the rise and of the trunk's return.  This sweep runs
arm-only and PDMR at every point of GRID and judges each point by the targets of TARGETS
(issue 9's "what it must show"); it never looks at one metric alone.

Rule (applied by `choose`): a point is admissible when its reference keeps hip flexion
<= 125 deg with the thigh horizontal (90 + lean <= 125).  Among admissible points, the one
that meets the most targets wins; ties go to the point nearest the centre of the ranges
(CENTRE, each axis scaled by its range).  The defaults of `SeatParams.seated_shank_deg` and
`ReferenceParams` are that point (docs/POSE.md has the table and the choice).

Writes DIR/pose_sweep.json (every point: case, metrics of both runs, targets met) and
DIR/pose_sweep.md (the table), DIR/runs.jsonl (the runs as they finish).  Progress on stderr.
"""
from __future__ import annotations

from dataclasses import dataclass
import itertools
import json
from pathlib import Path
import time

#: Seated shank inclination [deg] (MODEL.md: 10-20), trunk lean [deg] (30-40), rise duration
#: [s] (rise from the end of the lean at 1.2 s), trunk return start [s] (it ends 0.1 s after
#: the shoulder arrives).
GRID = {"seated_shank_deg": (10.0, 15.0, 20.0), "lean_deg": (30.0, 35.0, 40.0),
        "rise_duration_s": (1.2, 1.4, 1.6), "trunk_return_start_s": (1.2, 1.4)}
#: Centre of the ranges (tie-break) and the width each axis is scaled by.
CENTRE = {"seated_shank_deg": (15.0, 10.0), "lean_deg": (35.0, 10.0), "rise_duration_s": (1.4, 0.4),
          "trunk_return_start_s": (1.4, 0.2)}   # 1.4 s: the trunk follows 0.2 s into the rise
LEAN_END_S = 1.2
MAX_HIP_FLEXION_DEG = 125.0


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
    Target("pdmr_peak_force", "PDMR peak F_y <= 75 % of arm-only's",
           lambda p, n: p["arm_force_peak_n"] <= 0.75 * n["arm_force_peak_n"]),
    Target("pdmr_tracking", "PDMR shoulder tracking RMS <= 8 cm", lambda p, n: p["shoulder_tracking_rms_m"] <= 0.08),
    Target("pdmr_com", "PDMR COM <= 10 cm behind the heel after seat-off",
           lambda p, n: p["com_behind_heel_max_m"] is not None and p["com_behind_heel_max_m"] <= 0.10),
    Target("pdmr_ankle", "PDMR ankle never beyond +30 deg plantarflexion",
           lambda p, n: p["ankle_range_deg"]["max"] <= 30.0),
    Target("arm_only_knee", "arm-only stands with the knee flexed >= 15 deg",
           lambda p, n: bool(n["stood_up"]) and n["final_angles_deg"]["knee"] >= 15.0),
)


def points() -> list[dict]:
    """Every grid point as a dict of GRID's axes."""
    return [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]


def case_for(point: dict, strategy: str) -> dict:
    """The study case (fes_sim.study.run_case) of a grid point."""
    rise_end = LEAN_END_S + point["rise_duration_s"]
    return {"id": f"pose_{strategy}_" + "_".join(f"{v:g}" for v in point.values()), "strategy": strategy,
            "seated_shank_deg": point["seated_shank_deg"],
            "reference": {"lean_deg": point["lean_deg"], "lean_end_s": LEAN_END_S, "rise_start_s": LEAN_END_S,
                          "rise_end_s": rise_end, "trunk_return_start_s": point["trunk_return_start_s"],
                          "trunk_return_end_s": rise_end + 0.1}}


def admissible(point: dict) -> bool:
    """Reference hip flexion (thigh horizontal) within MAX_HIP_FLEXION_DEG."""
    return 90.0 + point["lean_deg"] <= MAX_HIP_FLEXION_DEG


def judge(point: dict, pdmr: dict, none: dict) -> dict:
    """The row of one point: targets met (by name) and the figures the table shows."""
    met = {t.name: bool(t.test(pdmr, none)) for t in TARGETS}
    return {"point": point, "admissible": admissible(point), "targets": met, "met": sum(met.values()),
            "pdmr": pdmr, "none": none}


def _distance(point: dict) -> float:
    return sum(((point[k] - c) / w) ** 2 for k, (c, w) in CENTRE.items())


def choose(rows: list[dict]) -> dict:
    """The rule of the module docstring; raises if no point is admissible."""
    candidates = [r for r in rows if r["admissible"]]
    if not candidates:
        raise ValueError("no admissible point in the sweep")
    return min(candidates, key=lambda r: (-r["met"], _distance(r["point"])))


def markdown(rows: list[dict], chosen: dict) -> str:
    """The sweep table, one row a point, the chosen one in bold."""
    head = ("| shank [deg] | lean [deg] | rise [s] | trunk back from [s] | adm. | targets | PDMR peak / arm-only "
            "[N] | legs rising | RMS [cm] | COM behind heel [cm] | ankle max [deg] | hip flex. max [deg] | "
            "final a/k/h [deg] | arm-only knee [deg] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        p, m, n = r["point"], r["pdmr"], r["none"]
        f = m["final_angles_deg"]
        cells = [f"{p['seated_shank_deg']:g}", f"{p['lean_deg']:g}", f"{p['rise_duration_s']:g}",
                 f"{p['trunk_return_start_s']:g}", "yes" if r["admissible"] else "no",
                 f"{r['met']}/{len(TARGETS)}",
                 f"{m['arm_force_peak_n']:.0f} / {n['arm_force_peak_n']:.0f}",
                 f"{100 * (m['legs_body_weight_fraction_rising'] or 0):.0f} %",
                 f"{100 * m['shoulder_tracking_rms_m']:.1f}",
                 "-" if m["com_behind_heel_max_m"] is None else f"{100 * m['com_behind_heel_max_m']:.1f}",
                 f"{m['ankle_range_deg']['max']:.1f}", f"{m['hip_flexion_max_deg']:.0f}",
                 f"{f['ankle']:.1f} / {f['knee']:.1f} / {f['hip']:.1f}",
                 f"{n['final_angles_deg']['knee']:.1f}"]
        if r is chosen:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    missed = [t.text for t in TARGETS if not chosen["targets"][t.name]]
    lines += ["", f"Chosen: {json.dumps(chosen['point'])} ({chosen['met']}/{len(TARGETS)} targets).",
              "Targets it misses: " + ("; ".join(missed) if missed else "none") + "."]
    return "\n".join(lines) + "\n"


def run_sweep(out: Path, workers: int | None, scheduler: str | None = None) -> dict:
    """Run every point (arm-only and PDMR) on the study's engine (rows in DIR/runs.jsonl), write
    the JSON and the table, return the result."""
    from fes_sim.study import run_all
    out.mkdir(parents=True, exist_ok=True)
    grid = points()
    todo = [case_for(p, s) for p in grid for s in ("none", "pdmr")]
    start = time.perf_counter()
    metrics = [r["metrics"] for r in run_all(todo, out / "runs.jsonl", scheduler, workers)]
    rows = [judge(p, metrics[2 * i + 1], metrics[2 * i]) for i, p in enumerate(grid)]
    chosen = choose(rows)
    result = {"grid": GRID, "rule": __doc__, "targets": [t.text for t in TARGETS], "rows": rows,
              "chosen": chosen["point"], "wall_s": time.perf_counter() - start}
    (out / "pose_sweep.json").write_text(json.dumps(result, indent=2, default=float))
    (out / "pose_sweep.md").write_text(markdown(rows, chosen))
    return result
