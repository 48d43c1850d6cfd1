# The default's training-only shaping (the schema's values, cascade_rl/config/training.py
# ShapingConfig; docs/transfer.md): the training cost also counts a step whose position 1 s
# ahead at the current velocity crosses the tightened wall (slow down before the wall, gentler
# the closer), and a reward of -0.5 per m of distance to the curriculum anchor (a dense pull
# into the safe part of the goal ball). Evaluation uses the true task.
