"""Adaptive certification on the closed loop: the grid's undecided pairs in rounds, one batch.

:func:`failure_counts` runs ``G`` gain pairs × ``n`` initial conditions as flat batches of at
most ``max_envs`` envs (pair ``e // n``, initial condition ``e % n``), on one closed-loop env
per block size whose gains are set per block
(:meth:`~cascade_rl.envs.closed_loop.ClosedLoopEnv.set_gains`), so a compiled step is compiled
once per block size, not once per chunk (with ``compile`` every block is padded to one of at
most four sizes, :func:`_block_size`, so the rounds' varying sizes share a few compiled steps;
without, a block runs at its own size). :func:`certify_adaptively` drives a
:class:`~cascade_rl.safety.sequential.SequentialCertifier`: each round draws fresh initial
conditions from the evaluation distribution (seeded by ``seed`` and the round) and runs only
the still-undecided pairs. Episodes are the sweep's (:func:`rollout_records`, the true cost): a
pair fails an episode when any step has cost. A block whose closed loop goes non-finite is
split until the diverging pairs are alone; such a pair counts every episode of the round as a
failure (the sweep's convention, ``failure_probability = 1``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import torch

from cascade_rl.evaluation.rollout import episode_figures, rollout_records
from cascade_rl.plants import EnvConfig, InnerLoopConfig, get_plant
from cascade_rl.safety.sequential import DECISIONS, RoundPlan, SequentialCertifier

__all__ = ["failure_counts", "certify_adaptively", "round_initial_states"]


def round_initial_states(plant, n: int, seed: int, look: int) -> torch.Tensor:
    """Round ``look``'s ``[n, obs_dim]`` fresh evaluation initial conditions (the evaluation
    distribution, generator seeded with ``(seed, look)``; independent across rounds)."""
    gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + 7_919 * int(look) + 1)
    return plant.physics.sample_outer((int(n),), gen)


class _Envs:
    """One closed-loop env per flat block size, built on first use and reused."""

    def __init__(self, plant, env: EnvConfig, inner_loop: InnerLoopConfig, seed: int, device,
                 first_gains: Mapping[str, float]):
        self.plant, self.env, self.inner_loop = plant, env, inner_loop
        self.seed, self.device, self.first = seed, device, first_gains
        self.envs: dict[int, object] = {}

    def get(self, size: int):
        if size not in self.envs:
            gains = {k: torch.full((size,), float(v)) for k, v in self.first.items()}
            self.envs[size] = self.plant.closed_loop_env(
                self.env, self.inner_loop, (size,), gains, seed=self.seed + len(self.envs),
                device=self.device)
        return self.envs[size]


def _block_size(total: int, max_envs: int, compile: bool) -> int:
    """The flat block size for ``total`` envs: eager, ``min(max_envs, total)``; compiled, a
    power of two in ``[max_envs / 8, max_envs]`` (capped at ``max_envs``), so that the rounds'
    varying sizes share at most four compiled steps (one per size would hit dynamo's recompile
    limit of 8 and fail the run).

    Examples:
        >>> [_block_size(t, 2**15, True) for t in (120, 9900, 13205, 31350, 74844)]
        [4096, 16384, 16384, 32768, 32768]
        >>> _block_size(120, 2**15, False)
        120
    """
    if not compile:
        return min(max_envs, total)
    return min(max_envs, max(1 << (total - 1).bit_length(), max(1, max_envs // 8)))


def failure_counts(policy, gains: Mapping[str, torch.Tensor | Sequence[float]],
                   initial_states: torch.Tensor, *, env: EnvConfig, inner_loop: InnerLoopConfig,
                   seed: int = 2024, device: str | torch.device = "cpu", compile: bool = False,
                   max_envs: int = 2**15, _envs: _Envs | None = None) -> torch.Tensor:
    """Failed episodes of each of ``G`` pairs from the same ``n`` initial conditions.

    Args:
        policy: deterministic ``TensorDictModule`` ``"observation" -> "action"``.
        gains (mapping): the plant's gains by name, each ``[G]``.
        initial_states (Tensor): ``[n, obs_dim]`` outer initial states.

    Keyword Args:
        env, inner_loop: the plant's configs (the true cost is evaluated).
        seed (int): seed of the envs' process noise.
        compile (bool): step through the compiled :class:`~cascade_rl.envs.TensorStep`.
        max_envs (int): envs per flat block.

    Returns:
        ``[G]`` int64 failure counts in ``[0, n]``.

    Examples:
        >>> from cascade_rl.training.models import make_actor
        >>> from cascade_rl.policy.file import DeterministicPolicy
        >>> from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
        >>> pol = DeterministicPolicy(make_actor([-5.0, -0.1], [5.0, 0.1]))
        >>> ics = round_initial_states(get_plant("quadrotor"), 3, seed=0, look=1)
        >>> k = failure_counts(pol, {"omega_n": [2.0, 6.0], "zeta": [0.5, 0.5]}, ics,
        ...                    env=QuadrotorEnvConfig(max_steps=10),
        ...                    inner_loop=QuadrotorInnerLoopConfig(), max_envs=4)
        >>> k.shape, bool(((k >= 0) & (k <= 3)).all())
        (torch.Size([2]), True)
    """
    plant = get_plant(env.plant)
    names = plant.gain_names
    if set(gains) != set(names):
        raise ValueError(f"gains must name {list(names)}, got {sorted(gains)}")
    values = {k: torch.as_tensor(gains[k], dtype=torch.get_default_dtype()).reshape(-1)
              for k in names}
    g = values[names[0]].numel()
    n, d = initial_states.shape[0], plant.physics.outer_dim
    if initial_states.ndim != 2 or initial_states.shape[-1] != d:
        raise ValueError(f"initial_states must be [n, {d}], got {tuple(initial_states.shape)}")
    if int(max_envs) < 1:
        raise ValueError(f"max_envs must be >= 1, got {max_envs}")
    counts = torch.zeros(g, dtype=torch.int64)
    if g == 0 or n == 0:
        return counts
    envs = _envs or _Envs(plant, env, inner_loop, seed, device,
                          {k: float(v[0]) for k, v in values.items()})
    total = g * n
    size = _block_size(total, int(max_envs), compile)

    def run(pair: torch.Tensor, ic: torch.Tensor, split: bool = False) -> torch.Tensor:
        """Failed flags of the flat entries ``(pair, ic)``; with ``compile`` padded to the
        block size (one compiled step), else at their own size (the halves of a split block
        run at their own size)."""
        m = pair.numel()
        block = m if split or not compile else size
        pad = block - m
        pair_b = torch.cat([pair, pair[-1:].expand(pad)]) if pad else pair
        ic_b = torch.cat([ic, ic[-1:].expand(pad)]) if pad else ic
        cl = envs.get(block)
        cl.set_gains({k: v[pair_b].to(cl.device) for k, v in values.items()})
        try:
            records = rollout_records(cl, policy, initial_states[ic_b].to(cl.device),
                                      plant=plant, steps=env.max_steps,
                                      compile=compile and not split)  # halves: eager
        except ValueError as err:
            if "non-finite" not in str(err):
                raise
            pairs = torch.unique(pair)
            if pairs.numel() == 1:  # a diverging pair: every episode counts as failed
                return torch.ones(m, dtype=torch.bool)
            lo = pair <= pairs[pairs.numel() // 2 - 1]
            out = torch.empty(m, dtype=torch.bool)
            out[lo], out[~lo] = run(pair[lo], ic[lo], True), run(pair[~lo], ic[~lo], True)
            return out
        return episode_figures(records, plant)["failed"][:m].cpu()

    for start in range(0, total, size):
        flat = torch.arange(start, min(start + size, total))
        pair, ic = flat // n, flat % n
        counts.scatter_add_(0, pair, run(pair, ic).to(torch.int64))
    return counts


def certify_adaptively(policy, gains: Mapping[str, Sequence[float]], plan: RoundPlan, *,
                       env: EnvConfig, inner_loop: InnerLoopConfig, seed: int = 2024,
                       device: str | torch.device = "cpu", compile: bool = False,
                       max_envs: int = 2**15, log=None) -> dict:
    """The sequential certification of ``plan.num_pairs`` pairs (``gains``: name -> ``[m]``).

    Keyword Args:
        seed (int): seeds the rounds' initial conditions (:func:`round_initial_states`) and
            the process noise.
        log (callable, optional): called with one line per round (e.g. ``print``).

    Returns:
        ``{"pairs": [{gains..., "decision", "failure_count", "episodes", "failure_upper",
        "failure_lower", "decided_round"}], "rounds": [{"round", "pairs", "episodes_per_pair",
        "episodes", "wall_time_s", "certified", "refuted", "undecided"}], "episodes",
        "wall_time_s"}``; the bounds are at the level of each pair's last look.
    """
    plant = get_plant(env.plant)
    names = plant.gain_names
    values = {k: torch.as_tensor(gains[k], dtype=torch.float64).reshape(-1) for k in names}
    m = values[names[0]].numel()
    if m != plan.num_pairs:
        raise ValueError(f"the plan is for {plan.num_pairs} pairs, got {m}")
    cert = SequentialCertifier(plan)
    envs = _Envs(plant, env, inner_loop, seed, device, {k: float(v[0]) for k, v in values.items()})
    rounds, t_all = [], time.perf_counter()
    while not cert.done:
        idx, n_new = cert.pending(), cert.round_episodes()
        ics = round_initial_states(plant, n_new, seed, cert.look + 1)
        t0 = time.perf_counter()
        k = failure_counts(policy, {n: v[idx] for n, v in values.items()}, ics, env=env,
                           inner_loop=inner_loop, seed=seed, device=device, compile=compile,
                           max_envs=max_envs, _envs=envs)
        cert.update(k)
        status = cert.status
        row = {"round": cert.look, "pairs": int(idx.numel()), "episodes_per_pair": n_new,
               "episodes": int(idx.numel()) * n_new,
               "wall_time_s": round(time.perf_counter() - t0, 3),
               "certified": int((status == 1).sum()), "refuted": int((status == -1).sum()),
               "undecided": int((status == 0).sum())}
        rounds.append(row)
        if log is not None:
            log(f"  round {row['round']}/{plan.rounds}: {row['pairs']} pairs x {n_new} "
                f"episodes in {row['wall_time_s']:.1f} s -> certified {row['certified']}, "
                f"refuted {row['refuted']}, undecided {row['undecided']}")
    upper, lower = cert.bounds()
    pairs = []
    for i in range(m):
        pairs.append({**{k: float(v[i]) for k, v in values.items()},
                      "decision": DECISIONS[int(cert.status[i])],
                      "failure_count": int(cert.failures[i]), "episodes": int(cert.episodes[i]),
                      "failure_upper": float(upper[i]), "failure_lower": float(lower[i]),
                      "decided_round": int(cert.decided_at[i])})
    return {"pairs": pairs, "rounds": rounds, "episodes": int(cert.episodes.sum()),
            "wall_time_s": round(time.perf_counter() - t_all, 3)}
