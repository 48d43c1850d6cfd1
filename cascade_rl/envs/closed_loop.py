"""The closed-loop full-order env: a full plant behind its inner loop (and reference filter)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from torchrl.envs import Compose, EnvBase, Transform, TransformedEnv

from cascade_rl.transforms.inner_loop import InnerLoop
from cascade_rl.transforms.reference_rate import ReferenceRateFilter
from cascade_rl.validation import as_float_tensor, check_action, check_broadcasts

__all__ = ["ClosedLoopEnv", "check_gain_shapes"]


def check_gain_shapes(gains: Mapping[str, object], batch: torch.Size) -> None:
    """Raises ``ValueError`` naming the gain whose shape does not broadcast to ``batch``."""
    for name, value in gains.items():
        check_broadcasts(name, as_float_tensor(value, name=name).shape, batch)


class ClosedLoopEnv(TransformedEnv):
    """``TransformedEnv(full plant, Compose(inner loop[, reference filter]))`` with named access.

    The action spec is the reduced model's, so a policy trained on the reduced env runs on it
    unchanged. :attr:`inner_loop` and :attr:`reference_filter` find the transforms by type, so
    they still work after ``insert_transform``/``append_transform`` (``env.transform[0]`` does
    not).

    Args:
        base_env (EnvBase): the full-order plant (inputs: the plant action).
        inner_loop (InnerLoop): closes the inner loop.
        reference_filter (ReferenceRateFilter, optional): the reference-rate estimate the inner
            loop reads; it is placed after the loop (inverse transforms run last to first).

    Keyword Args:
        actuator (sequence of Transform): transforms between the loop's plant action and the
            plant (e.g. :class:`~cascade_rl.transforms.ActuatorLag`), placed before the loop
            in the ``Compose`` (their inverse runs after its). Defaults to none.
        measurement (sequence of Transform): transforms that write what the loop reads of the
            plant (e.g. :class:`~cascade_rl.transforms.MeasurementDelay`), placed last (their
            forward runs after the plant's step, in order). Defaults to none.

    The ``Compose`` is ``[*actuator, inner_loop, reference_filter?, *measurement]``.
    """

    def __init__(self, base_env: EnvBase, inner_loop: InnerLoop,
                 reference_filter: ReferenceRateFilter | None = None, *,
                 actuator: Sequence[Transform] = (), measurement: Sequence[Transform] = (),
                 **kwargs):
        parts = [*actuator, inner_loop,
                 *([reference_filter] if reference_filter is not None else []), *measurement]
        super().__init__(base_env, Compose(*parts), **kwargs)

    def _step(self, tensordict):
        """Checks the policy's action (dtype, device, shape: :func:`~cascade_rl.validation.
        check_action`) before the transforms read it, then steps."""
        check_action(tensordict.get("action", None), self.action_spec.shape, self.device)
        return super()._step(tensordict)

    def _find(self, kind: type) -> Transform | None:
        transforms = self.transform if isinstance(self.transform, Compose) else [self.transform]
        return next((t for t in transforms if isinstance(t, kind)), None)

    @property
    def inner_loop(self) -> InnerLoop:
        """The env's :class:`~cascade_rl.transforms.InnerLoop`."""
        loop = self._find(InnerLoop)
        if loop is None:
            raise AttributeError("this ClosedLoopEnv has no InnerLoop transform any more")
        return loop

    @property
    def reference_filter(self) -> ReferenceRateFilter | None:
        """The env's :class:`~cascade_rl.transforms.ReferenceRateFilter`, or ``None``."""
        return self._find(ReferenceRateFilter)

    @property
    def gains(self) -> dict[str, torch.Tensor]:
        """The inner loop's gains, name -> tensor."""
        return self.inner_loop.gains

    def set_gains(self, gains: Mapping | None = None, /, **kwargs) -> None:
        """Replaces inner-loop gains by name (validated)."""
        check_gain_shapes({**(gains or {}), **kwargs}, self.batch_size)
        self.inner_loop.set_gains(gains, **kwargs)
