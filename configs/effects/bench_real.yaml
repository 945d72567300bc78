# The bench_real preset's effects: fitted on the PI row of Table II by `ehagym calibrate`
# (docs/results/bench_real/calibration.json); sensors: bench.
coulomb_force: 16.517967904423408
static_force: 22.023957205897876
stribeck_velocity: 0.005
friction_smoothing: 0.001
spool_frequency: 499.5876136507484
spool_damping: 0.7
pump_flow: 0.0003238369800756442
supply_volume: 0.0002
accumulator_volume: 0.0
relief_gain: 8.095924501891106e-10
dead_band: 0.0034625210549790826
hysteresis: 0.02
actuation_delay: 1
measurement_delay: 1
