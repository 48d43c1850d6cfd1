# The nominal plant: no mismatch (the schema's defaults, cascade_rl/config/mismatch.py).
