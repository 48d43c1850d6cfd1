# The default (the schema's values, cascade_rl/config/training.py LagrangianConfig): dual
# ascent that rises fast when C > delta (step lr_up 1.5) and falls with the paper's 0.02
# (docs/spec.md §7). No cap: capped at 2 (lambda_max=2) one seed in six learnt to trade
# violations for the goal bonus (reduced failure 0.47, docs/transfer.md), the paper-faithful
# failure mode.
