# fes-tune pdmr: trial 35 of study 'pdmr' (sqlite:////tmp/tune-pdmr/study.db),
# J 2.5622 on 8 tuning scenarios (mean);
# held-out J mean 2.8823 (defaults 3.0960).
# Use: fes-launch --params-file best.yaml ... / fes-sim --params-file best.yaml ...
controller:
  ros__parameters:
    strategy: pdmr
    pdmr_compiled: true
    pdmr_hold_when_standing: true
    pdmr_standing_hip_fraction: 0.5805826147154305
