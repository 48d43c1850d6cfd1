# PPO-Lagrangian with the paper's gamma and clip; the rest our documented defaults. The actor lr is
# twice the paper's 4e-4 (docs/transfer.md): the default trains in 155-240 iterations instead of
# 195-290, with the same task and transfer figures (algo=paper keeps 4e-4).
name: ppo_lagrangian
loss_mode: penalized_reward
iterations: 400
gamma: 0.994
lmbda: 0.95
lr: 8.0e-4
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
