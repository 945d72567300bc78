# Plant parameters of the paper (Table I) and every assumption this project adds.
# SI units throughout; pressures are gauge. Loaded into frozen, range-checked dataclasses
# (ehagym.physics.params.EHAParams, ehagym.physics.arm.ArmParams): an unknown key, a wrong type or
# an out-of-range value is an error naming the key and the allowed range.

eha:                       # one single-rod EHA, eq. (6); the single-EHA env uses it as is
  # --- Table I -----------------------------------------------------------------------------
  m: 3.511                 # kg, moving mass (m_1f)
  K: 1000.0                # N/m, load spring
  b: 2200.0                # N s/m, viscous damping (nominal theta_1)
  A_a: 2.01e-4             # m^2, cap side
  A_b: 1.25e-4             # m^2, rod side
  V_t: 3.417e-5            # m^3, total chamber volume at mid-stroke
  beta_e: 2.2e8            # Pa, bulk modulus (nominal theta_2)
  C_tl: 2.5e-11            # m^3/(s Pa), total leakage
  C_d: 0.62                # -, discharge coefficient
  w: 0.024                 # m, area gradient
  rho: 800.0               # kg/m^3
  K_sv: 7.9e-4             # m/V, servo-valve gain
  T_sv: 0.012              # s, servo-valve time constant
  x_vmax: 7.9e-3           # m, spool travel limit
  p_s: 40.0e5              # Pa, supply (gauge)
  p_r: 2.0e5               # Pa, return (gauge)
  L_max: 0.058             # m, usable stroke window (references stay within +-L_max/2)
  # --- assumptions (docs/physics.md) --------------------------------------------------------
  u_max: 10.0              # V, valve input limit (D633: +-10 V)
  stroke: 0.080            # m, physical stroke (Hoerbiger LB6-1610-0080); end stops at +-40 mm
  dp_cr: 1.0e4             # Pa, laminar-transition pressure drop of the regularized orifice
  p_vap: -1.0e5            # Pa gauge, cavitation floor (about absolute vacuum)
  p_cav: 0.0               # Pa gauge, bulk modulus starts to fall below this
  k_stop: 2.0e7            # N/m, end-stop contact stiffness
  c_stop: 2.0e4            # N s/m, end-stop contact damping

arm:                       # two-link arm (docs/arm.md); actuators = eha with m -> m_rod, K -> 0
  l1: 0.25                 # m, upper arm length (assumption)
  l2: 0.25                 # m, forearm length (assumption)
  m1: 3.511                # kg, upper arm with what it carries (Table I m_1f)
  m2: 1.739                # kg, forearm (Table I m_2f)
  m_payload: 1.0           # kg, disc at the forearm tip (paper)
  r_payload: 0.05          # m, payload disc radius, inertia m r^2 / 2 (assumption)
  com1: 0.5                # -, CoM at mid-length (uniform bar, assumption)
  com2: 0.5
  gyr1: 0.08333333333333333  # -, I_com / (m l^2) = 1/12 (uniform bar, assumption)
  gyr2: 0.08333333333333333
  gravity: 9.81            # m/s^2
  m_rod: 0.15              # kg, piston + rod of each cylinder (assumption)
  shoulder:                # paper: a_1 = 0.322 m, b_1 = 0.045 m
    a: 0.322
    b: 0.045
    phi_mid_deg: 0.0
    q_mid_deg: -15.0
  elbow:                   # assumption (docs/arm.md)
    a: 0.20
    b: 0.045
    phi_mid_deg: -6.0
    q_mid_deg: -45.0

randomization:             # seeded plant draws (ehagym.scenario.randomization, docs/arm.md); uniform
                           # (the env's preset "default"; randomize="paper_bounds" widens b to 3000)
  b: [1500.0, 2500.0]             # N s/m, per actuator (paper bounds 1500-3000; above ~2660 the
                                  # forearm cannot follow the paper's reference at all)
  beta_e: [2.0e8, 3.0e8]          # Pa, per actuator (paper bounds)
  beta_e_C_tl: [5.0e-3, 6.0e-3]   # m^3/s, per actuator (paper bounds)
  beta_e_K_q: [1.0e5, 2.0e5]      # beta_e C_d w sqrt(2/rho), per actuator (paper bounds)
  m_payload: [0.5, 1.5]           # kg
  p_s_bar: [38.0, 42.0]           # bar, supply (both actuators)
  load_weights: [0.2, 0.2, 0.2, 0.2, 0.2]   # tip load: none, constant, step, sinusoid, smooth_random
  load_amplitude: 5.0             # N, per world axis
  load_frequency: [0.1, 2.0]      # Hz, sinusoid / smooth random
  horizon: 10.0                   # s, step times and feasibility check (references' common period)
