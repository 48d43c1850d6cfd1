# The default (the schema's values, cascade_rl/config/training.py AlgoConfig): PPO-Lagrangian
# with the paper's gamma and clip; the rest our documented defaults. The actor lr is twice the
# paper's 4e-4 (docs/transfer.md): the default trains in 155-240 iterations instead of 195-290,
# with the same task and transfer figures (algo=paper keeps 4e-4).
