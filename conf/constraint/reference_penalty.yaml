# Penalty form: a fixed coefficient on the reference variation, no second multiplier.
# penalize: policy = coeff T mean_t |theta*(s_t) - theta*(s_{t-1})| in the actor loss;
# reward = r - lambda c - coeff |theta*_t - theta*_{t-1}| (sampled). docs/certify.md.
kind: penalty
coeff: 1.0
