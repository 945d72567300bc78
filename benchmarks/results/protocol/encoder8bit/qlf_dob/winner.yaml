# qlf_dob: the verdict protocol's winner in setting encoder8bit (restart 1, slot 146; 5 restarts x 200 trials; selection J 2596.04 on 96 plants)
controller: qlf_dob
k1: 1.8475885982139357
k2: 570.0450444738793
k3: 4.757624275796525
k4: 590.9036960023374
W1: 28.32109384338195
W3: 87494634658.56274
W4: 1109480470719.7588
K_d: 1298.9720880244338
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
