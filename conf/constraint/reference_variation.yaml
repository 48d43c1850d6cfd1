# A second constraint E sum_t |theta*_t - theta*_{t-1}| <= d_max (rad per episode) with its own
# multiplier lambda_2 (dual ascent from lambda_0 with step lr; lr_up when D > d_max).
# penalize: policy = lambda_2 T mean_t |theta*(s_t) - theta*(s_{t-1})| of the deterministic
# reference at the collected states in the actor loss; reward = the penalised reward
# r - lambda_1 c - lambda_2 |theta*_t - theta*_{t-1}| of the sampled references.
# measure: the D the multiplier sees (deterministic reference at the collected states, or the
# sampled references: about 60x larger with the default exploration). docs/certify.md.
kind: lagrangian
d_max: 0.08
lambda_0: 0.0
lr: 0.05
lr_up: null
lambda_max: null
measure: deterministic
penalize: policy
