"""The policy: its network (:mod:`~cascade_rl.policy.network`), its distribution
(:mod:`~cascade_rl.policy.distribution`) and its file (:mod:`~cascade_rl.policy.file`), below
both training (which makes and saves it) and evaluation (which loads and runs it)."""

from cascade_rl.policy.distribution import ScaledTanhNormal
from cascade_rl.policy.file import DeterministicPolicy, load_eval_policy, load_policy, save_policy
from cascade_rl.policy.network import TensorActor, actor_parts, make_actor, make_critic

__all__ = ["ScaledTanhNormal", "DeterministicPolicy", "load_eval_policy", "load_policy",
           "save_policy", "TensorActor", "actor_parts", "make_actor", "make_critic"]
