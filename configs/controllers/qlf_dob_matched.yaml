# QLF-DOB with its linearized closed-loop poles matched to the tuned BLF-DSC's
# (configs/controllers/blf_dsc_tuned.yaml). With normalized barriers, the BLF-DSC law at zero
# error (phi = mu = 1) and with theta_hat = theta_bar is the weighted QLF-DOB law with the same
# k1..k4, W1, W3, W4, with each alpha_i_dot replaced by its dynamic-surface estimate; so matching
# the error-dynamics poles means copying those numbers (the three DSC filter poles at -1/tau have
# no counterpart: QLF-DOB differentiates exactly). Same observer (K_d, start at rest), same tanh_k.
length_unit: mm
pressure_unit: MPa
k1: 300
k2: 1380.53
k3: 668.65
k4: 303.726
W1: 1022.52
W3: 5.75768e+06
W4: 4.43983e+09
K_d: 412.357
do_init: rest
d_hat_sign: corrected
theta: null
tanh_k: 1.0e+5
f32_printed: false
sqrt_floor: 1.0e+4
