# Search box of `ehagym tune --controller qlf_dob`. Controller units mm, MPa, s, V (the config's
# length_unit / pressure_unit). Log-uniform; the dimensions shared with blf_dsc have the same box.
controller: qlf_dob
params:
  k1: {low: 1.0, high: 2000.0, log: true}       # [1/s]
  k2: {low: 1.0, high: 2000.0, log: true}
  k3: {low: 1.0, high: 2000.0, log: true}
  k4: {low: 0.1, high: 2000.0, log: true}
  W1: {low: 1.0e-2, high: 1.0e+6, log: true}
  W3: {low: 1.0e-2, high: 1.0e+11, log: true}
  W4: {low: 1.0e+2, high: 1.0e+15, log: true}
  K_d: {low: 1.0e-2, high: 2000.0, log: true}   # disturbance-observer gain [1/s]
  m_model: {choices: [paper, reflected]}        # m_1f/m_2f of the paper, or the arm's reflected inertia
# Edges fixed by the sampled-data loop, declared before any study: a first-order error or
# observer pole k at the 1 ms control period is resolved only for k dt <= 2.
structural_edges:
  k1.high: "k1 dt <= 2 at the 1 ms control period"
  k2.high: "k2 dt <= 2 at the 1 ms control period"
  k3.high: "k3 dt <= 2 at the 1 ms control period"
  k4.high: "k4 dt <= 2 at the 1 ms control period"
  K_d.high: "K_d dt <= 2 at the 1 ms control period"
