"""Lagrange multipliers for constrained MDPs: projected dual ascent and PID Lagrangian."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

__all__ = ["LagrangeMultiplier"]

_MODES = ("dual_ascent", "pid")
Vec = float | Sequence[float] | Tensor


def _vec(name: str, value, n: int, allowed: str, ok: Callable[[Tensor], Tensor]) -> Tensor:
    """Converts a float or length-``n`` (or length-1) value to a float32 ``[n]`` tensor."""
    try:
        t = torch.as_tensor(value, dtype=torch.float32).detach().cpu()
    except (TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"`{name}` must be {allowed}, got {value!r}") from err
    if t.dim() > 1 or (t.dim() == 1 and t.numel() not in (1, n)):
        raise ValueError(
            f"`{name}` must be a float or a 1-D sequence of length {n} (the number of "
            f"constraints, set by `delta`), got {value!r} with shape {list(t.shape)}"
        )
    if torch.isnan(t).any() or not bool(ok(t).all()):
        raise ValueError(f"`{name}` must be {allowed}, got {value!r}")
    return t.reshape(-1).expand(n).clone()


class LagrangeMultiplier(nn.Module):
    """Lagrange multiplier(s) ``lambda >= 0`` of a constrained MDP, one per constraint.

    The number of constraints ``n`` is set by ``delta`` (``n = 1`` for a float). Every
    per-constraint hyperparameter is a float (broadcast) or a length-``n`` sequence/tensor, and
    each constraint's multiplier is updated independently. All state (multipliers, PID integrator
    and EMAs, cost history, update count) and hyperparameters are float32 buffers (``num_updates``
    is int64), so they move with ``.to(device)`` and ``load_state_dict`` restores them exactly.

    Update rules, with ``C`` the cost estimate (e.g. mean episodic/discounted cost, in cost units)
    and ``err = C - delta``:

    With ``normalize`` (per constraint) the error is relative, ``err = (C - delta) / delta``:
    dual ascent on the equivalent constraint ``C / delta <= 1``, so one step size suits
    constraints of any scale (a reference variation in rad beside a cost in [0, 1]).

    * ``"dual_ascent"``: ``lambda <- clamp(lambda + eta * err, 0, lambda_max)`` with
      ``eta = lr_up`` if ``err > 0`` else ``lr``. Without ``lambda_max`` this is exactly the
      projected step ``lambda_{k+1} = max(0, lambda_k + eta (C_k - delta))``.
    * ``"pid"`` (Stooke, Achiam & Abbeel 2020, Algorithm 2): ``I <- clamp(I + ki * err, 0,
      lambda_max)`` (``I_0 = lambda_0``; the upper clamp is anti-windup), ``P = EMA_p(err)``,
      ``D = max(0, EMA_d(C)_t - EMA_d(C)_{t - d_delay})`` and ``lambda = clamp(kp * P + I +
      kd * D, 0, lambda_max)``. EMAs start at the first observation, so the first ``D`` is 0.
      With ``kp = kd = 0`` it is bit-exactly dual ascent with ``eta = ki``.

    Args:
        delta: constraint threshold(s) on the cost, finite and > 0. Default 0.025.
        lambda_0: initial multiplier(s), finite and >= 0. Default 1.0.
        mode: ``"dual_ascent"`` (default) or ``"pid"``.
        lr: dual-ascent step size ``eta`` (lambda units per cost unit), finite and > 0.
            Default 0.02. Used only in ``"dual_ascent"`` mode.
        lr_up: step size used when ``C > delta`` (asymmetric ascent), finite and > 0. Default
            ``None``: same as ``lr``. Used only in ``"dual_ascent"`` mode.
        lambda_max: upper clamp on lambda, >= ``lambda_0`` (may be ``inf``). Default ``None``
            (no upper bound).
        kp: PID proportional gain, finite and >= 0. Default 0.0.
        ki: PID integral gain, finite and >= 0. Default 0.02.
        kd: PID derivative gain, finite and >= 0. Default 0.0.
        ema_alpha_p: EMA factor of the proportional error, in [0, 1); 0 = no smoothing.
            Default 0.0.
        ema_alpha_d: EMA factor of the cost used by the derivative, in [0, 1). Default 0.0.
        d_delay: int >= 1, number of updates spanned by the derivative difference. Default 1.
        normalize: bool or a sequence of bools (one per constraint): relative error
            ``(C - delta) / delta``. Default ``False``.

    Raises:
        ValueError: on any invalid argument; the message names the argument and the value.

    Examples:
        >>> lag = LagrangeMultiplier(delta=0.25, lambda_0=1.0, lr=0.5)
        >>> lag.update(0.75)  # violation of 0.5 -> lambda + 0.5 * 0.5
        tensor([1.2500])
        >>> lag.update(0.0).item()  # below the threshold -> lambda decreases
        1.125
        >>> pid = LagrangeMultiplier(delta=[0.25, 0.5], lambda_0=0.0, mode="pid", kp=1.0, ki=0.5)
        >>> pid.update(torch.tensor([0.75, 0.0]))  # P term reacts at once; second one clamped
        tensor([0.7500, 0.0000])
        >>> pid.penalty(torch.tensor([[1.0, 1.0], [2.0, 0.0]]))  # sum_i lambda_i * c_i
        tensor([0.7500, 1.5000])
    """

    def __init__(
        self,
        *,
        delta: Vec = 0.025,
        lambda_0: Vec = 1.0,
        mode: str = "dual_ascent",
        lr: Vec = 0.02,
        lr_up: Vec | None = None,
        lambda_max: Vec | None = None,
        kp: Vec = 0.0,
        ki: Vec = 0.02,
        kd: Vec = 0.0,
        ema_alpha_p: Vec = 0.0,
        ema_alpha_d: Vec = 0.0,
        d_delay: int = 1,
        normalize: bool | Sequence[bool] = False,
    ) -> None:
        super().__init__()
        if mode not in _MODES:
            raise ValueError(f"`mode` must be one of {_MODES}, got {mode!r}")
        if isinstance(d_delay, bool) or not isinstance(d_delay, int) or d_delay < 1:
            raise ValueError(f"`d_delay` must be an int >= 1, got {d_delay!r}")
        try:
            d = torch.as_tensor(delta, dtype=torch.float32)
        except (TypeError, ValueError, RuntimeError):
            d = None
        if d is None or d.dim() > 1 or d.numel() == 0:
            raise ValueError(f"`delta` must be a float or a non-empty 1-D sequence, got {delta!r}")
        n = d.numel()
        self.mode, self.d_delay, self.n = mode, d_delay, n

        def pos(t: Tensor) -> Tensor:
            return torch.isfinite(t) & (t > 0)

        def nonneg(t: Tensor) -> Tensor:
            return torch.isfinite(t) & (t >= 0)

        def unit(t: Tensor) -> Tensor:
            return (t >= 0) & (t < 1)

        lam0 = _vec("lambda_0", lambda_0, n, "finite and >= 0", nonneg)
        lr_t = _vec("lr", lr, n, "finite and > 0", pos)
        hp = {
            "delta": _vec("delta", delta, n, "finite and > 0", pos),
            "lr": lr_t,
            "lr_up": lr_t.clone()
            if lr_up is None
            else _vec("lr_up", lr_up, n, "None or finite and > 0", pos),
            "lambda_max": torch.full((n,), math.inf)
            if lambda_max is None
            else _vec(
                "lambda_max",
                lambda_max,
                n,
                f"None or >= lambda_0 ({lam0.tolist()})",
                lambda t: t >= lam0,
            ),
            "kp": _vec("kp", kp, n, "finite and >= 0", nonneg),
            "ki": _vec("ki", ki, n, "finite and >= 0", nonneg),
            "kd": _vec("kd", kd, n, "finite and >= 0", nonneg),
            "ema_alpha_p": _vec("ema_alpha_p", ema_alpha_p, n, "in [0, 1)", unit),
            "ema_alpha_d": _vec("ema_alpha_d", ema_alpha_d, n, "in [0, 1)", unit),
        }
        flags = [normalize] * n if isinstance(normalize, bool) else list(normalize)
        if len(flags) != n or not all(isinstance(f, bool) for f in flags):
            raise ValueError(f"`normalize` must be a bool or {n} bools (one per constraint), "
                             f"got {normalize!r}")
        for name, value in hp.items():
            self.register_buffer(name, value)
        # set by the constructor's arguments, like the steps, but not saved: checkpoints made
        # before it existed still load (x / 1 is exact, so a plain constraint is unchanged)
        self.register_buffer("err_scale", torch.where(torch.tensor(flags), hp["delta"],
                                                      torch.ones(n)), persistent=False)
        self.register_buffer("multiplier", lam0.clone())
        self.register_buffer("integral", lam0.clone())
        self.register_buffer("p_ema", torch.zeros(n))
        self.register_buffer("c_ema", torch.zeros(n))
        self.register_buffer("c_hist", torch.zeros(d_delay, n))
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.int64))

    @property
    def lambda_(self) -> Tensor:
        """The current multiplier(s), a detached copy of shape ``[n]``."""
        return self.multiplier.detach().clone()

    def forward(self) -> Tensor:
        """Returns :attr:`lambda_` (shape ``[n]``)."""
        return self.lambda_

    def item(self) -> float:
        """The multiplier as a Python float; only for a single constraint (``n == 1``)."""
        if self.n != 1:
            raise ValueError(f"item() needs a single constraint, this module has n={self.n}")
        return float(self.multiplier.item())

    @torch.no_grad()
    def update(self, cost_estimate: float | Tensor) -> Tensor:
        """One multiplier update from the cost estimate ``C`` (float, or tensor ``[]`` / ``[n]``).

        Returns the new lambda (shape ``[n]``). A non-finite or mis-shaped cost raises
        ``ValueError`` and leaves the state unchanged.
        """
        ref = self.multiplier
        c = torch.as_tensor(cost_estimate).detach().to(device=ref.device, dtype=ref.dtype)
        if c.shape not in (torch.Size([]), torch.Size([self.n])):
            raise ValueError(
                f"`cost_estimate` must be a float or have shape [] or [{self.n}], "
                f"got shape {list(c.shape)}"
            )
        if not bool(torch.isfinite(c).all()):
            raise ValueError(f"`cost_estimate` must be finite, got {cost_estimate!r}")
        c = c.expand(self.n)
        err = (c - self.delta) / self.err_scale
        if self.mode == "dual_ascent":
            step = torch.where(err > 0, self.lr_up, self.lr)
            new = (self.multiplier + step * err).clamp(min=0.0).minimum(self.lambda_max)
        else:
            k = int(self.num_updates.item())
            if k == 0:
                self.p_ema.copy_(err)
                self.c_ema.copy_(c)
                self.c_hist.copy_(c.expand_as(self.c_hist))
            else:
                a_p, a_d = self.ema_alpha_p, self.ema_alpha_d
                self.p_ema.copy_(a_p * self.p_ema + (1 - a_p) * err)
                self.c_ema.copy_(a_d * self.c_ema + (1 - a_d) * c)
            slot = k % self.d_delay
            deriv = (self.c_ema - self.c_hist[slot]).clamp(min=0.0)
            self.c_hist[slot] = self.c_ema
            self.integral.copy_((self.integral + self.ki * err).clamp(min=0.0))
            self.integral.copy_(self.integral.minimum(self.lambda_max))
            new = self.kp * self.p_ema + self.integral + self.kd * deriv
            new = new.clamp(min=0.0).minimum(self.lambda_max)
        self.multiplier.copy_(new)
        self.num_updates += 1
        return self.lambda_

    def penalty(self, cost: Tensor) -> Tensor:
        """``sum_i lambda_i * cost[..., i]``: cost ``[..., n]`` -> ``[...]`` (no grad to lambda).

        Use for penalised rewards ``r - lagrange.penalty(c)``.
        """
        if cost.dim() == 0 or cost.shape[-1] != self.n:
            raise ValueError(
                f"`cost` must have a trailing dim of size n={self.n}, got shape {list(cost.shape)}"
            )
        lam = self.multiplier.detach().to(device=cost.device, dtype=cost.dtype)
        return (lam * cost).sum(-1)

    def extra_repr(self) -> str:
        def fmt(t: Tensor) -> str:
            return "[" + ", ".join(f"{v:.4g}" for v in t.tolist()) + "]"

        return f"mode={self.mode!r}, delta={fmt(self.delta)}, lambda={fmt(self.multiplier)}"
