# The planar quadrotor (SPEC §1-§2). cost_margin: training-only tightening of p_x <= 9 (m).
name: quadrotor
num_envs: 64
max_steps: 200
dF_max: 5.0
theta_max: 0.5
noise_std: 0.0
cost_margin: 0.05
