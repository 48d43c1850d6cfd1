# The motor-driven cart (docs/motor_cart.md): outer [x, v], inner motor force f, action f*.
# cost_margin: training-only tightening of the safe set x <= 1 m (cost 1{x > 1 - m}).
name: motor_cart
num_envs: 64
max_steps: 100
noise_std: 0.0
cost_margin: 0.05
force_max: 2.0
motor_time_constant: 0.1
