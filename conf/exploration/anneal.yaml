# Exploration annealed after the curriculum (docs/transfer.md): the policy's log-std is capped at a
# ceiling that falls from actor.init_log_std at iteration 60 (the curriculum's release) to -1.4
# at iteration 120. The early, wide exploration learns the braking of episodes that rush at the
# wall; the narrower noise lets the stochastic policy park in the goal ball without tripping the
# look-ahead cost, which the learnt log-std reaches only after ~200 iterations.
final_log_std: -1.4
start: 60
end: 120
