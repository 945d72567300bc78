# blf_dsc tuned by `ehagym tune` (setting ideal, 60 trials, seed 0); study in blf_dsc.study.json
controller: blf_dsc
k1: 100.057
k2: 50.0
k3: 344.93
k4: 591.056
W1: 89.9072
W3: 233.884
W4: 16028400.0
K_d: 80.1775
tau:
- 0.0005
- 0.0005
- 0.0005
m_model: null
per_actuator:
- k_theta:
  - 0.000254879
  - 1.48523e-13
  - 1846030000.0
  - 3.70305e-06
  m_model: 256.69635487546986
- k_theta:
  - 0.00163189
  - 1.48523e-13
  - 1846030000.0
  - 3.70305e-06
  m_model: 50.24690512539568
