# The base the committed residual bench models (models/residual_*_bench) were trained on: the one-study
# bench winner kept as data in benchmarks/results/tuning/single/bench/blf_dsc.study.json (limits as penalties).
# blf_dsc tuned by `ehagym tune` (setting bench, 200 trials, seed 0); study in blf_dsc.study.json
controller: blf_dsc
k1: 34.042777650999305
k2: 9.675061139454561
k3: 1231.1801138387182
k4: 436.6234244739847
W1: 572.4025184155588
W3: 29226.533877012174
W4: 40235560.21904688
K_d: 2.9213637469757163
tau:
- 0.0032567245247405404
- 0.0032567245247405404
- 0.0032567245247405404
m_model: null
per_actuator:
- k_theta:
  - 6.84810528814448e-05
  - 3.990525471737893e-14
  - 495992522.1408336
  - 9.949378445169438e-07
  m_model: 256.69635487546986
- k_theta:
  - 0.000438457249858564
  - 3.990525471737893e-14
  - 495992522.1408336
  - 9.949378445169438e-07
  m_model: 50.24690512539568
