"""PPO-Lagrangian: TorchRL's ``ClipPPOLoss`` and ``GAE`` with a Lagrange-multiplier cost term."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, LossModule
from torchrl.objectives.value import GAE

from cascade_rl.objectives.lagrangian import LagrangeMultiplier

__all__ = ["PPOLagrangianLoss", "MODES"]

MODES = ("penalized_reward", "cost_critic")


class PPOLagrangianLoss(LossModule):
    """Clipped PPO on the Lagrangian ``r - lambda c`` of a constrained MDP.

    Two ways to build the advantage (``mode``):

    - ``"penalized_reward"`` (the paper): one critic and one GAE on
      ``reward_scale * (r - lambda c)``, written to ``("next", "penalized_reward")``;
    - ``"cost_critic"``: a reward critic and a cost critic, each with its own GAE, combined as
      ``A = (A_r - lambda A_c) / (1 + lambda)``.

    ``lambda`` is read from ``multiplier`` when :meth:`compute_advantage` runs, so it stays fixed
    within an iteration; the multiplier is updated by the training loop from the iteration's
    cost estimate. The actor and critic terms come from TorchRL's :class:`ClipPPOLoss`.

    Several constraints (a multiplier with ``n > 1``, ``"penalized_reward"`` mode only): the
    batch carries their per-step costs as ``("next", "constraint_costs")`` ``[*B, T, n]`` and the
    penalised reward is ``r - sum_i lambda_i c_i`` (:meth:`LagrangeMultiplier.penalty`). A fixed,
    multiplier-free penalty (e.g. the reference variation in penalty form) is read from
    ``("next", "reward_penalty")`` ``[*B, T, 1]`` when the batch has it and subtracted as well.

    Args:
        actor (ProbabilisticActor): the policy (``"observation" -> "action"``, with log-prob).
        critic (ValueOperator): reward (or penalized-reward) critic writing ``"state_value"``.
        multiplier (LagrangeMultiplier): one constraint (or several, see above).

    Keyword Args:
        cost_critic (ValueOperator, optional): writes ``"cost_value"``; required in
            ``"cost_critic"`` mode.
        mode (str): ``"penalized_reward"`` (default) or ``"cost_critic"``.
        gamma (float): discount. Defaults to 0.994 (paper).
        lmbda (float): GAE lambda. Defaults to 0.95.
        clip_epsilon (float): PPO clip. Defaults to 0.05 (paper).
        entropy_coeff (float): Defaults to 0.0.
        critic_coeff (float): Defaults to 0.5.
        reward_scale (float): rewards and costs are multiplied by this before GAE so value
            targets stay O(1-10) (our value-target normalisation). Defaults to 0.05.
        normalize_advantage (bool): per-minibatch advantage normalisation. Defaults to True.

    The output of :meth:`forward` is a tensordict of named terms: ``loss_objective``,
    ``loss_critic``, ``loss_entropy`` (and ``loss_cost_critic``), plus ``entropy``, ``kl_approx``,
    ``clip_fraction`` for logging.
    """

    def __init__(
        self,
        actor: ProbabilisticActor,
        critic: ValueOperator,
        multiplier: LagrangeMultiplier,
        *,
        cost_critic: ValueOperator | None = None,
        mode: str = "penalized_reward",
        gamma: float = 0.994,
        lmbda: float = 0.95,
        clip_epsilon: float = 0.05,
        entropy_coeff: float = 0.0,
        critic_coeff: float = 0.5,
        reward_scale: float = 0.05,
        normalize_advantage: bool = True,
    ):
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "cost_critic" and cost_critic is None:
            raise ValueError("mode='cost_critic' needs a cost_critic")
        if mode == "cost_critic" and multiplier.n != 1:
            raise ValueError(f"mode='cost_critic' supports one constraint, the multiplier has "
                             f"n={multiplier.n}; use mode='penalized_reward'")
        for name, value, lo, hi in (("gamma", gamma, 0.0, 1.0), ("lmbda", lmbda, 0.0, 1.0),
                                    ("clip_epsilon", clip_epsilon, 0.0, 1.0)):
            if not lo < value <= hi:
                raise ValueError(f"{name} must be in ({lo}, {hi}], got {value}")
        if not reward_scale > 0:
            raise ValueError(f"reward_scale must be > 0, got {reward_scale}")
        self.mode = mode
        self.multiplier = multiplier
        self.reward_scale = float(reward_scale)
        self.ppo = ClipPPOLoss(
            actor,
            critic,
            clip_epsilon=clip_epsilon,
            # a tanh-squashed normal has no closed-form entropy: ClipPPOLoss would sample it every
            # minibatch; skip that when it is not in the loss (the log-std is logged instead)
            entropy_bonus=entropy_coeff > 0,
            entropy_coeff=entropy_coeff if entropy_coeff > 0 else None,
            critic_coeff=critic_coeff,
            loss_critic_type="l2",
            normalize_advantage=normalize_advantage,
            # the actor and critic as they are: their parameters are what the optimisers step,
            # and swapping functional copies in and out costs ~0.3 ms per minibatch
            functional=False,
        )
        self.gae = GAE(gamma=gamma, lmbda=lmbda, value_network=critic, average_gae=False)
        self.cost_critic = cost_critic
        self.critic_coeff = critic_coeff
        if mode == "penalized_reward":
            self.gae.set_keys(reward="penalized_reward")
        else:
            self.cost_gae = GAE(gamma=gamma, lmbda=lmbda, value_network=cost_critic,
                                average_gae=False)
            self.cost_gae.set_keys(reward="scaled_cost", value="cost_value",
                                   advantage="cost_advantage", value_target="cost_value_target")
            self.gae.set_keys(reward="scaled_reward")

    @property
    def actor(self) -> ProbabilisticActor:
        return self.ppo.actor_network

    @torch.no_grad()
    def compute_advantage(self, batch: TensorDictBase) -> TensorDictBase:
        """Writes ``"advantage"`` and ``"value_target"`` (and the cost ones) into ``batch``.

        Args:
            batch (TensorDictBase): ``[*B, T]`` rollout with ``("next", "reward")`` and
                ``("next", "cost")`` (and ``("next", "constraint_costs")`` for ``n > 1``
                constraints, optionally ``("next", "reward_penalty")``); time is the last
                batch dim.
        """
        lam = self.multiplier.lambda_.to(batch.device).squeeze(-1)
        reward, cost = batch.get(("next", "reward")), batch.get(("next", "cost"))
        fixed = batch.get(("next", "reward_penalty"), None)
        if fixed is not None:
            reward = reward - fixed
        if self.mode == "penalized_reward":
            if self.multiplier.n == 1:
                penalty = lam * cost
            else:
                costs = batch.get(("next", "constraint_costs"), None)
                if costs is None or costs.shape[-1] != self.multiplier.n:
                    raise KeyError(f"{self.multiplier.n} constraints need their per-step costs "
                                   "as ('next', 'constraint_costs') [..., n] in the batch")
                penalty = self.multiplier.penalty(costs).unsqueeze(-1)
            batch.set(("next", "penalized_reward"), self.reward_scale * (reward - penalty))
            self.gae(batch)
        else:
            batch.set(("next", "scaled_reward"), self.reward_scale * reward)
            batch.set(("next", "scaled_cost"), self.reward_scale * cost)
            self.gae(batch)
            self.cost_gae(batch)
            adv = (batch.get("advantage") - lam * batch.get("cost_advantage")) / (1.0 + lam)
            batch.set("advantage", adv)
        return batch

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.ppo(tensordict)
        terms = {k: out.get(k) for k in ("loss_objective", "loss_critic", "loss_entropy")
                 if k in out.keys()}
        for k in ("entropy", "kl_approx", "clip_fraction", "explained_variance"):
            if k in out.keys():
                terms[k] = out.get(k).detach()
        if self.mode == "cost_critic":
            pred = self.cost_critic(tensordict.select("observation").clone()).get("cost_value")
            target = tensordict.get("cost_value_target")
            terms["loss_cost_critic"] = self.critic_coeff * (pred - target).pow(2).mean()
        return TensorDict(terms, batch_size=[])
