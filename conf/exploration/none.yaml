# No exploration schedule (the default, the schema's values): the policy learns its own
# log-std (from actor.init_log_std).
