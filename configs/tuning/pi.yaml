# Search box of `ehagym tune --controller pi` (SI units: V/m, V/(m s)). Log-uniform.
controller: pi
params:
  k_p: {low: 1.0, high: 1.0e+5, log: true}      # proportional gain [V/m]
  k_i: {low: 1.0e-2, high: 1.0e+6, log: true}   # integral gain [V/(m s)]
structural_edges: {}
