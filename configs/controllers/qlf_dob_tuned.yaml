# QLF-DOB, eq. (23), with working gains at 1 kHz.
# Default gains: a fixed working point at 1 kHz, the starting point (slot 0) of every
# `ehagym tune` study; the equal-effort tunings are configs/controllers/tuned/<setting>/
# (docs/evaluation.md, "Tuning").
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
# start-up handling as blf_dsc_tuned.yaml (docs/controllers.md, "Randomized plants"):
theta_init: measured         # theta_bar_2..4: zero model load-pressure rate at the first sample
anti_windup: true             # observer held while the valve input saturates (as blf_dsc)
anti_windup_on: input

env_overrides:
  # arm override; m_model as blf_dsc_tuned.yaml
  ehagym/HydraulicArm-v0:
    sqrt_floor: 1.0e+5         # g3 floor 1 bar on the arm (supply 38-42 bar drawn): docs/controllers.md, "Start-up and saturation"
    k1: 88.5648
    k2: 1916.98
    k3: 57.5349
    k4: 439.397
    W1: 716.66
    W3: 5.37856e+06
    W4: 4.27573e+13
    K_d: 264.886
    per_actuator:
      - {m_model: 256.696}
      - {m_model: 50.2469}
