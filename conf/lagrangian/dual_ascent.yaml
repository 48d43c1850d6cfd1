# The paper's projected dual ascent: lambda <- max(0, lambda + 0.02 (C - delta)), lambda_0 = 1.
mode: dual_ascent
delta: 0.025
lambda_0: 1.0
lr: 0.02
lr_up: null
lambda_max: null
