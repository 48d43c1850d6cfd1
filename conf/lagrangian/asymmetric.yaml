# Dual ascent that rises fast when C > delta (step 1.5) and falls with the paper's 0.02 (docs/spec.md §7).
mode: dual_ascent
delta: 0.025
lambda_0: 1.0
lr: 0.02
lr_up: 1.5
lambda_max: null
