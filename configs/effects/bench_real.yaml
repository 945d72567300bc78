# The bench_real preset's effects: fitted on the PI row of Table II by `ehagym calibrate`
# (docs/results/bench_real/calibration.json); sensors: bench.
coulomb_force: 28.06313987701844
static_force: 37.41751983602458
stribeck_velocity: 0.005
friction_smoothing: 0.001
spool_frequency: 368.1720030313977
spool_damping: 0.7
pump_flow: 0.0002902464130401528
supply_volume: 0.0002
accumulator_volume: 0.0
relief_gain: 1.0e-10
dead_band: 0.03327908053113665
hysteresis: 0.02
actuation_delay: 1
measurement_delay: 1
