# @package _global_
# The motor-driven cart (docs/motor_cart.md): outer [x, v], inner motor force f, action f*;
# PI force loop and its gain grid k_p x k_i. The env and inner_loop values are the schemas'
# (cascade_rl/plants/motor_cart/config.py); this file sets the training margin and the grid.
defaults:
  - /plant_defaults/motor_cart
  - _self_
env:
  # training-only tightening of the safe set x <= 1 m (cost 1{x > 1 - m})
  cost_margin: 0.05
grid:
  k_p: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  k_i: [0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
