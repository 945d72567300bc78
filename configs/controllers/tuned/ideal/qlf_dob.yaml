# qlf_dob: the verdict protocol's winner in setting ideal (restart 4, slot 190; 5 restarts x 200 trials; selection J 1579.32 on 96 plants)
controller: qlf_dob
k1: 38.37979272668794
k2: 3.5810167262140133
k3: 1130.535821073914
k4: 0.15945030975098307
W1: 0.09124275158240337
W3: 758972.8031384214
W4: 269797395.2831417
K_d: 28.505897648107318
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
