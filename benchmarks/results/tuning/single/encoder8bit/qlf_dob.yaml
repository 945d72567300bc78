# qlf_dob tuned by `ehagym tune` (setting encoder8bit, 200 trials, seed 0); study in qlf_dob.study.json
controller: qlf_dob
k1: 37.93306461405147
k2: 1.49657509732171
k3: 148.62568242196804
k4: 1957.1609278231413
W1: 229982.724115729
W3: 0.11368940614679093
W4: 82522789000.5396
K_d: 17.015501123693273
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
