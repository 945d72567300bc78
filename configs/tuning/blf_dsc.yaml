# Search box of `ehagym tune --controller blf_dsc`. Controller units mm, MPa, s, V. Log-uniform;
# the dimensions shared with qlf_dob have the same box. `tau` is the time constant of the three
# dynamic-surface filters [s]; `k_theta_scale` multiplies the per-actuator adaptation gains of the
# default arm config (k_theta_i = W_i E[r_i^2] T_a / k_i, docs/controllers.md) [-].
controller: blf_dsc
params:
  k1: {low: 1.0, high: 2000.0, log: true}
  k2: {low: 1.0, high: 2000.0, log: true}
  k3: {low: 1.0, high: 2000.0, log: true}
  k4: {low: 0.1, high: 2000.0, log: true}
  W1: {low: 1.0e-2, high: 1.0e+6, log: true}
  W3: {low: 1.0e-2, high: 1.0e+11, log: true}
  W4: {low: 1.0e+2, high: 1.0e+15, log: true}
  K_d: {low: 1.0e-2, high: 2000.0, log: true}
  tau: {low: 2.5e-4, high: 0.1, log: true}
  k_theta_scale: {low: 1.0e-4, high: 1.0e+4, log: true}
  m_model: {choices: [paper, reflected]}
structural_edges:
  k1.high: "k1 dt <= 2 at the 1 ms control period"
  k2.high: "k2 dt <= 2 at the 1 ms control period"
  k3.high: "k3 dt <= 2 at the 1 ms control period"
  k4.high: "k4 dt <= 2 at the 1 ms control period"
  K_d.high: "K_d dt <= 2 at the 1 ms control period"
  tau.low: "tau >= dt / 4: a filter faster than a quarter of the 1 ms control period is not resolved"
