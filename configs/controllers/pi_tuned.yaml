# PI with faster gains than the paper's (pi.yaml). SI units.
# Default gains: a fixed working point at 1 kHz, the starting point (slot 0) of every
# `ehagym tune` study; the equal-effort tunings are configs/controllers/tuned/<setting>/
# (docs/evaluation.md, "Tuning").
k_p: 320.321
k_i: 3000.0
anti_windup: true

env_overrides:
  # arm override
  ehagym/HydraulicArm-v0:
    k_p: 149.262
    k_i: 19.8299
