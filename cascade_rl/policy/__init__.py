"""The policy: its network (:mod:`~cascade_rl.policy.network`), its distribution
(:mod:`~cascade_rl.policy.distribution`) and its file (:mod:`~cascade_rl.policy.file`), below
both training (which makes and saves it) and evaluation (which loads and runs it)."""
