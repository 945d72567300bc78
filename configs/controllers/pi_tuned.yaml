# PI tuned with the same frozen protocol and budget as the model-based controllers
# (benchmarks/tune_controllers.py, results in benchmarks/results/tuning_pi.json). SI units.
k_p: 320.321
k_i: 3000.0
anti_windup: true

env_overrides:
  # tuned on ehagym/HydraulicArm-v0 by benchmarks/tune_arm.py (the arm protocol of docs/controllers.md,
  # 60 candidates, results in benchmarks/results/tuning_arm_pi.json)
  ehagym/HydraulicArm-v0:
    k_p: 149.262
    k_i: 19.8299
