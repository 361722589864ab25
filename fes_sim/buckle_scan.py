"""`fes-study buckle --out DIR`: what range PDMR's knee buckle and its delay against CHRELMS reach
over the assumed parameters.

The paper (Sec. IV-B): PDMR's knee "suddenly buckles by about 25°" near extension, "due to
insufficient lower leg muscle forces and a temporary reduction of vertical arm forces induced
by the arm controller", and this "increases the duration of the sit-to-stand transfer for more
than one second compared to CHRELMS".  The arm controller's normalisers and the reference's
timing are this project's assumptions (MODEL.md: the paper's measured reference and arm gains
are unpublished), so this scan runs PDMR and CHRELMS (the default deficit structure) over GRID
and reports, per point, PDMR's rising re-flexion (fes_sim.metrics `knee_buckle_rising_deg`) and
the difference of the times both reach upright standing (`upright_reached_s`), then the range
each reaches.  The patient (45 % F_max) and the pose are the defaults.

Writes DIR/buckle_scan.json, DIR/buckle_scan.md (the table and the ranges) and DIR/runs.jsonl.
"""
from __future__ import annotations

import itertools
import json
from pathlib import Path
import time

from fes_sim.cases import run_all

#: The arm model's y-deviation normaliser [m], y-velocity normaliser [m/s], x-velocity
#: normaliser [m/s] (ArmParams) and the reference's rise duration [s] from 1.2 s (ReferenceParams).
GRID = {"y_deviation_norm_m": (0.05, 0.10, 0.20), "y_velocity_norm_m_s": (0.5, 1.0),
        "x_velocity_norm_m_s": (0.15, 0.30), "rise_duration_s": (1.4, 1.7, 2.0)}
ARM_AXES = ("y_deviation_norm_m", "y_velocity_norm_m_s", "x_velocity_norm_m_s")
RISE_START_S = 1.2


def points() -> list[dict]:
    return [dict(zip(GRID, values)) for values in itertools.product(*GRID.values())]


def case_for(point: dict, strategy: str) -> dict:
    """The study case (fes_sim.cases.run_case) of a point; the trunk is back 0.1 s after the
    shoulder arrives, as in the default reference."""
    rise_end = RISE_START_S + point["rise_duration_s"]
    return {"id": f"buckle_{strategy}_" + "_".join(f"{v:g}" for v in point.values()), "strategy": strategy,
            "arm": {k: point[k] for k in ARM_AXES},
            "reference": {"rise_end_s": rise_end, "trunk_return_end_s": rise_end + 0.1}}


def row(point: dict, pdmr: dict, chrelms: dict) -> dict:
    dt = (None if pdmr["upright_reached_s"] is None or chrelms["upright_reached_s"] is None
          else pdmr["upright_reached_s"] - chrelms["upright_reached_s"])
    return {"point": point, "pdmr_buckle_rising_deg": pdmr["knee_buckle_rising_deg"],
            "pdmr_buckle_s": pdmr["knee_buckle_rising_s"], "pdmr_upright_s": pdmr["upright_reached_s"],
            "chrelms_upright_s": chrelms["upright_reached_s"], "delay_s": dt,
            "pdmr_stood_up": pdmr["stood_up"], "chrelms_stood_up": chrelms["stood_up"]}


def ranges(rows: list[dict]) -> dict:
    """min / max of the buckle [deg] and of the delay [s] (None where never upright)."""
    buckle = [r["pdmr_buckle_rising_deg"] for r in rows]
    delay = [r["delay_s"] for r in rows if r["delay_s"] is not None]
    return {"buckle_deg": [min(buckle), max(buckle)], "delay_s": [min(delay), max(delay)] if delay else None,
            "points": len(rows), "points_never_upright": sum(r["delay_s"] is None for r in rows)}


def markdown(rows: list[dict], rng: dict) -> str:
    fmt = lambda v, f=".2f": "-" if v is None else format(v, f)  # noqa: E731
    head = ("| y-dev. norm. [m] | y-vel. norm. [m/s] | x-vel. norm. [m/s] | rise [s] | PDMR buckle rising [deg] | "
            "at [s] | PDMR upright [s] | CHRELMS upright [s] | PDMR later by [s] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        p = r["point"]
        lines.append(f"| {p['y_deviation_norm_m']:g} | {p['y_velocity_norm_m_s']:g} | {p['x_velocity_norm_m_s']:g} | "
                     f"{p['rise_duration_s']:g} | {r['pdmr_buckle_rising_deg']:.1f} | {fmt(r['pdmr_buckle_s'])} | "
                     f"{fmt(r['pdmr_upright_s'])} | {fmt(r['chrelms_upright_s'])} | {fmt(r['delay_s'])} |")
    d = rng["delay_s"]
    lines += ["", f"Range over {rng['points']} points: PDMR's rising buckle {rng['buckle_deg'][0]:.1f} ... "
                  f"{rng['buckle_deg'][1]:.1f} deg (paper: about 25 deg); PDMR upright later than CHRELMS by "
                  + ("-" if d is None else f"{d[0]:.2f} ... {d[1]:.2f} s") + " (paper: more than 1 s)"
                  + (f"; {rng['points_never_upright']} point(s) where one of them never reaches upright"
                     if rng["points_never_upright"] else "") + "."]
    return "\n".join(lines) + "\n"


def run_scan(out: Path, workers: int | None, scheduler: str | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    grid = points()
    todo = [case_for(p, s) for p in grid for s in ("pdmr", "chrelms")]
    start = time.perf_counter()
    metrics = [r["metrics"] for r in run_all(todo, out / "runs.jsonl", scheduler, workers)]
    rows = [row(p, metrics[2 * i], metrics[2 * i + 1]) for i, p in enumerate(grid)]
    rng = ranges(rows)
    result = {"grid": GRID, "doc": __doc__, "rows": rows, "ranges": rng, "wall_s": time.perf_counter() - start}
    (out / "buckle_scan.json").write_text(json.dumps(result, indent=2, default=float))
    (out / "buckle_scan.md").write_text(markdown(rows, rng))
    return result
