"""The reference-variation constraint of training (``cfg.constraint``, ``docs/certify.md``):
the per-step increments ``|r_t - r_{t-1}|`` of the policy's reference, as a reward penalty, a
second Lagrangian constraint beside the cost, or a term on the policy's deterministic reference.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["reference_increments", "ReferenceConstraint"]


def reference_increments(reference: torch.Tensor,
                         traj_ids: torch.Tensor | None = None) -> torch.Tensor:
    """Per-step reference variation ``|r_t - r_{t-1}|`` along the last dim ``[..., T]``.

    0 at ``t = 0`` and wherever ``traj_ids`` changes (a new episode starts), so that the sum over
    an episode is its ``sum_{t>=1} |r_t - r_{t-1}|`` (Theorem 1's ``D`` before the expectation).

    Examples:
        >>> reference_increments(torch.tensor([[0.0, 0.1, -0.1, -0.1]]))
        tensor([[0.0000, 0.1000, 0.2000, 0.0000]])
        >>> reference_increments(torch.tensor([0.0, 0.1, 0.5]), torch.tensor([0, 0, 1]))
        tensor([0.0000, 0.1000, 0.0000])
    """
    inc = torch.zeros_like(reference)
    inc[..., 1:] = (reference[..., 1:] - reference[..., :-1]).abs()
    if traj_ids is not None:
        new = traj_ids[..., 1:] != traj_ids[..., :-1]
        inc[..., 1:] = torch.where(new, torch.zeros_like(inc[..., 1:]), inc[..., 1:])
    return inc


class ReferenceConstraint:
    """The trainer's reference-variation control (``cfg.constraint``): what the collected
    batch gets before the update and the policy-side smoothness term of the update.

    A base of :class:`~cascade_rl.training.trainer.PPOLagrangianTrainer`; reads its ``cfg``,
    ``plant``, ``actor`` and ``multiplier``.
    """

    def _reference_costs(self, batch: TensorDictBase, cost: torch.Tensor) -> dict:
        """Reference-variation control (``cfg.constraint``), before the update.

        Writes the per-step ``|r_t - r_{t-1}|`` of the collected (sampled) inner references
        into ``batch`` for the loss: with the fixed coefficient as ``("next", "reward_penalty")``
        (``kind="penalty"``), or beside the cost as ``("next", "constraint_costs")`` ``[..., 2]``
        (``kind="lagrangian"``). Returns metrics; ``"_reference_estimate"`` is the ``D`` the
        second multiplier is updated with (``constraint.measure``).
        """
        con = self.cfg.constraint
        if con.kind == "none":
            return {}
        idx, bounds = self.plant.physics.reference_index, self.plant.reference_bounds(self.cfg.env)
        traj = batch.get(("collector", "traj_ids"), None)
        inc = reference_increments(batch.get("action")[..., idx].clamp(*bounds), traj)
        out = {"train/reference_variation": inc.sum(-1).mean().item()}
        if con.penalize == "policy":  # the previous state of every step, itself at a reset
            obs = batch.get("observation")
            prev = torch.cat([obs[..., :1, :], obs[..., :-1, :]], dim=-2)
            if traj is not None:
                new = torch.ones_like(traj, dtype=torch.bool)
                new[..., 1:] = traj[..., 1:] != traj[..., :-1]
                prev = torch.where(new[..., None], obs, prev)
            batch.set("prev_observation", prev)
            inc_reward = torch.zeros_like(inc)
        else:
            inc_reward = inc
        if con.kind == "penalty":
            if con.penalize == "reward":
                batch.set(("next", "reward_penalty"), (con.coeff * inc).unsqueeze(-1))
            return out
        batch.set(("next", "constraint_costs"), torch.stack([cost, inc_reward], -1))
        estimate = out["train/reference_variation"]
        if con.measure == "deterministic":
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                det = self.actor(batch.select("observation").clone()).get("action")[..., idx]
            estimate = reference_increments(det.clamp(*bounds), traj).sum(-1).mean().item()
            out["train/reference_variation_deterministic"] = estimate
        out["train/lambda_reference"] = self.multiplier.lambda_[1].item()
        out["_reference_estimate"] = estimate
        return out

    def _smoothness_coeff(self) -> float | None:
        """The coefficient of the policy-side reference-variation term (``None``: not used)."""
        con = self.cfg.constraint
        if con.kind == "none" or con.penalize != "policy":
            return None
        return con.coeff if con.kind == "penalty" else self.multiplier.lambda_[1].item()

    def _reference_smoothness(self, minibatch: TensorDictBase) -> torch.Tensor:
        """``T * mean |r(s_t) - r(s_{t-1})|`` of the *deterministic* inner reference over
        the minibatch's steps (differentiable; a per-episode D), ``constraint.penalize=policy``.
        """
        idx = self.plant.physics.reference_index
        obs = torch.cat([minibatch.get("observation"), minibatch.get("prev_observation")])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            ref = self.actor(TensorDict({"observation": obs}, obs.shape[:-1])).get("action")
        cur, prev = ref[..., idx].chunk(2)
        return (cur - prev).abs().mean() * self.cfg.env.max_steps
