# fes-tune chrelms: trial 34 of study 'chrelms' (sqlite:////tmp/h26b-chrelms/study.db),
# J 2.0376 on 8 tuning scenarios (mean);
# held-out J mean 2.1142 (defaults 2.1282).
# Use: fes-launch --params-file best.yaml ... / fes-sim --params-file best.yaml ...
controller:
  ros__parameters:
    strategy: chrelms
    chrelms_compiled: true
    chrelms_structure: deficit
    chrelms_estimate_lowpass_s: 0.1
    chrelms_h: lowpass
    chrelms_integrator_gain_per_s: 18.131631118982952
    chrelms_h_lowpass_s: 0.012723638337370812
    chrelms_loop_gain: 0.7625460150780925
