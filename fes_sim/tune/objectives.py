"""What ``fes-tune`` minimises and what makes a trial infeasible, per scenario and over a set.

Objectives (each minimised; from ``fes_sim.metrics.compute_metrics`` of a run):

* ``arm_impulse_ns``: patient effort, the integral of |F_y| of the arms over the run [N s];
* ``arm_force_peak_n``: peak vertical arm force [N];
* ``alignment_deg``: standing alignment, the RMS over ankle, knee and hip of the mean joint angle
  over the last 0.5 s (0 = upright) [deg];
* ``stimulation_dose_ms``: the integral of pulse width x frequency over channels and run, the
  pulses' total duration [ms]: a fatigue proxy.

Constraints (Optuna's convention: a value <= 0 is satisfied), each the worst case over the set:

* ``not_stood_up``: 1 if the patient did not stand up (``stood_up``), else 0;
* ``cop_outside_s``: time the COP lies outside the foot after seat-off [s] minus ``Limits.cop_outside_s``;
* ``com_behind_heel_m``: how far the body's COM gets behind the heel after seat-off [m] minus
  ``Limits.com_behind_heel_m``;
* ``gate_rejected``: commands the stimulator's safety gate rejected (must be 0).

A run that fails (diverges, raises) violates every constraint (value 1) and scores nan: the trial
is infeasible.  Single objective: the weighted sum ``sum_i w_i o_i / s_i`` of the set's aggregate
(mean or worst over the scenarios) of each objective (:class:`Weights`); multi-objective: the
four aggregates (NSGA-II's Pareto front).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
import math

import numpy as np

from fes_msgs_py.fieldspec import described

OBJECTIVES = ("arm_impulse_ns", "arm_force_peak_n", "alignment_deg", "stimulation_dose_ms")
CONSTRAINTS = ("not_stood_up", "cop_outside_s", "com_behind_heel_m", "gate_rejected")
AGGREGATES = ("mean", "worst")


@dataclass(frozen=True)
class Limits:
    """Constraint limits (``fes-tune --max-cop-outside-s``, ``--max-com-behind-heel-m``)."""

    cop_outside_s: float = described(1.0, "COP outside the foot after seat-off, at most [s] (assumed; MODEL.md "
                                     "gives no tolerance; PDMR's defaults measure 0-0.82 s on the tuning "
                                     "scenarios, 2026-12-21, while the arms still hold the patient: the limit "
                                     "refuses what is worse than them)", lo=0.0, hi=5.0)
    com_behind_heel_m: float = described(0.12, "COM behind the heel after seat-off, at most [m] (assumed: on the "
                                         "tuning scenarios, 2026-12-21, PDMR's defaults measure 4.3-7.5 cm, "
                                         "CHRELMS's up to 10.6 cm under sensor noise; the limit refuses worse)",
                                         lo=0.0, hi=0.5)


@dataclass(frozen=True)
class Weights:
    """The single objective: J = sum_i weight_i * objective_i / scale_i (scale: the order of PDMR's
    defaults' mean over the tuning scenarios, 2026-12-21, so each term is about its weight for them)."""

    arm_impulse_ns: tuple[float, float] = described((1.0, 400.0), "patient effort: (weight [-], scale [N s]) "
                                                    "(assumed: effort first)")
    arm_force_peak_n: tuple[float, float] = described((0.5, 330.0), "peak arm force: (weight [-], scale [N]) "
                                                      "(assumed)")
    alignment_deg: tuple[float, float] = described((0.5, 5.0), "standing alignment: (weight [-], scale [deg]) "
                                                   "(assumed)")
    stimulation_dose_ms: tuple[float, float] = described((0.5, 200.0), "stimulation dose: (weight [-], scale "
                                                         "[ms]) (assumed)")

    def text(self) -> str:
        return " + ".join(f"{getattr(self, f.name)[0]:g} * {f.name} / {getattr(self, f.name)[1]:g}"
                          for f in fields(self))


LIMITS = Limits()
WEIGHTS = Weights()


def scenario_values(result: dict, limits: Limits = LIMITS) -> dict:
    """{objectives: {name: value}, constraints: {name: value}} of one run_case result (or of its
    failure: nan objectives, every constraint 1)."""
    if "error" in result:
        return {"objectives": dict.fromkeys(OBJECTIVES, math.nan), "constraints": dict.fromkeys(CONSTRAINTS, 1.0),
                "error": result["error"]}
    m = result["metrics"]
    final = m["final_angles_deg"]
    alignment = math.sqrt((final["ankle"] ** 2 + final["knee"] ** 2 + final["hip"] ** 2) / 3.0)
    cop = m["cop_outside_after_seat_off_s"]
    com = m["com_behind_heel_max_m"]
    return {"objectives": {"arm_impulse_ns": m["arm_impulse_ns"], "arm_force_peak_n": m["arm_force_peak_n"],
                           "alignment_deg": alignment, "stimulation_dose_ms": m["stimulation_dose_ms"]},
            "constraints": {"not_stood_up": 0.0 if m["stood_up"] else 1.0,
                            "cop_outside_s": (0.0 if cop is None else cop) - limits.cop_outside_s,
                            "com_behind_heel_m": (0.0 if com is None else com) - limits.com_behind_heel_m,
                            "gate_rejected": float(m["gate_rejected_commands"] or 0)}}


def aggregate(per_scenario: list[dict], how: str) -> dict:
    """{objectives: mean or worst (max) per objective, constraints: worst per constraint} of a
    set's scenario_values (nan objectives stay nan: the trial cannot be scored)."""
    if how not in AGGREGATES:
        raise ValueError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {how!r}")
    reduce = np.mean if how == "mean" else np.max
    obj = {k: float(reduce([s["objectives"][k] for s in per_scenario])) for k in OBJECTIVES}
    con = {k: float(max(s["constraints"][k] for s in per_scenario)) for k in CONSTRAINTS}
    return {"objectives": obj, "constraints": con}


def weighted(objectives: dict, weights: Weights = WEIGHTS) -> float:
    """The single objective J of aggregated objectives (Weights)."""
    return float(sum(getattr(weights, k)[0] * objectives[k] / getattr(weights, k)[1] for k in OBJECTIVES))


def feasible(constraints: dict) -> bool:
    return all(v <= 0.0 for v in constraints.values())
