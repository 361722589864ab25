# fes-tune pdmr: trial 106 of study 'pdmr' (sqlite:////tmp/tune-def/study.db),
# J 4.4140 on 8 tuning scenarios (worst);
# held-out J mean 2.8460 (defaults 3.0960).
# Use: fes-launch --params-file best.yaml ... / fes-sim --params-file best.yaml ...
controller:
  ros__parameters:
    strategy: pdmr
    pdmr_compiled: true
    pdmr_hold_when_standing: true
    pdmr_standing_hip_fraction: 0.9902639008670114
