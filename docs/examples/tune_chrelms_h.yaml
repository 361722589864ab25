# fes-tune chrelms --space docs/examples/tune_chrelms_h.yaml --compare h
# The paper's open question (Sec. V: "Using a different H(z) might overcome the disadvantages"):
# H(z) and its own parameter tuned, the rest of CHRELMS as its defaults.
h: [one, integrator, lowpass]                              # H(z)'s family (H = 1 the paper's)
integrator_gain_per_s: {low: 0.1, high: 20.0, log: true}   # K_I [1/s] of h = integrator
h_lowpass_s: {low: 0.01, high: 1.0, log: true}             # tau_H [s] of h = lowpass
loop_gain: {low: 0.5, high: 2.0}                           # K [-]
structure: deficit
estimate_lowpass_s: 0.1
