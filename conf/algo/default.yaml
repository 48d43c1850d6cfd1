# PPO-Lagrangian with the paper's gamma, lr and clip; the rest our documented defaults.
name: ppo_lagrangian
loss_mode: penalized_reward
iterations: 400
gamma: 0.994
lmbda: 0.95
lr: 4.0e-4
critic_lr: 1.0e-3
clip_epsilon: 0.05
epochs: 5
minibatch_size: 1600
entropy_coeff: 0.0
critic_coeff: 0.5
max_grad_norm: 0.5
reward_scale: 0.05
normalize_advantage: true
early_stop: true
