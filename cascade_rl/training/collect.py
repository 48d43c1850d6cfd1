"""Training batches without TorchRL's per-step bookkeeping: preallocated storage, tensor steps.

:class:`EpisodeCollector` yields what ``torchrl.collectors.Collector(env, actor,
frames_per_batch=N * T, reset_at_each_iter=True)`` yields for a batch of ``N`` envs with a
fixed horizon ``T`` — one whole episode per env, the same keys, shapes, dtypes and values, bit
for bit (``tests/test_compile.py``) — by stepping the env's
:class:`~cascade_rl.envs.TensorStep` and sampling the actor's own distribution on tensors, into
storage allocated once. The same random draws are made in the same order (the env's reset, the
policy's normal draws from the global generator), so a run's metrics do not change. An env with
stock TorchRL observation transforms (``ObservationNorm``, ``VecNorm``: run through TorchRL by
the tensor step) also gets the resets TorchRL's ``Collector`` makes beside the batch's (when
built, and of the envs done at ``T``), so running statistics count the same observations.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.modules.distributions.utils import sample_and_log_prob

from cascade_rl.envs.step import TensorStep, tensor_step
from cascade_rl.policy.network import TensorActor, actor_parts

__all__ = ["EpisodeCollector", "episode_collector"]


class EpisodeCollector:
    """One episode per env per batch, into preallocated ``[N, T]`` storage.

    Args:
        env (EnvBase): a batch-locked env of batch ``[N]`` with a :class:`TensorStep` and a
            fixed horizon ``max_steps`` (``done`` only at ``T``).
        actor: a :func:`~cascade_rl.policy.network.make_actor` policy.

    Keyword Args:
        compile (bool): compile the env step (``torch.compile(fullgraph=True)``).

    Iterating yields ``TensorDict`` batches ``[N, T]``. The finite checks of ``env.step`` are
    made once per batch, on the stored tensors: a non-finite action, state or reward raises
    ``env.step``'s ``ValueError`` with ``at step t`` appended.
    """

    def __init__(self, env: EnvBase, actor, *, compile: bool = False):
        stepper = tensor_step(env, compile=compile)
        parts = actor_parts(actor)
        if stepper is None or parts is None or len(env.batch_size) != 1:
            raise ValueError("EpisodeCollector needs a one-dim batch env with a TensorStep and "
                             "a make_actor policy: use torchrl's Collector")
        self.env, self.actor, self.stepper = env, actor, stepper
        self.policy = TensorActor(actor)
        self.steps = int(stepper.base.max_steps)
        self.batches = 0
        if stepper.stock:  # as TorchRL's Collector, which resets the env when it is built
            env.reset()

    def __iter__(self) -> Iterator[TensorDict]:
        while True:
            yield self.collect()

    def shutdown(self) -> None:
        """Nothing to release (for the trainer's ``Collector`` interface)."""

    # ---------------------------------------------------------------------------- policy
    def _sample(self, obs: torch.Tensor):
        """The actor's forward under ``ExplorationType.RANDOM`` on tensors: ``(loc, scale,
        action, log_prob)``, the same draws as ``actor(td)``."""
        loc, scale, dist = self.policy(obs)
        action, log_prob = sample_and_log_prob(dist, reparameterize=dist.has_rsample)
        return loc, scale, action, log_prob

    # ---------------------------------------------------------------------------- batch
    @torch.no_grad()
    def collect(self) -> TensorDict:
        """One batch: the env reset (``env.reset()``), then ``T`` steps of every env."""
        env, stepper, n_steps = self.env, self.stepper, self.steps
        (n,) = env.batch_size
        td = env.reset()
        carry, obs = stepper.carry(td), td.get("observation")
        cost = td.get("cost")
        step_count = td.get("step_count")
        false = torch.zeros_like(td.get("done"))
        root: dict[str, torch.Tensor] = {}
        nxt: dict[str, torch.Tensor] = {}

        def put(store, key, t, value):
            buf = store.get(key)
            if buf is None:
                buf = store[key] = torch.empty((n, n_steps, *value.shape[1:]),
                                               dtype=value.dtype, device=value.device)
            buf[:, t].copy_(value)

        bad = torch.zeros((), dtype=torch.bool, device=env.device)
        done = false
        for t in range(n_steps):
            loc, scale, action, log_prob = self._sample(obs)
            action = stepper.checked_action(action)
            new, out, flag = stepper(carry, action)
            bad |= flag
            next_count = step_count + 1
            next_done = next_count >= stepper.base.max_steps
            for k, v in (*carry.items(), ("observation", obs), ("cost", cost),
                         ("step_count", step_count), ("done", done), ("terminated", false),
                         ("truncated", done), ("action", action), ("action_log_prob", log_prob),
                         ("loc", loc), ("scale", scale)):
                put(root, k, t, v)
            for k, v in (*new.items(), *out.items(), ("step_count", next_count),
                         ("done", next_done), ("terminated", false), ("truncated", next_done)):
                put(nxt, k, t, v)
            carry, obs, cost = new, out["observation"], out["cost"]
            step_count, done = next_count, next_done
        if bool(bad):  # the one host sync of the checks: name the first bad step
            self._raise_first_bad(root, nxt)
        if stepper.stock:  # TorchRL's Collector resets the envs that are done at T (a stock
            env.reset()  # transform's running statistics count that reset's observations)
        # TorchRL's numbering: ids 0..n-1 at construction, each batch a fresh n after the reset
        # and another n after the episodes end at T
        first = n * (1 + 2 * self.batches)
        self.batches += 1
        traj = torch.arange(first, first + n, device=env.device)[:, None].expand(n, n_steps)
        batch = TensorDict({**root, "next": TensorDict(nxt, [n, n_steps]),
                            "collector": TensorDict({"traj_ids": traj.contiguous()},
                                                    [n, n_steps])}, [n, n_steps],
                           device=env.device)
        return batch

    def _raise_first_bad(self, root: dict, nxt: dict) -> None:
        s: TensorStep = self.stepper
        for t in range(self.steps):
            s.check_step({k: v[:, t] for k, v in root.items()},
                         root["action"][:, t], {k: v[:, t] for k, v in nxt.items()},
                         {k: v[:, t] for k, v in nxt.items()}, t)


def episode_collector(env: EnvBase, actor, *, compile: bool = False) -> EpisodeCollector | None:
    """An :class:`EpisodeCollector`, or ``None`` where it does not apply (then use TorchRL's
    ``Collector``)."""
    try:
        return EpisodeCollector(env, actor, compile=compile)
    except ValueError:
        return None
