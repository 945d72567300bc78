# qlf_dob: the verdict protocol's winner in setting bench_real (restart 1, slot 98; 3 restarts x 100 trials; selection J 2693.1 on 96 plants)
controller: qlf_dob
k1: 1.7719412555119125
k2: 10.55865412740625
k3: 1855.4242260302585
k4: 217.15243776051003
W1: 0.029587582284126657
W3: 37928555067.14302
W4: 57594334231355.15
K_d: 1136.7265702580298
m_model: null
per_actuator:
- m_model: 256.69635487546986
- m_model: 50.24690512539568
