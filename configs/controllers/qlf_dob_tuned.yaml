# QLF-DOB, eq. (23), tuned at 1 kHz with the same frozen protocol and budget as BLF-DSC
# (benchmarks/tune_controllers.py, results in benchmarks/results/tuning_qlf_dob.json).
# Controller units mm, MPa; nominal theta_bar; -d_hat (the printed +d_hat doubles the load).
length_unit: mm
pressure_unit: MPa
k1: 300
k2: 455.971
k3: 1012.11
k4: 1000
W1: 844.289
W3: 1819.45
W4: 1.46769e+07
K_d: 266.316
do_init: rest
d_hat_sign: corrected
theta: null
tanh_k: 1.0e+5
f32_printed: false
sqrt_floor: 1.0e+4

env_overrides:
  # tuned on ehagym/HydraulicArm-v0 by benchmarks/tune_arm.py (same protocol, 40 candidates)
  ehagym/HydraulicArm-v0:
    k1: 36.864
    k2: 1067.34
    k3: 401.752
    k4: 381.932
    W1: 56717.8
    W3: 150.247
    W4: 93050.8
    K_d: 226.61
