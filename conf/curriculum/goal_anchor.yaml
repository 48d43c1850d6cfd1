# The default (the schema's values, cascade_rl/config/training.py CurriculumConfig): start
# episodes near a point strictly inside the safe part of the goal ball, then release.
# anchor null: the plant's own point (its task's anchor).
