"""Batched transfer evaluation of one policy over a grid of inner-loop gains (docs/spec.md §5-§6).

:func:`evaluate_gain_grid` is the one code path behind ``cascade_rl.transfer`` (one gain pair)
and ``cascade_rl.sweep`` (a whole grid): it runs the deterministic policy on the plant's
closed-loop full-order env for ``G`` gain pairs × ``N`` initial conditions as one batch of envs
of shape ``[G, N]`` (per-env gains), once on the reduced model from the same ``N`` initial
conditions, both through :func:`~cascade_rl.evaluation.rollout.rollout_records`, and returns one
flat, JSON-ready dict per pair: the measured figures and the Theorem-1 terms and bounds (keys:
:func:`~.grid_rows.pair_keys`: the plant's gain names, then the figure and reduced keys).

Units, the row keys and the bound terms of a row (see ``docs/sweep.md``):
:mod:`cascade_rl.evaluation.grid_rows`; the ``"settings"`` block and the split of the
reduced figures: :mod:`cascade_rl.evaluation.grid_output`.

Every plant (``env.plant``) runs the same code path with its own envs, gains (the row keys,
e.g. ``k_p``/``k_i`` for the motor cart; see :func:`~.grid_rows.grid_keys`), inner reference,
certificate and Lipschitz constant (:class:`~cascade_rl.plants.CascadePlant`).

Divergence: the env raises ``ValueError`` on a non-finite state. A batch that raises is split in
halves and re-run until the offending pairs are alone; such a pair is reported with
``diverged = True``, ``failure_probability = 1.0`` (counted as failed: the state left the
numbers) and ``None`` for everything measured. With a finite control limit (the quadrotor's
default moment limit, 10 N·m) an unstable loop saturates instead and stays finite, so unstable
gains show as failures, large ``max_tracking_error``, ``control_saturated`` and
``alpha = None`` rather than as ``diverged``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch

from cascade_rl.config.memory import MAX_BYTES, check_grid_memory
from cascade_rl.evaluation.grid_rows import (
    diverged_row,
    num,
    pair_dicts,
    row_figures,
    with_confidence,
)
from cascade_rl.evaluation.rollout import rollout_records
from cascade_rl.plants import EnvConfig, InnerLoopConfig, get_plant
from cascade_rl.plants.mismatch import expand_deployment
from cascade_rl.safety.coupling import CouplingMonitor

__all__ = ["evaluate_gain_grid", "evaluate_reduced"]


def _chunks(g: int, n: int, max_envs: int, workers: int, noisy: bool) -> list[list[int]]:
    """The pairs of each batch: chunks of at most ``max(1, max_envs // n)`` pairs; chunk ``c``
    seeds its envs with ``seed + c``. With process noise the chunks are that size (their draws
    depend on the chunk, so they must not depend on ``workers``); without, a pair's figures do
    not depend on its chunk and the chunks are balanced over the workers (their count a
    multiple of ``workers``; one worker keeps the first layout).

    Examples:
        >>> [len(c) for c in _chunks(99, 1000, 2**15, 2, noisy=False)]
        [24, 25, 25, 25]
        >>> [len(c) for c in _chunks(99, 1000, 2**15, 2, noisy=True)]
        [32, 32, 32, 3]
    """
    per = max(1, max_envs // n)
    k = -(-g // per)
    balanced = not noisy and workers > 1
    if balanced:
        k = min(g, -(-k // workers) * workers)
    bounds = [g * i // k if balanced else min(g, i * per) for i in range(k + 1)]
    return [list(range(a, b)) for a, b in zip(bounds, bounds[1:]) if b > a]


def _grid_chunk(task: tuple) -> list[dict]:
    """The rows of one chunk of pairs ``[g, N]`` (a module-level function: the worker pool
    pickles it). A chunk that goes non-finite is split in halves down to single pairs."""
    (policy, sub, initial_states, env, inner_loop, delta, margin, seed, device, compile,
     coupling, deployment) = task
    plant = get_plant(env.plant)
    n, d = initial_states.shape
    g = len(next(iter(sub.values())))
    kw = {"env": env, "inner_loop": inner_loop, "delta": delta, "margin": margin,
          "plant": plant}
    cl = plant.closed_loop_env(  # under a mismatch: episode j's plant at every pair
        env, inner_loop, (g, n), {k: v[:, None].expand(g, n) for k, v in sub.items()},
        seed=seed, device=device, deployment=expand_deployment(deployment, g))
    monitor = CouplingMonitor(lambda td: plant.transition_gap(td, env),
                              float(env.noise_std)) if float(env.noise_std) > 0 else None
    try:
        records = rollout_records(cl, policy, initial_states.to(cl.device).expand(g, n, d),
                                  plant=plant, steps=env.max_steps, gains=sub,
                                  compile=compile, step_hook=monitor)
    except ValueError as err:
        if "non-finite" not in str(err):
            raise
        if g > 1:  # find the offending pairs: halves, down to single pairs
            half = g // 2
            return (_grid_chunk((policy, {k: v[:half] for k, v in sub.items()}, *task[2:])) +
                    _grid_chunk((policy, {k: v[half:] for k, v in sub.items()}, *task[2:])))
        return [diverged_row({k: float(v[0]) for k, v in sub.items()}, **kw)]
    return pair_dicts(sub, records, **kw, monitor=monitor, coupling=coupling)


def evaluate_reduced(policy, initial_states: torch.Tensor, *, env: EnvConfig, seed: int = 2024,
                     device: str | torch.device = "cpu", compile: bool = False) -> dict:
    """The policy on the reduced model from ``initial_states`` ``[N, obs_dim]`` (true cost,
    margin 0), for the plant ``env.plant`` (``compile``: see :func:`rollout_records`).

    Returns:
        ``{"reduced_failure_probability", "reduced_return", "reduced_final_distance"}``: means
        over the N episodes (probability, undiscounted return, m).
    """
    n = initial_states.shape[0]
    plant = get_plant(env.plant)
    red = plant.make_reduced_env(env, n, cost_margin=0.0, seed=seed, device=device)
    records = rollout_records(red, policy, initial_states.to(red.device), plant=plant,
                              steps=env.max_steps, compile=compile)
    fig = row_figures(records, plant)
    return {"reduced_failure_probability": num(fig["failed"].mean()),
            "reduced_return": num(fig["return"].mean()),
            "reduced_final_distance": num(fig["final_distance"].mean())}


def evaluate_gain_grid(
    policy,
    gains: Mapping[str, torch.Tensor | Sequence[float]],
    initial_states: torch.Tensor,
    *,
    env: EnvConfig,
    inner_loop: InnerLoopConfig,
    delta: float = 0.025,
    lyapunov_margin: float = 0.2,
    seed: int = 2024,
    device: str | torch.device = "cpu",
    max_envs: int = 2**15,
    max_bytes: int = MAX_BYTES,
    confidence: float = 0.95,
    target_failure: float = 0.01,
    compile: bool = False,
    certify_confidence: float | None = None,
    pool=None,
    deployment=None,
) -> list[dict]:
    """Transfer figures and Theorem-1 terms of ``G`` gain pairs, run as batches ``[g, N]``.

    The closed loop evaluates the plant's *true* cost (``env.cost_margin`` is ignored); ``env``
    supplies the plant (``env.plant``), horizon, bounds and noise; ``inner_loop`` the loop's
    other settings (its own gains are ignored: ``gains`` are used).

    Args:
        policy: deterministic ``TensorDictModule`` ``"observation" -> "action"``.
        gains (mapping): the plant's gains by name, each ``[G]`` (pair ``g`` is entry ``g`` of
            each), e.g. ``{"omega_n": [2.0, 6.0], "zeta": [0.5, 0.5]}``.
        initial_states (Tensor): ``[N, obs_dim]`` outer initial states shared by every pair.

    Keyword Args:
        env (EnvConfig): the plant's env config.
        inner_loop (InnerLoopConfig): the plant's inner-loop config.
        delta (float): reduced-order failure tolerance of the theorem. Defaults to 0.025.
        lyapunov_margin (float): ``margin`` of the plant's Lyapunov certificate, in (0, 1].
            Defaults to 0.2.
        seed (int): seed of the envs' generators (process noise). Defaults to 2024.
        device: where the envs and the policy run. Defaults to ``"cpu"``.
        max_envs (int): envs per batch: the pairs run in chunks of ``max(1, max_envs // N)``
            so that memory stays bounded (the paper's 99 × 100 grid is one batch). Chunk ``c``
            seeds its envs with ``seed + c`` (only the process noise depends on it).
        max_bytes (int): refuse up front (``ValueError`` with the estimate) when one pair's
            ``N`` envs alone would need more memory than this. Defaults to 8 GiB.
        confidence (float): level of the coupling bound's sampling error and, unless
            ``certify_confidence`` is given, of the exact (Clopper–Pearson) one-sided bounds
            ``failure_upper`` on each pair's failure probability from its ``failure_count``
            of ``N``. Defaults to 0.95.
        target_failure (float): a pair is ``certified`` when ``failure_upper`` is at most
            this, ``refuted`` when the lower bound at the same level exceeds it. Defaults to
            0.01.
        certify_confidence (float, optional): the per-pair level of ``failure_upper`` (the
            jobs pass the Bonferroni level ``1 - (1 - level) / m`` for a joint region).
        compile (bool): compile the env step (:func:`rollout_records`). Defaults to ``False``.
        pool (WorkerPool, optional): runs the chunks on its workers
            (:class:`~cascade_rl.evaluation.parallel.WorkerPool`); the rows are the same.
        deployment (Deployment, optional): the deployed plant of each of the ``N`` episodes
            (tensors ``[N]``: episode ``j`` runs on plant ``j`` at every pair, with initial
            condition ``j``; :func:`~cascade_rl.plants.mismatch.draw_deployment`); ``None``:
            the nominal plant. The reduced model stays the nominal one.

    Returns:
        ``G`` dicts (keys :func:`pair_keys`), in the order of the gains. A pair whose closed
        loop went non-finite has ``diverged = True`` and ``failure_probability = 1.0``.

    Examples:
        >>> from cascade_rl.policy.network import make_actor
        >>> from cascade_rl.policy.file import DeterministicPolicy
        >>> from cascade_rl.evaluation.rollout import evaluation_initial_states
        >>> from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
        >>> pol = DeterministicPolicy(make_actor([-5.0, -0.1], [5.0, 0.1]))
        >>> ics = evaluation_initial_states(get_plant("quadrotor"), 4)
        >>> rows = evaluate_gain_grid(pol, {"omega_n": [2.0, 6.0], "zeta": [0.5, 0.5]}, ics,
        ...                           env=QuadrotorEnvConfig(max_steps=10),
        ...                           inner_loop=QuadrotorInnerLoopConfig())
        >>> [r["omega_n"] for r in rows], rows[0]["bound_reason"]
        ([2.0, 6.0], 'no transition noise (L = inf)')
    """
    plant = get_plant(env.plant)
    names = plant.gain_names
    if set(gains) != set(names):
        raise ValueError(f"gains must name {list(names)}, got {sorted(gains)}")
    as_given = {k: torch.as_tensor(gains[k], dtype=torch.float64).reshape(-1) for k in names}
    shapes = {k: tuple(v.shape) for k, v in as_given.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"the gains must have one length each, got {shapes}")
    labels = [dict(zip(names, vals)) for vals in zip(*(as_given[k].tolist() for k in names))]
    values = {k: v.to(torch.get_default_dtype()) for k, v in as_given.items()}
    d = plant.physics.outer_dim
    if initial_states.ndim != 2 or initial_states.shape[-1] != d:
        raise ValueError(f"initial_states must be [N, {d}], got {tuple(initial_states.shape)}")
    n = initial_states.shape[0]
    check_grid_memory(n, env.max_steps, max_bytes)
    reduced = evaluate_reduced(policy, initial_states, env=env, seed=seed, device=device,
                               compile=compile)
    delta_bound = max(float(delta), reduced["reduced_failure_probability"])
    coupling = {"reduced_failures": round(reduced["reduced_failure_probability"] * n),
                "n_reduced": n, "confidence": confidence}
    noisy = float(env.noise_std) > 0
    chunks = _chunks(len(labels), n, int(max_envs), 1 if pool is None else pool.workers, noisy)
    tasks = [(policy, {k: v[idx] for k, v in values.items()}, initial_states, env, inner_loop,
              delta_bound, lyapunov_margin, seed + c, device, compile, coupling, deployment)
             for c, idx in enumerate(chunks)]
    rows = []
    for chunk_rows in (pool.map(_grid_chunk, tasks) if pool is not None
                       else map(_grid_chunk, tasks)):
        rows += chunk_rows
    rows = with_confidence(rows, n, confidence if certify_confidence is None
                            else certify_confidence, target_failure, names)
    return [{**row, **label, **reduced} for row, label in zip(rows, labels)]
