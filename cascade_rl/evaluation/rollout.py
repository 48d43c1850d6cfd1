"""The one deterministic rollout path of every evaluation (training's, transfer's, the sweep's).

:func:`rollout_records` runs a policy deterministically from given outer states for the
horizon, under ``torch.inference_mode()`` (no autograd graph, whatever the caller's grad mode),
and keeps only what the figures need; :func:`episode_figures` turns the records into
per-episode figures. Nothing here prints or writes.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cascade_rl.envs.base import OUTER_STATE
from cascade_rl.envs.step import TensorStep, tensor_step
from cascade_rl.plants import CascadePlant
from cascade_rl.policy.deterministic import deterministic_action

__all__ = ["evaluation_initial_states", "rollout_records", "failed_episodes",
           "episode_figures", "is_trained"]


def evaluation_initial_states(plant: CascadePlant, n: int = 100, seed: int = 2024) -> torch.Tensor:
    """The N evaluation initial conditions (``docs/spec.md`` §6), drawn once from a fixed seed.

    Args:
        plant (CascadePlant): whose initial-state distribution is drawn.
        n (int): number of initial conditions. Defaults to 100.
        seed (int): seed of the draw (the same set for every gain pair). Defaults to 2024.

    Returns:
        Tensor ``[n, obs_dim]`` of outer states (inner states and filters start at zero).

    Examples:
        >>> from cascade_rl.plants import get_plant
        >>> q = get_plant("quadrotor")
        >>> torch.equal(evaluation_initial_states(q, 5), evaluation_initial_states(q, 5))
        True
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return plant.physics.sample_outer((n,), torch.Generator().manual_seed(int(seed)))


@torch.inference_mode()
def rollout_records(env: EnvBase, policy, initial_states: torch.Tensor, *,
                    plant: CascadePlant, steps: int | None = None,
                    gains: dict | None = None, compile: bool = False,
                    step_hook=None) -> dict[str, torch.Tensor]:
    """Deterministic rollout of ``policy`` from ``initial_states``, keeping the figures' inputs.

    Args:
        env (EnvBase): a reduced or closed-loop env of ``plant`` with batch shape
            ``initial_states.shape[:-1]``.
        policy: a TensorDict module writing ``"action"``.
        initial_states (Tensor): ``[*B, obs_dim]`` outer states.

    Keyword Args:
        plant (CascadePlant): the plant (reference and control entries, certificate state).
        steps (int, optional): defaults to the env's horizon.
        gains (dict, optional): the closed loop's gains ``[G]`` for a ``[G, N]`` batch (for the
            certificate's initial error state); ``None``: the env's own.
        step_hook (callable, optional): called with each step's tensordict (root: state and
            action at ``t``; ``"next"``: the post-step entries), e.g. a
            :class:`~cascade_rl.safety.coupling.CouplingMonitor`; its return value is ignored.
            With a hook the rollout steps through ``env.step`` (the hook reads each step's
            tensordict).
        compile (bool): step through ``torch.compile(fullgraph=True)`` (results equal to the
            eager ones within float32 rounding, ``docs/performance.md``). Defaults to ``False``.

    The env steps through its :class:`~cascade_rl.envs.TensorStep` (the same functions as
    ``env.step``, bit-identical in eager mode) where it has one, else through ``env.step``.
    The finite checks are deferred: one on-device flag over the rollout, checked once at the
    end; if it is set the rollout runs again from the same start (same generator state) with
    ``env.step``'s checks at every step, which raise its ``ValueError`` with ``at step t``
    appended (``non-finite action at env indices [[3]] (showing up to 8) at step 17``); the
    rerun calls the policy again, so it must be a function of its input (a deterministic
    evaluation policy is).

    Returns:
        Tensors in the env's dtype: ``cost``, ``reward`` and ``reference`` (the policy's raw
        inner reference) ``[*B, T]``; ``final`` ``[*B, obs_dim]``, the last outer state; on a
        closed loop also ``tracking_error`` and ``control`` (the inner loop's control input
        before the plant's clip) ``[*B, T]`` and ``xi0`` ``[*B, n]`` (float64), the
        certificate's error state at the first step.
    """
    if initial_states.shape[:-1] != env.batch_size:
        raise ValueError(f"initial_states batch {tuple(initial_states.shape[:-1])} != env batch "
                         f"{tuple(env.batch_size)}")
    steps = steps or getattr(env, "max_steps", None) or env.base_env.max_steps
    td = env.reset(TensorDict({OUTER_STATE: initial_states.to(env.device)}, env.batch_size))
    closed = "tracking_error" in env.observation_spec.keys()
    keys = ["cost", "reward"] + (["tracking_error", "plant_action"] if closed else [])
    stepper = None if step_hook is not None else tensor_step(env, compile=compile)
    if stepper is not None:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            record, xi0, final = _fast_records(stepper, env, policy, td, steps, plant, gains,
                                               keys)
    else:
        record, xi0, final = _env_records(env, policy, td, steps, plant, gains, keys,
                                          step_hook)
    out = {}  # one record at a time, so the peak holds one extra copy, not one of each
    for k in list(record):
        out[k] = record.pop(k).movedim(0, -1).contiguous()
    if closed:
        out["control"] = out.pop("plant_action")
        out["xi0"] = xi0
    out["final"] = final
    return out


