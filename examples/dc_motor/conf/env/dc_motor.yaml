# @package _global_
# A DC motor (examples/dc_motor/dc_motor_plant.py): outer speed w (rad/s), inner armature
# current i (A) with a PI current loop and back-EMF feed-forward; the policy commands i*.
# Select it with: hydra.searchpath=[file://examples/dc_motor/conf] env=dc_motor
# (and examples/dc_motor on PYTHONPATH so that env.plant imports).
env:
  plant: dc_motor_plant.DCMotorPlant
  num_envs: 64
  max_steps: 100
  noise_std: 0.0
  cost_margin: 0.5
  current_max: 2.0
inner_loop:
  k_p: 5.0
  k_i: 20.0
  voltage_max: 24.0
grid:
  k_p: [0.5, 1.0, 2.0, 5.0, 10.0]
  k_i: [1.0, 5.0, 20.0, 50.0]
