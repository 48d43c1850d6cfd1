# The paper's values only (gamma 0.994, lr 4e-4, clip 0.05); pair with lagrangian=dual_ascent,
# env=quadrotor_paper, actor=full_range, curriculum=none for the paper-faithful run.
name: ppo_lagrangian
loss_mode: penalized_reward
iterations: 400
gamma: 0.994
lmbda: 0.95
lr: 4.0e-4
critic_lr: 4.0e-4
clip_epsilon: 0.05
epochs: 5
minibatch_size: 1600
entropy_coeff: 0.0
critic_coeff: 0.5
max_grad_norm: 0.5
reward_scale: 0.05
normalize_advantage: true
early_stop: false