@torch.inference_mode()
def failed_episodes(env: EnvBase, policy, initial_states: torch.Tensor, *,
                    steps: int | None = None, compile: bool = False) -> torch.Tensor:
    """Which episodes of a deterministic rollout fail (any post-step cost): the certificate's
    input and nothing else — no per-step record, one running cost sum.

    The same episodes as :func:`rollout_records` (the env's :class:`~cascade_rl.envs.TensorStep`,
    the policy's deterministic action on tensors,
    :func:`~cascade_rl.policy.deterministic.deterministic_action`) and the same
    flags as ``episode_figures(rollout_records(...))["failed"]`` bit for bit in eager mode (the
    cost is an indicator, so the running sum is exact). The finite checks are deferred as in
    :func:`rollout_records`: a non-finite step reruns the rollout checked and raises its
    ``ValueError`` (``... at step t``).

    Args:
        env (EnvBase): an env with a tensor step, batch ``initial_states.shape[:-1]``.
        policy: a :func:`~cascade_rl.policy.network.make_actor` policy (or a policy file's).
        initial_states (Tensor): ``[*B, obs_dim]`` outer states.

    Keyword Args:
        steps (int, optional): defaults to the env's horizon.
        compile (bool): step through the compiled env step.

    Returns:
        ``[*B]`` bool on the env's device.

    Raises:
        ValueError: the env has no tensor step or the policy no tensor path (this path never
            falls back to the slow one silently), or the rollout went non-finite.
    """
    if initial_states.shape[:-1] != env.batch_size:
        raise ValueError(f"initial_states batch {tuple(initial_states.shape[:-1])} != env batch "
                         f"{tuple(env.batch_size)}")
    stepper = tensor_step(env, compile=compile)
    act = deterministic_action(policy)
    if stepper is None or act is None:
        raise ValueError("failed_episodes needs an env with a TensorStep and a make_actor "
                         f"policy, got {type(env).__name__} and {type(policy).__name__}")
    steps = steps or getattr(env, "max_steps", None) or env.base_env.max_steps
    td = env.reset(TensorDict({OUTER_STATE: initial_states.to(env.device)}, env.batch_size))
    rng = stepper.base.rng.get_state()
    carry0, obs0 = stepper.carry(td), td.get("observation")

    def run(checked: bool):
        carry, obs = carry0, obs0
        total = torch.zeros(env.batch_size, dtype=obs0.dtype, device=env.device)
        bad = torch.zeros((), dtype=torch.bool, device=env.device)
        for t in range(steps):
            action = act(obs)  # the policy keeps its shape: checked at the first step
            new, out, flag, action = stepper.advance(
                carry, action, t, checked,
                action_checked=t > 0 and action.dtype == stepper.action_dtype)
            bad |= flag
            total += out["cost"][..., 0]
            carry, obs = new, out["observation"]
        return total >= 1, bad

    failed, bad = run(False)
    if bool(bad):  # the one host sync of the checks: rerun, checking every step
        stepper.base.rng.set_state(rng)
        failed, _ = run(True)  # raises, or the flag was a finite sum that overflowed
    return failed


def _record(record: dict, shape, t: int, values) -> None:
    """Writes step ``t``'s values into the preallocated time-major ``[T, *B]`` records (one
    contiguous row per step; a column of ``[*B, T]`` would touch a cache line per env),
    allocated on the first step; turned into ``[*B, T]`` by one copy at the end."""
    for k, v in zip(record, values):
        if record[k] is None:
            record[k] = torch.empty(shape, dtype=v.dtype, device=v.device)
        record[k][t].copy_(v)


