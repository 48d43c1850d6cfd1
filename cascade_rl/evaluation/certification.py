"""The certification pipeline: plan -> rounds of blocks of episodes -> counts -> decisions.

One path for both designs (``docs/certify.md``):

1. **Plan** (:func:`make_plan`): the looks, fixed before any episode, for the whole grid of
   ``m`` pairs — the adaptive design's :func:`~cascade_rl.safety.sequential.plan_rounds`, the
   fixed design's one look (:func:`~cascade_rl.safety.sequential.plan_fixed`). Each pair
   spends ``a / m`` of the family's error whichever share of the grid a job runs (sharding).
   :func:`certification_cost` gives its episodes and env steps before any work.
2. **Rounds**: round ``r`` draws its fresh episodes once for the whole grid
   (:func:`round_draws`, a generator seeded by ``(seed, r)``): episode ``j`` of the round is the
   same for every pair (common random numbers), so the blocks, the workers, a shard or a
   resume never change what an episode is.
3. **Blocks** (:func:`round_blocks`): the round's ``(pending pair, episode)`` entries, pair-major,
   cut into blocks of at most ``block_envs`` envs across pairs (balanced; without process noise
   at least one per worker), each run by
   :func:`run_block` on one closed-loop env through
   :func:`~cascade_rl.evaluation.rollout.failed_episodes` (a failure flag per episode, nothing
   else), on a :class:`~cascade_rl.evaluation.parallel.WorkerPool`.
4. **Counts**: the blocks' flags summed per pair (integers: any order, the same counts).
5. **Decisions**: :class:`~cascade_rl.safety.sequential.SequentialCertifier` makes the look;
   the finished round's counts are written atomically to the run dir with the plan's key
   (:class:`RoundState`), so a killed run resumes at its last finished round.

The rows (:func:`certify_pairs`' ``"pairs"``) are merged into the sweep's by
:mod:`cascade_rl.evaluation.jobs`.

Divergence: a block whose closed loop goes non-finite is split (by pairs) until the diverging
pairs are alone; such a pair fails every episode of the round (the sweep's convention).
Process noise (``env.noise_std > 0``) draws from the block's env, seeded by
``(seed, round, block)``: the same for any number of workers, not across shards (a shard's
blocks hold other pairs); without noise (the default) every episode is a function of its pair
and its draw alone.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from cascade_rl.envs.step import tensor_step
from cascade_rl.evaluation.parallel import WorkerPool
from cascade_rl.evaluation.rollout import episode_figures, failed_episodes, rollout_records
from cascade_rl.io import atomic_write_json
from cascade_rl.plants import EnvConfig, InnerLoopConfig, get_plant
from cascade_rl.plants.mismatch import draw_deployment, take_deployment
from cascade_rl.safety.sequential import (
    DECISIONS,
    RoundPlan,
    SequentialCertifier,
    plan_fixed,
    plan_rounds,
)

__all__ = ["DEFAULT_BLOCK_ENVS", "make_plan", "certification_cost", "round_generator",
           "round_draws", "RoundDraws", "Block", "round_blocks", "run_block", "padded_size",
           "shard_pairs",
           "RoundState", "certify_pairs"]

#: Envs per block by default: the fastest per CPU-second of 2048-16384 on the 2-core machine,
#: where the per-step overhead is spread the thinnest (``docs/performance.md``).
DEFAULT_BLOCK_ENVS = 16384


# ------------------------------------------------------------------------------------ plan
def make_plan(conf, num_pairs: int, fixed_episodes: int) -> RoundPlan:
    """The looks of ``conf`` (a :class:`~cascade_rl.config.ConfidenceConfig`) for a grid
    of ``num_pairs`` pairs: adaptive, :func:`~cascade_rl.safety.sequential.plan_rounds`; fixed,
    one look at ``fixed_episodes`` episodes per pair.

    Examples:
        >>> from cascade_rl.config import ConfidenceConfig
        >>> make_plan(ConfidenceConfig(design="adaptive", rounds=3), 99, 1000).sizes
        (100, 277, 766)
        >>> make_plan(ConfidenceConfig(), 99, 1000).sizes
        (1000,)
    """
    if conf.design == "adaptive":
        return plan_rounds(conf.target_failure, conf.level, num_pairs, region=conf.region,
                           rounds=conf.rounds, first=conf.first_round,
                           final_share=conf.final_share)
    return plan_fixed(fixed_episodes, conf.target_failure, conf.level, num_pairs,
                      region=conf.region)


def _num_pairs(cfg) -> int:
    """The pairs of a ``transfer`` (one), ``certify`` (``gains``' product, else one) or
    ``sweep`` (``grid``'s product) config."""
    grid = getattr(cfg, "gains", None) if hasattr(cfg, "target_delta") else \
        getattr(cfg, "grid", None) if hasattr(cfg, "report") else None
    return math.prod(len(v) for v in grid.values()) if grid else 1


def certification_cost(cfg) -> dict:
    """What a validated ``transfer``/``sweep``/``certify`` config will run, before any work.

    Returns:
        ``{"pairs", "figure_episodes", "certificate_episodes", "episodes", "env_steps"}``:
        the figures' episodes (every pair on ``eval.num_initial_states`` initial conditions,
        plus the reduced model's once), the adaptive certificate's at most (every pair at its
        last look; 0 for the fixed design, which certifies from the figures' episodes) and
        their sum, and that times the horizon. A shard's job runs its share of the pairs.

    Examples:
        >>> from cascade_rl.config.settings import compose_settings
        >>> cfg = compose_settings("sweep", ["confidence.design=adaptive",
        ...                                  "confidence.target_failure=1e-3"])
        >>> certification_cost(cfg)["certificate_episodes"]
        761607
    """
    m = _num_pairs(cfg)
    n = int(cfg.eval.num_initial_states)
    conf = cfg.confidence
    plan = make_plan(conf, m, n)
    share = len(shard_pairs(m, *_shard(cfg)))
    figures = share * n + n
    cert = share * plan.max_episodes if conf.design == "adaptive" else 0
    return {"pairs": share, "figure_episodes": figures, "certificate_episodes": cert,
            "episodes": figures + cert, "env_steps": (figures + cert) * int(cfg.env.max_steps)}


def _shard(cfg) -> tuple[int, int]:
    shard = getattr(cfg, "shard", None)
    return (0, 1) if shard is None else (int(shard.index), int(shard.count))


def shard_pairs(num_pairs: int, index: int, count: int) -> list[int]:
    """The pairs of shard ``index`` of ``count``: contiguous, balanced, in grid order.

    Examples:
        >>> [shard_pairs(5, i, 2) for i in range(2)]
        [[0, 1, 2], [3, 4]]
    """
    if not 0 <= int(index) < int(count):
        raise ValueError(f"shard index must be in [0, {count}), got {index}")
    lo = -(-num_pairs * int(index) // int(count))
    hi = -(-num_pairs * (int(index) + 1) // int(count))
    return list(range(lo, hi))


# ----------------------------------------------------------------------------------- draws
def round_generator(seed: int, look: int, stream: str = "initial_states") -> torch.Generator:
    """The generator of round ``look``'s draws of ``stream`` (independent across rounds and
    streams; ``"initial_states"`` is the adaptive design's generator since it has one)."""
    if stream == "initial_states":
        return torch.Generator().manual_seed(int(seed) * 1_000_003 + 7_919 * int(look) + 1)
    digest = hashlib.sha256(f"{int(seed)}/{int(look)}/{stream}".encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(digest[:8], "little") >> 1)


@dataclass(frozen=True)
class RoundDraws:
    """What round ``r`` draws for its ``n`` episodes, once for every pair: the outer initial
    states ``[n, obs_dim]`` (the evaluation distribution) and, under a declared mismatch, the
    deployed plant of each episode (a :class:`~cascade_rl.plants.deployment.Deployment` with
    ``[n]`` tensors, ``None``: the nominal plant), indexed by episode as the initial states
    are."""

    initial_states: torch.Tensor
    deployment: object = None

    def take(self, episodes: torch.Tensor) -> RoundDraws:
        """The draws of the given episodes (a block's)."""
        return RoundDraws(self.initial_states[episodes],
                          take_deployment(self.deployment, episodes))


def round_draws(plant, n: int, seed: int, look: int, *, mismatch=None,
                env: EnvConfig | None = None) -> RoundDraws:
    """Round ``look``'s ``n`` fresh episodes (:func:`round_generator`): the initial states
    and, with a non-nominal ``mismatch`` (a resolved
    :class:`~cascade_rl.plants.mismatch.MismatchDistribution`), each episode's plant, drawn
    i.i.d. from the stream ``"deployment"`` (independent of the initial states)."""
    ics = plant.physics.sample_outer((int(n),), round_generator(seed, look))
    if mismatch is None or mismatch.nominal:
        return RoundDraws(ics)
    dep = draw_deployment(plant, mismatch, (int(n),),
                          round_generator(seed, look, "deployment"), env=env)
    return RoundDraws(ics, dep)


# ---------------------------------------------------------------------------------- blocks
@dataclass(frozen=True)
class Block:
    """A block of one round's episodes: entry ``e`` is episode ``episodes[e]`` of pair
    ``pairs[e]`` (indices into the whole grid); ``seed`` seeds its env's process noise."""

    look: int
    index: int
    pairs: torch.Tensor
    episodes: torch.Tensor
    seed: int


def round_blocks(look: int, pairs: torch.Tensor, n: int, block_envs: int,
                 seed: int, min_blocks: int = 1) -> list[Block]:
    """The ``len(pairs) * n`` entries of round ``look`` (pair-major) in balanced blocks of at
    most ``block_envs`` envs, cutting across pairs, and at least ``min_blocks`` of them (as
    many as the entries allow: :func:`certify_pairs` asks for one per worker where an episode
    does not depend on its block, i.e. without process noise).

    Examples:
        >>> [b.pairs.tolist() for b in round_blocks(1, torch.tensor([4, 7]), 3, 4, seed=0)]
        [[4, 4, 4], [7, 7, 7]]
        >>> [len(b.pairs) for b in round_blocks(1, torch.arange(5), 10, 16, seed=0)]
        [12, 13, 12, 13]
    """
    pairs = torch.as_tensor(pairs, dtype=torch.int64).reshape(-1)
    total = pairs.numel() * int(n)
    if total == 0:
        return []
    k = min(total, max(-(-total // int(block_envs)), int(min_blocks)))
    out = []
    for i in range(k):
        flat = torch.arange(total * i // k, total * (i + 1) // k)
        out.append(Block(int(look), i, pairs[flat // n], flat % n,
                         _block_seed(seed, look, i)))
    return out


def _block_seed(seed: int, look: int, index: int) -> int:
    digest = hashlib.sha256(f"{int(seed)}/{int(look)}/{int(index)}/noise".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


_ENVS: dict = {}  # a process's closed-loop envs, by (plant, env, inner_loop, device, size)


def _env(plant, env: EnvConfig, inner_loop: InnerLoopConfig, device, size: int, gains,
         deployment=None):
    if deployment is not None:  # each block its own plants: its own env (not cached)
        return plant.closed_loop_env(env, inner_loop, (size,), gains, seed=0, device=device,
                                     deployment=deployment)
    key = (env.plant, repr(env), repr(inner_loop), str(device), int(size))
    if key not in _ENVS:
        if len(_ENVS) > 16:
            _ENVS.clear()
        _ENVS[key] = plant.closed_loop_env(env, inner_loop, (size,), gains, seed=0,
                                                device=device)
    cl = _ENVS[key]
    cl.set_gains({k: v.to(cl.device) for k, v in gains.items()})
    return cl


def padded_size(size: int, block_envs: int) -> int:
    """The compiled step's block size for ``size`` envs: a power of two in
    ``[block_envs / 8, block_envs]`` (capped at ``block_envs``), so that the rounds' varying
    sizes share at most four compiled steps (one per size would hit dynamo's recompile limit
    of 8 and fail the run).

    Examples:
        >>> [padded_size(t, 2**15) for t in (120, 9900, 13205, 31350)]
        [4096, 16384, 16384, 32768]
    """
    return min(block_envs, max(1 << (int(size) - 1).bit_length(), max(1, block_envs // 8)))


def run_block(task: tuple) -> torch.Tensor:
    """``[E]`` bool: which episodes of a block fail. ``task`` is ``(policy, env, inner_loop,
    gains, block, draws, device, compile, block_envs)`` with ``gains`` the block's own ``[E]``
    per name and ``draws`` its :class:`RoundDraws` (a module-level function: the worker pool
    pickles it). With ``compile`` the block is padded to :func:`padded_size` (repeating its
    last entry; the padding's flags are dropped)."""
    policy, env, inner_loop, gains, block, draws, device, compile, block_envs = task
    plant = get_plant(env.plant)
    pairs, ics, m = block.pairs, draws.initial_states, block.pairs.numel()
    dep = draws.deployment
    pad = padded_size(m, block_envs) - m if compile else 0
    if pad > 0:
        gains = {k: torch.cat([v, v[-1:].expand(pad)]) for k, v in gains.items()}
        pairs, ics = torch.cat([pairs, pairs[-1:].expand(pad)]), torch.cat(
            [ics, ics[-1:].expand(pad, ics.shape[-1])])
        dep = take_deployment(dep, torch.cat([torch.arange(m), torch.full((pad,), m - 1)]))
    return _run(plant, policy, env, inner_loop, gains, pairs, ics, block.seed, device, compile,
                split=False, deployment=dep)[:m]


def _run(plant, policy, env, inner_loop, gains, pairs, ics, seed, device, compile, split,
         deployment=None):
    m = pairs.numel()
    cl = _env(plant, env, inner_loop, device, m, gains, deployment)
    cl.base_env.rng.manual_seed(int(seed))
    try:
        if tensor_step(cl, compile=compile and not split) is None:  # compiled + noise: env.step
            records = rollout_records(cl, policy, ics.to(cl.device), plant=plant,
                                      steps=env.max_steps)
            return episode_figures(records, plant)["failed"].cpu()
        return failed_episodes(cl, policy, ics.to(cl.device), steps=env.max_steps,
                               compile=compile and not split).cpu()
    except ValueError as err:
        if "non-finite" not in str(err):
            raise
    distinct = torch.unique(pairs)
    if distinct.numel() == 1:  # a diverging pair: every episode counts as failed
        return torch.ones(m, dtype=torch.bool)
    lo = pairs <= distinct[distinct.numel() // 2 - 1]
    out = torch.empty(m, dtype=torch.bool)
    for part in (lo, ~lo):
        out[part] = _run(plant, policy, env, inner_loop, {k: v[part] for k, v in gains.items()},
                         pairs[part], ics[part], seed, device, compile, True,
                         take_deployment(deployment, part))
    return out


# ----------------------------------------------------------------------------- the state
class RoundState:
    """The finished rounds of a certification, kept in ``path`` (JSON, written atomically after
    each round) with ``key``, what the plan is (target, level, grid, rounds, seed, policy, env):
    a resume with another key is refused (:meth:`load`). A round killed half-way is run again
    from its start (the same draws), so a resumed run ends as an uninterrupted one."""

    def __init__(self, path: str | Path, key: dict, *, resume: bool = True):
        self.path, self.key, self.resume = Path(path), json.loads(json.dumps(key)), resume

    def load(self) -> dict | None:
        """The saved state, or ``None`` when there is none or this run does not resume (it
        then starts afresh and overwrites the file after its first round).

        Raises:
            ValueError: one line, when the saved plan is not this one (or the file is not a
                state file).
        """
        if not self.resume or not self.path.exists():
            return None
        try:
            doc = json.loads(self.path.read_text())
            saved = doc["plan"]
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"cannot resume from {self.path}: not a certification state "
                             f"({err})") from None
        if saved != self.key:
            diff = next(k for k in sorted(set(saved) | set(self.key))
                        if saved.get(k) != self.key.get(k))
            raise ValueError(f"cannot resume from {self.path}: its plan has {diff}="
                             f"{_short(saved.get(diff))}, this run {diff}="
                             f"{_short(self.key.get(diff))} (delete it or run in another dir)")
        return doc

    def save(self, cert: SequentialCertifier, rounds: list[dict]) -> None:
        atomic_write_json({"plan": self.key, "look": cert.look,
                           "failures": cert.failures.tolist(), "episodes": cert.episodes.tolist(),
                           "status": cert.status.tolist(), "decided_at": cert.decided_at.tolist(),
                           "rounds": rounds}, self.path)


def _short(value) -> str:
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _restore(cert: SequentialCertifier, doc: dict) -> list[dict]:
    cert.look = int(doc["look"])
    cert.failures = torch.tensor(doc["failures"], dtype=torch.int64)
    cert.episodes = torch.tensor(doc["episodes"], dtype=torch.int64)
    cert.status = torch.tensor(doc["status"], dtype=torch.int8)
    cert.decided_at = torch.tensor(doc["decided_at"], dtype=torch.int64)
    return list(doc["rounds"])


# ------------------------------------------------------------------------------- the run
def certify_pairs(policy, gains: Mapping[str, Sequence[float]], plan: RoundPlan, *,
                  env: EnvConfig, inner_loop: InnerLoopConfig, seed: int = 2024,
                  device: str | torch.device = "cpu", compile: bool = False,
                  workers: int = 1, block_envs: int = DEFAULT_BLOCK_ENVS,
                  pairs: Sequence[int] | None = None, state: RoundState | None = None,
                  pool: WorkerPool | None = None, log=None, mismatch=None) -> dict:
    """The certification of ``plan`` (for the whole grid ``gains``: name -> ``[m]``) on the
    pairs ``pairs`` (default: all; a shard's share), in rounds (module docstring).

    Keyword Args:
        env, inner_loop: the plant's configs (the true cost is evaluated).
        seed (int): seeds the rounds' draws (:func:`round_draws`) and the blocks' noise.
        compile (bool): step through the compiled env step.
        workers (int): processes (0: one per core); the counts do not depend on it.
        block_envs (int): envs per block at most.
        state (RoundState, optional): where the finished rounds are kept; a saved state of
            the same plan is resumed after its last finished round.
        pool (WorkerPool, optional): an open pool to use (else one of ``workers``).
        log (callable, optional): called with one line per round (e.g. ``print``).
        mismatch (MismatchDistribution, optional): each round's episodes run on plants drawn
            from it with their initial conditions (:func:`round_draws`; ``None``: nominal).

    Returns:
        ``{"pairs": [{"pair", gains..., "decision", "failure_count", "episodes",
        "failure_upper", "failure_lower", "decided_round"}], "rounds": [{"round", "pairs",
        "episodes_per_pair", "episodes", "wall_time_s", "certified", "refuted",
        "undecided"}], "episodes", "wall_time_s", "resumed_rounds"}`` for the pairs run; the
        bounds are at the level of each pair's last look.
    """
    plant = get_plant(env.plant)
    names = plant.gain_names
    if set(gains) != set(names):
        raise ValueError(f"gains must name {list(names)}, got {sorted(gains)}")
    values = {k: torch.as_tensor(gains[k], dtype=torch.float64).reshape(-1) for k in names}
    m = values[names[0]].numel()
    if m != plan.num_pairs:
        raise ValueError(f"the plan is for {plan.num_pairs} pairs, got {m}")
    if int(block_envs) < 1:
        raise ValueError(f"block_envs must be >= 1, got {block_envs}")
    mine = torch.as_tensor(list(range(m)) if pairs is None else list(pairs), dtype=torch.int64)
    run_values = {k: v.to(torch.get_default_dtype()) for k, v in values.items()}
    # the shard's certifier: the whole grid's plan (each pair's a / m), sized to its pairs
    cert = SequentialCertifier(replace(plan, num_pairs=int(mine.numel())))
    saved = state.load() if state is not None else None
    rounds = _restore(cert, saved) if saved is not None else []
    resumed = len(rounds)
    if log is not None and resumed:
        log(f"  resumed {state.path} after round {cert.look}/{plan.rounds}")
    own = pool is None
    pool = pool or WorkerPool(workers)
    # without process noise an episode is a function of its pair and draw alone, so the
    # blocks may follow the workers (every worker busy in the small rounds); with noise a
    # block's draws depend on its entries, so the blocks must not depend on the workers
    min_blocks = pool.workers if float(env.noise_std) == 0 else 1
    t_all = time.perf_counter()
    try:
        while not cert.done:
            local, n_new = cert.pending(), cert.round_episodes()
            look = cert.look + 1
            draws = round_draws(plant, n_new, seed, look, mismatch=mismatch, env=env)
            blocks = round_blocks(look, mine[local], n_new, block_envs, seed, min_blocks)
            t0 = time.perf_counter()
            tasks = [(policy, env, inner_loop, {k: v[b.pairs] for k, v in run_values.items()},
                      b, draws.take(b.episodes), device, compile, int(block_envs))
                     for b in blocks]
            counts = torch.zeros(m, dtype=torch.int64)
            for b, failed in zip(blocks, pool.map(run_block, tasks)):
                counts.scatter_add_(0, b.pairs, failed.to(torch.int64))
            cert.update(counts[mine[local]])
            status = cert.status
            row = {"round": cert.look, "pairs": int(local.numel()), "episodes_per_pair": n_new,
                   "episodes": int(local.numel()) * n_new,
                   "wall_time_s": round(time.perf_counter() - t0, 3),
                   "certified": int((status == 1).sum()), "refuted": int((status == -1).sum()),
                   "undecided": int((status == 0).sum())}
            rounds.append(row)
            if state is not None:
                state.save(cert, rounds)
            if log is not None:
                log(f"  round {row['round']}/{plan.rounds}: {row['pairs']} pairs x {n_new} "
                    f"episodes in {row['wall_time_s']:.1f} s -> certified {row['certified']}, "
                    f"refuted {row['refuted']}, undecided {row['undecided']}")
    finally:
        if own:
            pool.close()
    upper, lower = cert.bounds()
    out = []
    for i, p in enumerate(mine.tolist()):
        out.append({"pair": p, **{k: float(v[p]) for k, v in values.items()},
                    "decision": DECISIONS[int(cert.status[i])],
                    "failure_count": int(cert.failures[i]), "episodes": int(cert.episodes[i]),
                    "failure_upper": float(upper[i]), "failure_lower": float(lower[i]),
                    "decided_round": int(cert.decided_at[i])})
    return {"pairs": out, "rounds": rounds, "episodes": int(cert.episodes.sum()),
            "wall_time_s": round(time.perf_counter() - t_all, 3), "resumed_rounds": resumed}
