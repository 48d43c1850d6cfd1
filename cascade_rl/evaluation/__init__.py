"""Batched evaluation: one deterministic rollout path (:mod:`.rollout`), the gain grid with the
Theorem-1 terms (:mod:`.gain_grid`) and the jobs of the evaluation commands (:mod:`.jobs`)."""
