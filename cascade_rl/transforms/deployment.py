"""Plant-neutral transforms of a deployed plant: an actuator lag, a measurement delay and
measurement noise (``docs/new_plant.md``, "Deployment").

Any plant's closed loop gets them from a :class:`~cascade_rl.plants.deployment.Deployment`
(:meth:`~cascade_rl.plants.CascadePlant.closed_loop_env` inserts them); each keeps its per-env
state in the tensordict (state and observation specs, like TorchRL's ``StepCounter``), honours
partial resets with the ``"_reset"`` mask, and runs in ``SerialEnv``/``ParallelEnv``.

- :class:`ActuatorLag`: a first-order lag on one entry of the plant input (the one the inner loop
  drives), between the inner loop and the plant. It sits *before* the inner loop in the
  ``Compose`` (inverse transforms run last to first, so it sees the loop's plant action).
- :class:`MeasurementDelay`: the inner loop reads ``"measured_inner_state"`` = the inner state
  of ``d`` steps ago (a ring buffer ``[*B, D + 1, m]`` in the tensordict); ``"inner_state"``
  (the physics' state) is untouched.
- :class:`MeasurementNoise`: Gaussian noise on the measured inner state, drawn from its own
  generator.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from cascade_rl.transforms.inner_loop import deep_clone
from cascade_rl.transforms.tensor_part import TensorPart
from cascade_rl.validation import as_float_tensor, check_positive

__all__ = ["ActuatorLag", "MeasurementDelay", "MeasurementNoise", "MEASURED_INNER_STATE"]

#: Where the measurement transforms write what the inner loop reads.
MEASURED_INNER_STATE = "measured_inner_state"


def _mask(tensordict, shape):
    reset = None if tensordict is None else tensordict.get("_reset", None)
    return None if reset is None else reset.reshape(shape)


def _state_specs(transform, spec: Composite, entries: dict, *, input_side: bool):
    for key, shape in entries.items():
        value = Unbounded((*spec.shape, *shape), device=spec.device)
        if input_side:
            spec["full_state_spec", key] = value
        else:
            spec[key] = value
    return spec


class _StateTransform(Transform):
    """Shared spec plumbing: ``_entries()`` maps each carried key to its trailing shape."""

    def _entries(self) -> dict:
        raise NotImplementedError

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        return _state_specs(self, observation_spec, self._entries(), input_side=False)

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        if input_spec.get("full_state_spec", None) is None:
            input_spec = input_spec.clone()
            input_spec["full_state_spec"] = Composite(shape=input_spec.shape,
                                                      device=input_spec.device)
        return _state_specs(self, input_spec, self._entries(), input_side=True)

    def clone(self):
        """An independent copy (buffers copied, not shared)."""
        return deep_clone(self)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(f"{type(self).__name__} carries state across steps and only "
                                  "runs inside an env (TransformedEnv.step/reset).")


class ActuatorLag(_StateTransform):
    r"""A first-order lag of time constant ``tau`` on entry ``index`` of the plant input.

    The plant receives ``y_t`` in place of the commanded ``u_t``:

    .. math::

        y_t = a\, y_{t-1} + (1 - a)\, u_t, \qquad a = e^{-\Delta t / \tau},

    the lag discretised exactly for a command held over a step (zero-order hold), updated before
    it is applied, so ``tau = 0`` (``a = 0``) is the identity bit for bit and no step of delay is
    added. ``y_{-1} = 0`` after a reset (the actuator at rest; masked rows only on a partial
    reset). The lagged value is carried under ``state_key`` ``[*B, 1]``.

    Args:
        index (int): the plant-input entry (``physics.control_index``).

    Keyword Args:
        time_constant (float or Tensor): ``tau`` in s (>= 0), scalar or per env ``[*B]``.
        dt (float): the plant's sampling time in s.
        action_key (NestedKey): the plant action on the inverse path. Defaults to ``"action"``.
        state_key (NestedKey): Defaults to ``"actuator_state"``.

    Examples:
        >>> from cascade_rl.plants.quadrotor import make_closed_loop_env
        >>> env = make_closed_loop_env(2, seed=0)
        >>> _ = env.insert_transform(0, ActuatorLag(1, time_constant=0.02, dt=0.05))
        >>> env.rollout(3)["next", "actuator_state"].shape
        torch.Size([2, 3, 1])
    """

    def __init__(self, index: int, *, time_constant, dt: float, action_key: NestedKey = "action",
                 state_key: NestedKey = "actuator_state"):
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key],
                         out_keys_inv=[action_key])
        self.index = int(index)
        self.dt = float(check_positive("dt", dt))
        tau = check_positive("time_constant", time_constant, allow_zero=True)
        pole = torch.exp(-self.dt / tau)  # tau = 0: exp(-inf) = 0
        self.register_buffer("pole", pole.unsqueeze(-1) if pole.ndim else pole)
        self.action_key, self.state_key = action_key, state_key
        self.update_key = "_actuator_state_update"

    def _entries(self):
        return {self.state_key: (1,)}

    def lag(self, action: torch.Tensor, state: torch.Tensor):
        """``(plant action with entry index lagged, y_t [*B, 1])`` on tensors, no checks."""
        u = action[..., self.index:self.index + 1]
        y = self.pole * state + (1.0 - self.pole) * u
        out = action.clone()
        out[..., self.index:self.index + 1] = y
        return out, y

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action, y = self.lag(tensordict.get(self.action_key), tensordict.get(self.state_key))
        tensordict.set(self.update_key, y)
        return tensordict.set(self.action_key, action)

    def _step(self, tensordict, next_tensordict):
        return next_tensordict.set(self.state_key, tensordict.get(self.update_key))

    def _call(self, next_tensordict):
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        shape, device = tensordict_reset.batch_size, tensordict_reset.device
        fresh = torch.zeros((*shape, 1), device=device)
        mask = _mask(tensordict, shape)
        current = None if tensordict is None else tensordict.get(self.state_key, None)
        if mask is not None and current is not None:
            fresh = torch.where(expand_as_right(mask, fresh), fresh, current)
        return tensordict_reset.set(self.state_key, fresh)

    def _tensor_step(self, env) -> TensorPart | None:
        if self.action_key != "action":
            return None

        def inverse(action, carry, inputs, new, out):
            action, new[self.state_key] = self.lag(action, carry[self.state_key])
            return action

        return TensorPart(carry_keys=(self.state_key,), inverse=inverse)


class MeasurementDelay(_StateTransform):
    """The inner loop's measurement lags the inner state by ``d`` whole steps (per env).

    After each step (and at reset) ``out_key`` holds ``x_{t-d}``, read from a ring buffer
    ``buffer_key`` ``[*B, D + 1, m]`` (slot ``k`` = ``x_{t-k}``, ``D`` the largest delay) that a
    reset fills with the initial state (the sensor has read ``x_0`` so far; masked rows only
    on a partial reset). ``in_key`` (the physical state) is untouched; ``d = 0`` copies it.

    Args:
        delay (int or Tensor): ``d`` >= 0 in steps, scalar or per env ``[*B]`` (int64).

    Keyword Args:
        size (int): the inner state's size ``m``.
        in_key (NestedKey): Defaults to ``"inner_state"``.
        out_key (NestedKey): Defaults to ``"measured_inner_state"``.
        buffer_key (NestedKey): Defaults to ``"measurement_buffer"``.

    Examples:
        >>> from cascade_rl.plants.quadrotor import FullQuadrotorEnv
        >>> from torchrl.envs import TransformedEnv
        >>> env = TransformedEnv(FullQuadrotorEnv(batch_size=[2], seed=0),
        ...                      MeasurementDelay(torch.tensor([0, 2]), size=2))
        >>> td, states = env.reset(), []
        >>> for t in range(3):
        ...     states.append(td["inner_state"])
        ...     td = env.step(td.set("action", torch.tensor([[9.81, 0.1]] * 2)))["next"]
        >>> bool((td["measured_inner_state"][1] == states[1][1]).all())  # x_{3-2}
        True
        >>> bool((td["measured_inner_state"][0] == td["inner_state"][0]).all())
        True
    """

    def __init__(self, delay, *, size: int, in_key: NestedKey = "inner_state",
                 out_key: NestedKey = MEASURED_INNER_STATE,
                 buffer_key: NestedKey = "measurement_buffer"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        d = torch.as_tensor(delay)
        if d.is_floating_point() or d.is_complex() or d.dtype == torch.bool or bool((d < 0).any()):
            raise ValueError(f"delay must be whole steps >= 0 (int64), got {delay!r}")
        self.register_buffer("delay", d.to(torch.int64))
        self.max_delay = int(d.max()) if d.numel() else 0
        self.size = int(size)
        self.in_key, self.out_key, self.buffer_key = in_key, out_key, buffer_key

    def _entries(self):
        return {self.out_key: (self.size,), self.buffer_key: (self.max_delay + 1, self.size)}

    def measure(self, buffer: torch.Tensor, x: torch.Tensor):
        """``(new buffer, x_{t-d})`` after the state ``x`` ``[*B, m]``, no checks."""
        buffer = torch.cat((x.unsqueeze(-2), buffer[..., :-1, :]), -2)
        d = self.delay.expand(x.shape[:-1])
        measured = torch.gather(buffer, -2, d[..., None, None].expand(*x.shape[:-1], 1,
                                                                        self.size))
        return buffer, measured.squeeze(-2)

    def _step(self, tensordict, next_tensordict):
        buffer, measured = self.measure(tensordict.get(self.buffer_key),
                                        next_tensordict.get(self.in_key))
        next_tensordict.set(self.buffer_key, buffer)
        return next_tensordict.set(self.out_key, measured)

    def _call(self, next_tensordict):
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        x = tensordict_reset.get(self.in_key)
        buffer = x.unsqueeze(-2).expand(*x.shape[:-1], self.max_delay + 1, self.size).clone()
        measured = x.clone()
        mask = _mask(tensordict, tensordict_reset.batch_size)
        if mask is not None:
            old_buffer = tensordict.get(self.buffer_key, None)
            old = tensordict.get(self.out_key, None)
            if old_buffer is not None and old is not None:
                buffer = torch.where(expand_as_right(mask, buffer), buffer, old_buffer)
                measured = torch.where(expand_as_right(mask, measured), measured, old)
        tensordict_reset.set(self.buffer_key, buffer)
        return tensordict_reset.set(self.out_key, measured)

    def _tensor_step(self, env) -> TensorPart | None:
        if self.in_key != "inner_state":
            return None

        def forward(carry, values, new):
            new[self.buffer_key], new[self.out_key] = self.measure(carry[self.buffer_key],
                                                                   values[self.in_key])

        return TensorPart(carry_keys=(self.buffer_key, self.out_key), reads=(self.in_key,),
                          forward=forward)


class MeasurementNoise(_StateTransform):
    """Gaussian noise of std ``std`` on the inner state the inner loop reads.

    After each step (and at reset) ``out_key`` = ``in_key`` + ``std * w``, ``w`` standard normal
    from the transform's own generator (``seed``), drawn for every env each time (so the draws of
    one env do not depend on which others are reset). With ``in_key = out_key`` (after a
    :class:`MeasurementDelay`) it adds to the delayed measurement in place; the physical state
    is never touched. The eager tensor step serves it (the same draws from the same generator,
    bit for bit); the compiled one does not (a generator cannot be traced): ``env.step`` then.

    Args:
        std (float or Tensor): >= 0, in the inner state's units: a scalar or a tensor that
            broadcasts to ``[*B, m]`` (per env: ``[*B, 1]``).

    Keyword Args:
        size (int): the inner state's size ``m``.
        seed (int): seeds the generator. Defaults to 0.
        in_key (NestedKey): Defaults to ``"inner_state"``.
        out_key (NestedKey): Defaults to ``"measured_inner_state"``.

    Examples:
        >>> from cascade_rl.plants.quadrotor import FullQuadrotorEnv
        >>> from torchrl.envs import TransformedEnv
        >>> env = TransformedEnv(FullQuadrotorEnv(batch_size=[2], seed=0),
        ...                      MeasurementNoise(0.01, size=2, seed=0))
        >>> td = env.reset()
        >>> bool((td["measured_inner_state"] != td["inner_state"]).all())
        True
    """

    def __init__(self, std, *, size: int, seed: int = 0, in_key: NestedKey = "inner_state",
                 out_key: NestedKey = MEASURED_INNER_STATE):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        std = as_float_tensor(std, name="std")
        if not bool((torch.isfinite(std) & (std >= 0)).all()):
            raise ValueError(f"std must be finite and >= 0, got {std.flatten()[0].item()}")
        self.size = int(size)
        self.register_buffer("std", std)
        self.in_key, self.out_key = in_key, out_key
        self.seed = int(seed)
        self.rng = torch.Generator()
        self.rng.manual_seed(self.seed)

    def _entries(self):
        return {self.out_key: (self.size,)}

    def _noisy(self, x: torch.Tensor) -> torch.Tensor:
        if self.rng.device != x.device:
            self.rng = torch.Generator(device=x.device)
            self.rng.manual_seed(self.seed)
        return x + self.std * torch.randn(x.shape, generator=self.rng, device=x.device)

    def _step(self, tensordict, next_tensordict):
        return next_tensordict.set(self.out_key, self._noisy(next_tensordict.get(self.in_key)))

    def _call(self, next_tensordict):
        return next_tensordict

    def _reset(self, tensordict, tensordict_reset):
        measured = self._noisy(tensordict_reset.get(self.in_key))
        mask = _mask(tensordict, tensordict_reset.batch_size)
        old = None if tensordict is None else tensordict.get(self.out_key, None)
        if mask is not None and old is not None:
            measured = torch.where(expand_as_right(mask, measured), measured, old)
        return tensordict_reset.set(self.out_key, measured)

    def _tensor_step(self, env) -> TensorPart | None:
        def forward(carry, values, new):  # after a delay (in = out): the delayed measurement
            x = new[self.out_key] if self.in_key == self.out_key else values[self.in_key]
            new[self.out_key] = self._noisy(x)

        reads = () if self.in_key == self.out_key else (self.in_key,)
        return TensorPart(carry_keys=(self.out_key,), reads=reads, forward=forward,
                          traceable=False)

    def __deepcopy__(self, memo):  # a torch.Generator does not deepcopy: copy its state
        cls = type(self)
        new = cls.__new__(cls)
        memo[id(self)] = new
        for k, v in self.__dict__.items():
            if k == "rng":
                g = torch.Generator(device=v.device)
                g.set_state(v.get_state())
                new.__dict__[k] = g
            else:
                new.__dict__[k] = copy.deepcopy(v, memo)
        return new

