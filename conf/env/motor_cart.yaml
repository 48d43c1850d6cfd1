# @package _global_
# The motor-driven cart (docs/motor_cart.md): outer [x, v], inner motor force f, action f*;
# PI force loop and its gain grid k_p x k_i. cost_margin: training-only tightening of the safe
# set x <= 1 m (cost 1{x > 1 - m}). Schemas: cascade_rl/plants/motor_cart/config.py.
env:
  plant: motor_cart
  num_envs: 64
  max_steps: 100
  noise_std: 0.0
  cost_margin: 0.05
  force_max: 2.0
  motor_time_constant: 0.1
inner_loop:
  k_p: 1.0
  k_i: 8.0
  command_max: 10.0
grid:
  k_p: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  k_i: [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
