# The policy may use the env's whole action range (the quadrotor's +-0.5 rad pitch), as in the paper.
hidden: [64, 64]
activation: tanh
init_log_std: -0.5
output_bound: null
