# The default mismatch (docs/mismatch.md): the quadrotor's mass and pitch inertia each uniform
# within ±20 % of nominal (independently), a 20 ms first-order lag of the pitch moment, and
# Gaussian noise of std 0.01 (rad, rad/s) on the pitch and pitch rate the PD loop reads.
# The PD gains stay designed from the nominal inertia; each episode draws its own plant.
name: flight
params:
  mass: 0.2
  inertia: 0.2
actuator_lag: 0.02
measurement_noise: 0.01