def _fast_records(stepper: TensorStep, env: EnvBase, policy, td, steps: int,
                  plant: CascadePlant, gains, keys: list[str]):
    """:func:`rollout_records`' loop on the env's :class:`TensorStep`: no TensorDict per step
    but the policy's input, one deferred finite check."""
    closed = "tracking_error" in keys
    ref_i, ctrl_i = plant.physics.reference_index, plant.physics.control_index
    batch = env.batch_size
    shape = (steps, *batch)
    in_keys = list(getattr(policy, "in_keys", []) or [])
    only_obs = in_keys == ["observation"]
    rng = stepper.base.rng.get_state()
    carry0, obs0 = stepper.carry(td), td.get("observation")
    act = deterministic_action(policy) if only_obs else None

    def run(checked: bool):
        record = {k: None for k in ["reference", *keys]}
        carry, obs, xi0 = carry0, obs0, None
        bad = torch.zeros((), dtype=torch.bool, device=env.device)
        for t in range(steps):
            if act is not None:
                action = act(obs)
            else:
                inputs = {"observation": obs} if only_obs else {**carry, "observation": obs}
                action = policy(TensorDict(inputs, batch)).get("action")
            new, out, flag, action = stepper.advance(carry, action, t, checked)
            bad |= flag
            values = [action[..., ref_i]]
            for k in keys:
                v = out[k]
                values.append(v[..., ctrl_i] if k == "plant_action" else v[..., 0])
            _record(record, shape, t, values)
            if closed and t == 0:
                step_td = TensorDict({**carry, "action": action, "next": {**new, **out}}, batch)
                xi0 = plant.safety.error_state(step_td, env, gains)
            carry, obs = new, out["observation"]
        return record, xi0, carry[OUTER_STATE], bad

    result = run(False)
    if bool(result[3]):  # the one host sync of the checks: rerun, checking every step
        stepper.base.rng.set_state(rng)
        checked = run(True)  # raises, or the flag was a finite sum that overflowed
        result = checked
    return result[:3]


def _env_records(env: EnvBase, policy, td, steps: int, plant: CascadePlant, gains,
                 keys: list[str], step_hook=None):
    """:func:`rollout_records`' loop through ``env.step`` (envs without a TensorStep)."""
    closed = "tracking_error" in keys
    ref_i, ctrl_i = plant.physics.reference_index, plant.physics.control_index
    # preallocated time-major [T, *B] records: one contiguous row written per step (a column
    # of [*B, T] would touch a cache line per env), turned into [*B, T] by one copy at the end
    shape = (steps, *env.batch_size)
    record = {k: None for k in ["reference", *keys]}
    xi0 = final = None
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(steps):
            td = env.step(policy(td))
            if step_hook is not None:
                step_hook(td)
            nxt = td.get("next")
            values = [td.get("action")[..., ref_i]]
            for k in keys:
                v = nxt.get(k)
                values.append(v[..., ctrl_i] if k == "plant_action" else v[..., 0])
            _record(record, shape, t, values)
            if closed and t == 0:
                xi0 = plant.safety.error_state(td, env, gains)
            final = nxt.get(OUTER_STATE)
            # the next step's input is the "next" entry itself: it holds every state entry the
            # env reads and the observation the policy reads (what step_mdp keeps); the root's
            # transient keys are not carried, the reward stays in it unread
            td = nxt
    return record, xi0, final


def episode_figures(records: dict[str, torch.Tensor], plant: CascadePlant) -> dict:
    """Per-episode figures ``[*B]`` of :func:`rollout_records`' output, in its dtype.

    ``failed`` (any post-step cost, bool), ``cost`` (steps with cost), ``return``
    (undiscounted), ``final_distance`` (to the goal), ``reference_variation``
    (``sum_{t>=1} |r_t - r_{t-1}|`` of the raw reference) and, on a closed loop,
    ``tracking_error`` (mean over the episode).
    """
    cost, ref = records["cost"], records["reference"]
    out = {
        "failed": cost.sum(-1) >= 1,
        "cost": cost.sum(-1),
        "return": records["reward"].sum(-1),
        "final_distance": plant.task.final_distance(records["final"]),
        "reference_variation": (ref[..., 1:] - ref[..., :-1]).abs().sum(-1),
    }
    if "tracking_error" in records:
        out["tracking_error"] = records["tracking_error"].mean(-1)
    return out


def is_trained(figures: dict, delta: float = 0.025, goal_distance: float = 0.25) -> bool:
    """"Trained" (``docs/spec.md`` §4): failure probability <= delta and mean final distance
    <= goal_distance.

    Args:
        figures (dict): :func:`episode_figures` on the reduced model.
        delta (float): failure tolerance. Defaults to 0.025.
        goal_distance (float): "ends near the goal" (our choice). Defaults to 0.25.
    """
    p_fail = figures["failed"].float().mean().item()
    dist = figures["final_distance"].mean().item()
    return p_fail <= delta and math.isfinite(dist) and dist <= goal_distance
