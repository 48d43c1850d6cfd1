# No reference-variation control (the default, the schema's kind=none): the multiplier has one
# constraint, the cost.
