# Dual ascent that rises fast when C > delta (step 1.5) and falls with the paper's 0.02 (docs/spec.md §7),
# capped at 2: early violations (exploration near the wall) otherwise leave lambda at 3-6 for the
# whole run, since it falls by ~5e-4 per iteration, and the policy stays timid (docs/transfer.md).
mode: dual_ascent
delta: 0.025
lambda_0: 1.0
lr: 0.02
lr_up: 1.5
lambda_max: 2.0
