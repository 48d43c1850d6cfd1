# No reference-variation control (the default): the multiplier has one constraint, the cost.
kind: none
