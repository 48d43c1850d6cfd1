# The policy may use the env's whole pitch range (+-0.5 rad), as in the paper.
hidden: [64, 64]
activation: tanh
init_log_std: -0.5
dF_bound: 5.0
theta_bound: 0.5
