# qlf_dob: the verdict protocol's winner in setting bench_real (restart 1, slot 79; 3 restarts x 100 trials; selection J 2492.29 on 96 plants)
controller: qlf_dob
k1: 1.7296956497790796
k2: 389.15757420670855
k3: 1203.6106137107465
k4: 1315.8857577614272
W1: 9.748369672394167
W3: 81205992555.9672
W4: 493670289017.949
K_d: 711.6091642163381
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
