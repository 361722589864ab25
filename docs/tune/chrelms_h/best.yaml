# fes-tune chrelms: trial 39 of study 'chrelms' (sqlite:////tmp/tune-chrelms/study.db),
# J 2.0405 on 8 tuning scenarios (mean);
# held-out J mean 2.1137 (defaults 2.1282).
# Use: fes-launch --params-file best.yaml ... / fes-sim --params-file best.yaml ...
controller:
  ros__parameters:
    strategy: chrelms
    chrelms_compiled: true
    chrelms_structure: deficit
    chrelms_estimate_lowpass_s: 0.1
    chrelms_h: one
    chrelms_integrator_gain_per_s: 17.10237102561152
    chrelms_h_lowpass_s: 0.10469286883669178
    chrelms_loop_gain: 0.7581541711422702
