# QLF-DOB with its linearized closed-loop poles matched to the tuned BLF-DSC's
# (configs/controllers/blf_dsc_tuned.yaml). With normalized barriers, the BLF-DSC law at zero
# error (phi = mu = 1) and with theta_hat = theta_bar is the weighted QLF-DOB law with the same
# k1..k4, W1, W3, W4, with each alpha_i_dot replaced by its dynamic-surface estimate; so matching
# the error-dynamics poles means copying those numbers (the three DSC filter poles at -1/tau have
# no counterpart: QLF-DOB differentiates exactly). Same observer (K_d, start at rest), same tanh_k.
length_unit: mm
pressure_unit: MPa
k1: 300
k2: 1023.49
k3: 572.046
k4: 305.726
W1: 574.348
W3: 2.58041e+06
W4: 1.49762e+09
K_d: 547.244
do_init: rest
d_hat_sign: corrected
theta: null
tanh_k: 1.0e+5
f32_printed: false
sqrt_floor: 1.0e+4
# start-up handling as blf_dsc_tuned.yaml (docs/controllers.md, "Randomized plants"):
theta_init: measured         # theta_bar_2..4: zero model load-pressure rate at the first sample
anti_windup: true             # observer held while the valve input saturates (as blf_dsc)
anti_windup_on: input

env_overrides:
  # the arm tuning of blf_dsc_tuned.yaml, copied (poles matched on the arm as well), with the same
  # arm model mass m_model (reflected inertia at mid-stroke of the nominal arm)
  ehagym/HydraulicArm-v0:
    sqrt_floor: 1.0e+5         # g3 floor 1 bar on the arm (supply 38-42 bar drawn): docs/controllers.md, "Start-up and saturation"
    k1: 100.057
    k2: 50
    k3: 344.93
    k4: 591.056
    W1: 89.9072
    W3: 233.884
    W4: 1.60284e+07
    K_d: 80.1775
    per_actuator:
      - {m_model: 256.696}
      - {m_model: 50.2469}
