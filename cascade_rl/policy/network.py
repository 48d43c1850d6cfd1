"""Policy and critics: TorchRL ``ProbabilisticActor`` and ``ValueOperator`` on ``"observation"``."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict
from tensordict.nn import ProbabilisticTensorDictModule, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from cascade_rl.policy.distribution import ScaledTanhNormal

__all__ = ["ObservationScaler", "make_actor", "make_critic", "GaussianHead", "actor_parts",
           "TensorActor"]

#: Default affine scaling: the quadrotor's outer state (centre of the arena, typical spread). The
#: plants pass their own (``PlantTask.obs_loc``/``obs_scale``, or loc 0 and scale 1; saved in
#: the policy file's spec); the default only serves policy files written before the spec had them.
OBS_LOC = (5.0, 0.0, 5.0, 0.0)
OBS_SCALE = (4.0, 1.5, 4.0, 1.5)


class ObservationScaler(nn.Module):
    """``(obs - loc) / scale`` with fixed buffers, so a saved policy carries its normalisation.

    Args:
        loc (sequence of float): per-entry offset. Defaults to the quadrotor arena's centre.
        scale (sequence of float): per-entry scale (> 0).
    """

    def __init__(self, loc: Sequence[float] = OBS_LOC, scale: Sequence[float] = OBS_SCALE):
        super().__init__()
        scale_t = torch.as_tensor(scale, dtype=torch.float32)
        if not bool((scale_t > 0).all()):
            raise ValueError(f"scale must be > 0, got {list(scale)}")
        self.register_buffer("loc", torch.as_tensor(loc, dtype=torch.float32))
        self.register_buffer("scale", scale_t)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.loc) / self.scale


class GaussianHead(nn.Module):
    """Maps features to ``(loc, scale)`` with a state-independent, learnable log-std.

    Args:
        action_dim (int): number of action entries.
        init_log_std (float): initial log standard deviation (pre-squash). Defaults to -0.5.
    """

    def __init__(self, action_dim: int, init_log_std: float = -0.5):
        super().__init__()
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))

    def forward(self, loc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        scale = self.log_std.clamp(-5.0, 2.0).exp().expand_as(loc)
        return loc, scale


def _mlp(in_dim: int, out_dim: int, hidden: Sequence[int], activation: str) -> nn.Module:
    act = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[activation]
    return MLP(in_features=in_dim, out_features=out_dim, num_cells=list(hidden),
               activation_class=act)


def make_actor(
    action_low: Sequence[float],
    action_high: Sequence[float],
    *,
    obs_dim: int = 4,
    hidden: Sequence[int] = (64, 64),
    activation: str = "tanh",
    init_log_std: float = -0.5,
    obs_loc: Sequence[float] = OBS_LOC,
    obs_scale: Sequence[float] = OBS_SCALE,
) -> ProbabilisticActor:
    """A tanh-squashed Gaussian policy ``"observation" -> "action"`` inside ``[low, high]``.

    The policy's own bounds may be tighter than the env's (e.g. ``theta* ∈ [-0.1, 0.1]`` rad for
    a gentle outer loop, docs/spec.md §7); the env keeps its physical bounds.

    Args:
        action_low (sequence of float): lower bound per action entry (e.g. ``[-5, -0.1]``).
        action_high (sequence of float): upper bound per action entry.

    Keyword Args:
        obs_dim (int): observation size. Defaults to 4.
        hidden (sequence of int): hidden layer sizes. Defaults to ``(64, 64)``.
        activation (str): ``"tanh"``, ``"relu"`` or ``"elu"``. Defaults to ``"tanh"``.
        init_log_std (float): initial exploration log-std (pre-squash). Defaults to -0.5.
        obs_loc, obs_scale: fixed observation normalisation.

    Examples:
        >>> from tensordict import TensorDict
        >>> actor = make_actor([-5.0, -0.1], [5.0, 0.1])
        >>> td = actor(TensorDict({"observation": torch.zeros(3, 4)}, [3]))
        >>> bool((td["action"][:, 1].abs() <= 0.1).all())
        True
    """
    low = torch.as_tensor(action_low, dtype=torch.float32)
    high = torch.as_tensor(action_high, dtype=torch.float32)
    if low.shape != high.shape or not bool((high > low).all()):
        raise ValueError(f"action bounds must satisfy low < high, got {low} and {high}")
    mlp = _mlp(obs_dim, low.numel(), hidden, activation)
    last = [m for m in mlp.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():  # start near hover, level pitch: action 0 (the box's centre if it is
        last.weight.mul_(0.01)  # symmetric; atanh of 0's place in an asymmetric box otherwise)
        zero = ((-low - high) / (high - low)).clamp(-0.999, 0.999)
        last.bias.copy_(torch.atanh(zero) if bool(((low < 0) & (high > 0)).all()) else 0.0)
    net = nn.Sequential(
        ObservationScaler(obs_loc, obs_scale), mlp, GaussianHead(low.numel(), init_log_std)
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        distribution_class=ScaledTanhNormal,  # TorchRL's TanhNormal's values, faster
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=True,
        default_interaction_type="deterministic",
    )


def make_critic(
    *,
    obs_dim: int = 4,
    hidden: Sequence[int] = (64, 64),
    activation: str = "tanh",
    out_key: str = "state_value",
    obs_loc: Sequence[float] = OBS_LOC,
    obs_scale: Sequence[float] = OBS_SCALE,
) -> ValueOperator:
    """A state-value critic ``"observation" -> out_key`` (``[*B, 1]``).

    Keyword Args:
        obs_dim, hidden, activation, obs_loc, obs_scale: as :func:`make_actor`.
        out_key (str): ``"state_value"`` for the reward critic, e.g. ``"cost_value"`` for a cost
            critic.
    """
    net = nn.Sequential(ObservationScaler(obs_loc, obs_scale),
                        _mlp(obs_dim, 1, hidden, activation))
    return ValueOperator(net, in_keys=["observation"], out_keys=[out_key])


def actor_parts(actor) -> tuple[nn.Module, ProbabilisticTensorDictModule] | None:
    """``(net, distribution module)`` of a :func:`make_actor` policy — the network
    ``observation -> (loc, scale)`` and the module that builds its distribution — for loops
    that run the policy on tensors (the collector, the evaluation rollout); ``None`` for any
    other policy (they run it as a module)."""
    if not isinstance(actor, ProbabilisticActor) or len(actor.module) != 2:
        return None
    head, prob = actor.module
    if not isinstance(head, TensorDictModule) or list(head.in_keys) != ["observation"] or \
            list(head.out_keys) != ["loc", "scale"] or list(prob.in_keys) != ["loc", "scale"]:
        return None
    # with or without the log-prob (``load_eval_policy`` switches it off: its action is the same)
    if list(prob.out_keys) not in (["action", "action_log_prob"], ["action"]) or \
            prob.num_samples is not None:
        return None
    return head.module, prob


class TensorActor:
    """A :func:`make_actor` policy run on tensors: ``obs -> (loc, scale, distribution)``.

    The network, then one distribution object built on the first call and given the new
    parameters on each later one (its own ``update``), with ``torch.distributions``' argument
    checks off (checks only, no value changes: a NaN output reaches the caller's finite check
    of the action). Its samples and deterministic sample are the actor module's, bit for bit,
    without the TensorDict plumbing per call.

    Args:
        actor: a :func:`make_actor` policy.

    Raises:
        ValueError: ``actor`` is not one (:func:`actor_parts` gives ``None``).
    """

    def __init__(self, actor):
        parts = actor_parts(actor)
        if parts is None:
            raise ValueError(f"TensorActor needs a make_actor policy, got {type(actor).__name__}")
        self.net, self.prob = parts
        self._dist = None

    def __call__(self, obs: torch.Tensor):
        loc, scale = self.net(obs)
        if self._dist is None or not hasattr(self._dist, "update"):
            self._dist = self.prob.get_dist(TensorDict({"loc": loc, "scale": scale},
                                                       loc.shape[:-1]))
            d = self._dist
            while d is not None:  # along a chain (TanhNormal -> Independent -> Normal)
                d._validate_args = False
                d = getattr(d, "base_dist", None)
        else:
            self._dist.update(loc, scale)
        return loc, scale, self._dist
