# qlf_dob: the verdict protocol's winner in setting bench (restart 1, slot 104; 5 restarts x 200 trials; selection J 1478.6 on 96 plants)
controller: qlf_dob
k1: 63.502765938044135
k2: 8.026648381124614
k3: 2.8200587214866686
k4: 1477.8507929280322
W1: 2.34588579682547
W3: 6147130971.028645
W4: 231607116736753.72
K_d: 0.9086838296601896
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
