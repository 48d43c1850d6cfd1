# A second constraint E sum_t |theta*_t - theta*_{t-1}| <= d_max (rad per episode, 0.08 by
# default) with its own multiplier lambda_2, stepped on the relative error (D - d_max) / d_max
# (normalize): up by lr_up times it when D > d_max, down by lr times it otherwise, so it reaches
# d_max within the default budget (with the absolute step of 0.05 it moved ~1e-3 per iteration
# near d_max). penalize=policy (the default): lambda_2 T mean_t |theta*(s_t) - theta*(s_{t-1})|
# of the deterministic reference at the collected states in the actor loss; penalize=reward:
# the penalised reward r - lambda_1 c - lambda_2 |theta*_t - theta*_{t-1}| of the sampled
# references. measure: the D the multiplier sees (deterministic reference at the collected
# states, the default, or the sampled references: about 60x larger with the default
# exploration). docs/certify.md.
kind: lagrangian
lr: 0.1
lr_up: 1.0
normalize: true
