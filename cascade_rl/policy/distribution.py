"""A tanh-squashed Gaussian in a box, scored in closed form: the policy's distribution."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import distributions as D
from torch.distributions import constraints
from torch.distributions.utils import _standard_normal
from torchrl.modules.distributions.utils import safeatanh_noeps, safetanh_noeps

__all__ = ["ScaledTanhNormal"]

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_LOG_2 = math.log(2.0)


class ScaledTanhNormal(D.Distribution):
    """``a = mid + half * tanh(u)``, ``u ~ N(loc, scale)`` per entry, in the box ``[low, high]``.

    The values of TorchRL's :class:`~torchrl.modules.TanhNormal` (``low``/``high`` given, no
    ``tanh_loc``, ``safe_tanh``), bit for bit — samples from the same normal draws, log-probs,
    the deterministic sample (``tests/test_tanh_normal.py``) — without its transform chain:
    ``TanhNormal`` builds a ``TransformedDistribution`` with a composed tanh/affine transform
    whose inverse, Jacobian and argument checks cost ~1 ms per minibatch of the PPO loss and
    per collected step. Here the log-density is written out:

    ``log p(a) = sum_i [log N(u_i; loc_i, scale_i) - log(1 - tanh(u_i)^2) - log half_i]``,
    ``u = atanh((a - mid) / half)`` (clamped to ``1 - eps`` as TorchRL's safe tanh does).

    Args:
        loc (Tensor): ``[*B, A]`` pre-squash mean.
        scale (Tensor): ``[*B, A]`` pre-squash standard deviation (> 0).
        low (Tensor or float): ``[A]`` lower bound of the box. Defaults to -1.
        high (Tensor or float): ``[A]`` upper bound (> low). Defaults to 1.

    Examples:
        >>> d = ScaledTanhNormal(torch.zeros(3, 2), torch.ones(3, 2), torch.tensor([-5.0, -0.3]),
        ...                      torch.tensor([5.0, 0.1]))
        >>> d.deterministic_sample[0]
        tensor([ 0.0000, -0.1000])
        >>> d.log_prob(d.sample()).shape
        torch.Size([3])
    """

    arg_constraints = {"loc": constraints.real, "scale": constraints.positive}
    support = constraints.real  # as TanhNormal's (the box is enforced by the squash)
    has_rsample = True

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor,
                 low: torch.Tensor | float = -1.0, high: torch.Tensor | float = 1.0):
        low = torch.as_tensor(low, dtype=loc.dtype, device=loc.device)
        high = torch.as_tensor(high, dtype=loc.dtype, device=loc.device)
        if not bool((high > low).all()):
            raise ValueError(f"ScaledTanhNormal needs high > low, got low={low.tolist()} "
                             f"and high={high.tolist()}")
        self.low, self.high = low, high
        self._mid, self._half = (high + low) / 2, (high - low) / 2
        self._log_half = self._half.log()
        super().__init__(loc.shape[:-1], loc.shape[-1:], validate_args=False)
        self.update(loc, scale)

    def update(self, loc: torch.Tensor, scale: torch.Tensor) -> None:
        """New parameters (any batch shape) for the same box, as TorchRL's distributions offer
        collectors."""
        self.loc, self.scale = loc, scale
        self._batch_shape, self._event_shape = loc.shape[:-1], loc.shape[-1:]

    # ------------------------------------------------------------------------------ maps
    def _squash(self, u: torch.Tensor) -> torch.Tensor:
        if torch.is_grad_enabled() and u.requires_grad:  # TorchRL's gradient through the clamp
            y = safetanh_noeps(u)
        else:
            lim = 1.0 - torch.finfo(u.dtype).resolution
            y = u.tanh().clamp(-lim, lim)
        return self._mid + self._half * y

    def _unsquash(self, value: torch.Tensor) -> torch.Tensor:
        y = (value - self._mid) / self._half
        if torch.is_grad_enabled() and y.requires_grad:
            return safeatanh_noeps(y)
        lim = 1.0 - torch.finfo(y.dtype).resolution
        return y.clamp(-lim, lim).atanh()

    def _terms(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(sum log N(u), sum log|da/du|)`` over the action entries."""
        normal = -((u - self.loc) ** 2) / (2 * self.scale ** 2) - self.scale.log() - _LOG_SQRT_2PI
        jacobian = 2.0 * (_LOG_2 - u - F.softplus(-2.0 * u)) + self._log_half.expand(u.shape)
        return normal.sum(-1), jacobian.sum(-1)

    def _normal(self, sample_shape: torch.Size | tuple) -> torch.Tensor:
        shape = self._extended_shape(torch.Size(sample_shape))
        eps = _standard_normal(shape, dtype=self.loc.dtype, device=self.loc.device)
        return self.loc + eps * self.scale

    # ---------------------------------------------------------------------- Distribution
    def rsample(self, sample_shape: torch.Size | tuple = ()) -> torch.Tensor:
        return self._squash(self._normal(sample_shape))

    @torch.no_grad()
    def sample(self, sample_shape: torch.Size | tuple = ()) -> torch.Tensor:
        return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        normal, jacobian = self._terms(self._unsquash(value))
        return normal - jacobian

    def rsample_and_log_prob(self, sample_shape: torch.Size | tuple = ()
                             ) -> tuple[torch.Tensor, torch.Tensor]:
        """A sample and the log-prob of the very normal draw it came from (no inverse)."""
        u = self._normal(sample_shape)
        normal, jacobian = self._terms(u)
        return self._squash(u), normal - jacobian

    def sample_and_log_prob(self, sample_shape: torch.Size | tuple = ()
                            ) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`rsample_and_log_prob`, the sample detached."""
        with torch.no_grad():
            u = self._normal(sample_shape)
            sample = self._squash(u)
        normal, jacobian = self._terms(u)
        return sample, normal - jacobian

    @property
    def deterministic_sample(self) -> torch.Tensor:
        """``mid + half * tanh(loc)``: the squashed mean (TorchRL's deterministic action)."""
        return self._squash(self.loc)

    @property
    def mode(self):
        raise RuntimeError("ScaledTanhNormal has no analytical mode: use "
                           "ExplorationType.DETERMINISTIC for its deterministic sample")
