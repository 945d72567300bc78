# BLF-DSC with the values printed in section IV, run as literally as they can be.
# Controller units: mm, MPa, s, V (docs/controllers.md explains the choice). The printed gains are
# used as numbers in these units; theta stays SI. Only the unavoidable changes are made:
#   * 1/(2 z_i) of the sigma terms -> z_i / (2 (z_i^2 + eps_i^2)) (bounded; singular at z_i = 0 as printed)
#   * k_a1 taken positive, from (12): (v+1) p_s - p_r = 62.9 bar (printed "-63 bar")
#   * S_i = alpha_i - beta_i of (14) (the "S_i = beta_i - alpha_i" line of (17) contradicts (14))
#   * f_32 with (h_1 + v h_2) as model (6) gives (f32_printed: true restores the printed (h_1 + h_2))
#   * the DSC filters sampled with the first-order-hold (ramp-invariant) discretization
length_unit: mm
pressure_unit: MPa
k1: 5000.0
k2: 500.0
k3: 10.0
k4: 1.0
W1: 1.0
W3: 1.0
W4: 1.0
normalize_barriers: false
k_c1: 1.0e-3            # m (printed)
barrier_z3: paper       # constant k_a1, k_b1 of (12)
alpha2_bound: paper     # Remark 6 as printed: p_r < alpha_2 < p_s
K_d: 100.0
adapt: true
k_theta: [1.0e+3, 3.0e+9, 200.0, 1.0e+6]
theta0: [2000.0, 2.3e+8, 5.2e-3, 1.5e+5]
theta_min: [1500.0, 2.0e+8, 5.0e-3, 1.0e+5]
theta_max: [3000.0, 3.0e+8, 6.0e-3, 2.0e+5]
sigma: [1.0e-3, 1.0e-2, 1.0e-2, 5.0e-3, 1.0e+9]
sigma_eps: [1.0e-3, 1.0e-2, 1.0e-3]   # mm, mm/s, MPa
tau: [1.0e-3, 1.0e-3, 1.0e-3]
dsc_discretization: foh
tanh_k: 1000.0          # 1/m (printed k = 1000)
f32_printed: false
