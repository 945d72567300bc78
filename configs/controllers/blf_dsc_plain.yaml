# BLF-DSC as tuned, without the start-up and saturation handling of blf_dsc_tuned.yaml
# (theta_init: config, past_barrier: floor, anti_windup: false, beta3_bound: none): the ablation baseline
# `blf_dsc_plain` (docs/controllers.md, "Randomized plants").
# BLF-DSC, the working tuning at the env's 1 kHz control rate (docs/controllers.md).
# Controller units: mm, MPa, s, V.
# Default gains: a fixed working point at 1 kHz, the starting point (slot 0) of every
# `ehagym tune` study; the equal-effort tunings are configs/controllers/tuned/<setting>/
# (docs/evaluation.md, "Tuning").
length_unit: mm
pressure_unit: MPa
k1: 300
k2: 1023.49
k3: 572.046
k4: 305.726
W1: 574.348
W3: 2.58041e+06
W4: 1.49762e+09
normalize_barriers: true     # V = k^2/2 ln(k^2/(k^2-z^2)) (-> z^2/2 inside the barrier)
k_c1: null                   # the env's k_c1
barrier_z3: bounds           # -k_a < z3 < k_b  <=>  x3bar inside the env's load-pressure bounds
alpha2_bound: bounds         # Remark 6: alpha_2 kept alpha2_margin inside those bounds
alpha2_margin: 0.02
barrier_floor: 0.05             # (k^2 - z^2)/k^2 floor: mu <= 20 for a sampled state past a barrier
K_d: 547.244
do_init: rest
adapt: true
k_theta: [0.0665573, 9.88053e-10, 1.22807e+13, 0.0246346]   # k_theta_i = W_i E[r_i^2] T_a / k_i, T_a = 0.1 s (docs/controllers.md)
theta0: [2000.0, 2.3e+8, 5.2e-3, 1.5e+5]
theta_min: [1500.0, 2.0e+8, 5.0e-3, 1.0e+5]
theta_max: [3000.0, 3.0e+8, 6.0e-3, 2.0e+5]
sigma: [0.0, 0.0, 0.0, 0.0, 0.0]
sigma_eps: [1.0e-3, 1.0e-2, 1.0e-3]
tau: [0.0005, 0.0005, 0.0005]
dsc_discretization: foh
tanh_k: 1.0e+5
f32_printed: false
sqrt_floor: 1.0e+4
theta_init: config
theta_init_metric: adaptation
anti_windup: false
anti_windup_on: all
beta3_bound: none
past_barrier: floor

env_overrides:
  # arm override: m_model the reflected inertia at mid-stroke of the nominal arm, M_ii / L_i'^2
  # (agents.base.arm_reflected_masses), instead of m_1f / m_2f;
  # k_theta per actuator (the f22 regressor scales with 1 / m_model).
  ehagym/HydraulicArm-v0:
    k1: 100.057
    k2: 50
    k3: 344.93
    k4: 591.056
    W1: 89.9072
    W3: 233.884
    W4: 1.60284e+07
    K_d: 80.1775
    tau: [0.0005, 0.0005, 0.0005]
    per_actuator:
      - {m_model: 256.696, k_theta: [0.000254879, 1.48523e-13, 1.84603e+09, 3.70305e-06]}
      - {m_model: 50.2469, k_theta: [0.00163189, 1.48523e-13, 1.84603e+09, 3.70305e-06]}
