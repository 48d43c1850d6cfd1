# No exploration schedule: the policy learns its own log-std (from actor.init_log_std).
final_log_std: null
start: 0
end: 1
