# fes-study sweep docs/examples/sweep.yaml --out out/sweep
# 2 patients x 2 strategies x 2 x 3 grid points x 2 draws x 2 seeds = 96 runs.
patients: [paper, other]
strategies: [chrelms, pdmr]
seeds: [0, 1]                  # seeds of the inverse model's error (error_level below)
parameters:                    # every combination
  force_scale: [0.40, 0.45]
  reference.lean_deg: {linspace: [30, 35, 3]}
montecarlo:                    # 2 draws of the inverse model's error level, U(0.10, 0.30)
  draws: 2
  seed: 1
  uniform:
    error_level: [0.10, 0.30]
