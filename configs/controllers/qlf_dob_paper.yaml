# QLF-DOB, eq. (23), with the gains printed for the proposed controller (section IV: "the control
# gains of QLF-DOB are the same as the proposed controller"), nominal theta_bar, K_d = 100.
# Controller units mm, MPa. The +d_hat of (23) is kept as printed (it doubles the load).
length_unit: mm
pressure_unit: MPa
k1: 5000.0
k2: 500.0
k3: 10.0
k4: 1.0
W1: 1.0
W3: 1.0
W4: 1.0
K_d: 100.0
do_init: zero
d_hat_sign: printed
theta: null
tanh_k: 1000.0
f32_printed: false
