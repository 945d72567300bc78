# PI tuned with the same frozen protocol and budget as the model-based controllers
# (benchmarks/tune_controllers.py, results in benchmarks/results/tuning_pi.json). SI units.
k_p: 320.321
k_i: 3000.0
anti_windup: true
