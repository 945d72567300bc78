# BLF-DSC for the bench sensors (8-bit joint encoder, velocity by filtered differentiation):
# blf_dsc_tuned.yaml's structure with the position barrier widened to k_c1 = 3 mm and gains
# for the quantized position (hand-picked k1 30, k2 200 chatter at ~320 V/s, docs/controllers.md).
# Default gains: a fixed working point at 1 kHz, the starting point (slot 0) of every
# `ehagym tune` study; the equal-effort tunings are configs/controllers/tuned/<setting>/
# (docs/evaluation.md, "Tuning").
length_unit: mm
pressure_unit: MPa
k1: 98.8954
k2: 506.019
k3: 563.2
k4: 50
W1: 135.831
W3: 327053
W4: 6.59014e+10
normalize_barriers: true     # V = k^2/2 ln(k^2/(k^2-z^2)) (-> z^2/2 inside the barrier)
k_c1: 3.0e-3                 # widened for the 8-bit encoder: 1 mm + 2 counts (a count is 0.7-1.1 mm)
barrier_z3: bounds           # -k_a < z3 < k_b  <=>  x3bar inside the env's load-pressure bounds
alpha2_bound: bounds         # Remark 6: alpha_2 kept alpha2_margin inside those bounds
alpha2_margin: 0.02
barrier_floor: 0.05             # (k^2 - z^2)/k^2 floor: mu <= 20 for a sampled state past a barrier
K_d: 560.636
do_init: rest
adapt: true
k_theta: [0.134621, 1.27198e-10, 1.58097e+12, 0.00317135]   # k_theta_i = W_i E[r_i^2] T_a / k_i, T_a = 0.1 s (docs/controllers.md)
theta0: [2000.0, 2.3e+8, 5.2e-3, 1.5e+5]
theta_min: [1500.0, 2.0e+8, 5.0e-3, 1.0e+5]
theta_max: [3000.0, 3.0e+8, 6.0e-3, 2.0e+5]
sigma: [0.0, 0.0, 0.0, 0.0, 0.0]
sigma_eps: [1.0e-3, 1.0e-2, 1.0e-3]
tau: [0.00296702, 0.00296702, 0.00296702]
dsc_discretization: foh
tanh_k: 1.0e+5
f32_printed: false
sqrt_floor: 1.0e+4

env_overrides:
  # arm override for sensors="encoder8bit" (k_c1 = 3 mm kept); m_model as blf_dsc_tuned.yaml
  ehagym/HydraulicArm-v0:
    k1: 125.759
    k2: 1158.05
    k3: 83.4732
    k4: 411.734
    W1: 19249.2
    W3: 7.77983e+07
    W4: 4.69913e+10
    K_d: 178.133
    tau: [0.00383457, 0.00383457, 0.00383457]
    per_actuator:
      - {m_model: 256.696, k_theta: [1.10047e-05, 2.04149e-07, 2.53741e+15, 5.08993]}
      - {m_model: 50.2469, k_theta: [7.04588e-05, 2.04149e-07, 2.53741e+15, 5.08993]}
