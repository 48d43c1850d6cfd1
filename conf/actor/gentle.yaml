# A gentle outer loop: the policy's own pitch reference is tanh-squashed into +-0.1 rad (SPEC §7).
hidden: [64, 64]
activation: tanh
init_log_std: -0.5
dF_bound: 5.0
theta_bound: 0.1
