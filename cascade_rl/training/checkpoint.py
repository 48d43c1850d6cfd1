"""Training checkpoints (``checkpoint.pt``, written by the trainer): plain data read with
:func:`~cascade_rl.policy.file.load_checkpoint` (``weights_only=True``: no code runs).

The policy file (:func:`save_policy`, :func:`load_policy`, :func:`load_eval_policy`,
:class:`DeterministicPolicy`) lives in :mod:`cascade_rl.policy.file`, below training and
evaluation; its names are re-exported here for the old import path.
"""

from __future__ import annotations

from cascade_rl.policy.file import (
    POLICY_FORMAT,
    DeterministicPolicy,
    check_policy_fits,
    load_checkpoint,
    load_eval_policy,
    load_policy,
    save_policy,
)

__all__ = ["load_checkpoint", "save_policy", "load_policy", "load_eval_policy",
           "check_policy_fits", "DeterministicPolicy", "POLICY_FORMAT"]
