# The paper's task with no training margin.
name: quadrotor
num_envs: 64
max_steps: 200
dF_max: 5.0
theta_max: 0.5
noise_std: 0.0
cost_margin: 0.0
