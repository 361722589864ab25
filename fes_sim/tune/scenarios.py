"""The scenario sets a trial of ``fes-tune`` is judged on, and the held-out set it is validated on.

Each scenario is a case of ``fes_sim.study.run_case`` without its strategy (5 s at 100 Hz): the
patient (``individual``), the inverse model's parameter error (``error_level``, each mass, COM,
inertia, F_max and l_opt off by up to +-e, uniform, seeded by ``seed``: ``fes_sim.study.perturbed``)
and sensor noise (``noise``: angle sigma [deg], handle-load sigma [-], seeded; rates from the noisy
angles: ``fes_sim.study.NoisySensor``).

:data:`TUNING` (8): the paper's patient nominal, with inverse-model errors of 10, 20, 30 % and with
sensor noise; the other individual nominal, with a 20 % error and with noise.  :data:`HELD_OUT`
(12): the same kinds with seeds (error draws, noise) never used while tuning, seeds >= 100
(tests/test_tune.py checks that the two sets share no seed).  Nominal scenarios draw nothing, so
the held-out set has none.
"""
from __future__ import annotations

#: (angle sigma [deg], handle-load sigma [-]): the study's middle noise level (fes_sim.study.NOISE_LEVELS).
NOISE = (1.0, 0.10)

TUNING: tuple[dict, ...] = (
    {"id": "paper_nominal", "individual": "paper", "seed": 0},
    {"id": "paper_error10", "individual": "paper", "error_level": 0.10, "seed": 1},
    {"id": "paper_error20", "individual": "paper", "error_level": 0.20, "seed": 2},
    {"id": "paper_error30", "individual": "paper", "error_level": 0.30, "seed": 3},
    {"id": "paper_noise", "individual": "paper", "noise": NOISE, "seed": 4},
    {"id": "other_nominal", "individual": "other", "seed": 0},
    {"id": "other_error20", "individual": "other", "error_level": 0.20, "seed": 5},
    {"id": "other_noise", "individual": "other", "noise": NOISE, "seed": 6},
)

HELD_OUT: tuple[dict, ...] = (
    *({"id": f"paper_error{int(100 * e)}_s{s}", "individual": "paper", "error_level": e, "seed": s}
      for e, seeds in ((0.10, (101, 102)), (0.20, (103, 104)), (0.30, (105, 106))) for s in seeds),
    {"id": "paper_noise_s107", "individual": "paper", "noise": NOISE, "seed": 107},
    {"id": "paper_noise_s108", "individual": "paper", "noise": NOISE, "seed": 108},
    {"id": "other_error10_s109", "individual": "other", "error_level": 0.10, "seed": 109},
    {"id": "other_error30_s110", "individual": "other", "error_level": 0.30, "seed": 110},
    {"id": "other_noise_s111", "individual": "other", "noise": NOISE, "seed": 111},
    {"id": "other_noise_s112", "individual": "other", "noise": NOISE, "seed": 112},
)


def drawn_seeds(scenarios) -> set[int]:
    """The seeds of the scenarios that draw something (an error or noise)."""
    return {s["seed"] for s in scenarios if "error_level" in s or "noise" in s}


def cases(strategy: str, options: dict, scenarios, prefix: str = "") -> list[dict]:
    """The run_case cases of one configuration on a scenario set."""
    return [{**s, "id": f"{prefix}{s['id']}", "strategy": strategy, "options": dict(options),
             **({"noise": list(s["noise"])} if "noise" in s else {})} for s in scenarios]
