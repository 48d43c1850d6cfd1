"""Batched transfer evaluation of one policy over a grid of inner-loop gains (SPEC §5-§6).

:func:`evaluate_gain_grid` is the one code path behind ``cascade_rl.transfer`` (one gain pair)
and ``cascade_rl.sweep`` (a whole grid): it runs the deterministic policy on the closed-loop
full-order env for ``G`` gain pairs × ``N`` initial conditions as one batch of envs of shape
``[G, N]`` (per-env gains through :func:`~cascade_rl.envs.make_closed_loop_env`), once on the
reduced model from the same ``N`` initial conditions, and returns one flat, JSON-ready dict per
pair: the measured figures and the Theorem-1 terms and bounds (keys: :data:`PAIR_KEYS`).

Units: positions m, angles rad, ``L`` per rad (``L_P`` per P-norm unit), probabilities in [0, 1].
Non-finite numbers (``alpha`` where the loop does not contract, a vacuous bound) are ``None``
(JSON ``null``), never NaN.

Bound terms (see ``docs/sweep.md``):

* ``e0``, ``D``: :func:`~cascade_rl.safety.rollout_terms` on the per-step pitch error
  ``|theta_t - theta*_t|`` (the env's ``("next", "tracking_error")``) and the policy's pitch
  reference ``theta*_t = clip(action[..., 1], ±theta_max)``.
* analytic ``alpha``, ``beta``, ``c_e``: :func:`~cascade_rl.safety.analytic_alpha_beta` (P-norm
  of the error state ``xi = [theta - theta*, theta_dot, q]``, Lyapunov ``margin``); the bound is
  ``1 - delta - L_P / (1 - alpha) (e0_P + beta D)`` with ``L_P = L c_e`` and
  ``e0_P = mean_n ||xi_0||_P`` (``= sqrt(p11) e0`` when the rate and filter start at 0).
* fitted ``alpha_fit``, ``beta_fit``: :func:`~cascade_rl.safety.fit_alpha_beta` on the per-step
  episode means; bound ``1 - delta - L / (1 - alpha_fit) (e0 + beta_fit D)``.
* ``L``: :func:`~cascade_rl.safety.lipschitz_tv` with ``F_max = m g + dF_max``.
* ``delta``: the larger of the configured tolerance and the reduced model's measured failure
  probability (the theorem needs a ``delta`` the reduced-order policy meets).

Other plants (``env.name``, :mod:`cascade_rl.envs.registry`): the same code path with the
plant's own envs, gains (the row keys, e.g. ``k_p``/``k_i`` for the motor cart; see
:func:`grid_keys`), inner reference, certificate and Lipschitz constant (``docs/motor_cart.md``).

Divergence: the env raises ``ValueError`` on a non-finite state. A batch that raises is split in
halves and re-run until the offending pairs are alone; such a pair is reported with
``diverged = True``, ``failure_probability = 1.0`` (counted as failed: the state left the
numbers) and ``None`` for everything measured. With the default moment limit (10 N·m) the pitch
loop saturates instead and stays finite, so unstable gains show as failures, large
``max_tracking_error`` and ``alpha = None`` rather than as ``diverged``.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from cascade_rl.checkpoint import load_policy
from cascade_rl.config import ConfigError, EnvConfig, InnerLoopConfig, to_settings
from cascade_rl.envs.registry import PlantSpec, get_plant
from cascade_rl.safety import (
    NO_CONTRACTION,
    REASONS,
    fit_alpha_beta,
    p_norm,
    rollout_terms,
    transfer_bound,
)

__all__ = [
    "PAIR_KEYS", "GRID_KEYS", "REDUCED_KEYS", "DIVERGED_REASON", "SATURATED_REASON",
    "evaluate_gain_grid", "evaluate_reduced", "load_eval_policy", "run_policy_job",
    "split_reduced", "run_settings", "grid_keys", "pair_keys",
]

#: Reason of a vacuous bound at a pair whose closed loop went non-finite.
DIVERGED_REASON = "closed loop diverged (non-finite state)"
#: Reason of a vacuous analytic bound where the pitch moment hit its limit (not linear any more).
SATURATED_REASON = "pitch moment saturated (linear certificate does not apply)"

#: Reduced-model figures, the same for every pair (``sweep.json`` keeps them once).
REDUCED_KEYS = ("reduced_failure_probability", "reduced_return", "reduced_final_distance")
#: One row of ``sweep.json``'s ``"grid"`` and of the report's table, in order.
GRID_KEYS = (
    "omega_n", "zeta", "diverged", "failure_probability", "safe_probability", "tracking_error",
    "max_tracking_error", "return", "final_distance", "moment_saturated", "e0", "e0_P", "D",
    "rho", "alpha", "beta", "c_e", "alpha_fit", "beta_fit", "L", "L_P", "delta_bound",
    "bound", "bound_vacuous", "bound_reason", "bound_fit", "bound_fit_vacuous",
    "bound_fit_reason",
)
#: Every key of a per-pair dict of :func:`evaluate_gain_grid`.
PAIR_KEYS = GRID_KEYS + REDUCED_KEYS


def grid_keys(plant: str | PlantSpec = "quadrotor") -> tuple[str, ...]:
    """The keys of a grid row for ``plant``: :data:`GRID_KEYS` with the plant's gain names in
    place of ``omega_n``/``zeta`` and its saturation flag in place of ``moment_saturated``.

    Examples:
        >>> grid_keys("motor_cart")[:2], grid_keys() == GRID_KEYS
        (('k_p', 'k_i'), True)
    """
    spec = get_plant(plant) if isinstance(plant, str) else plant
    rename = {"omega_n": spec.gain_names[0], "zeta": spec.gain_names[1],
              "moment_saturated": spec.saturation_key}
    return tuple(rename.get(k, k) for k in GRID_KEYS)


def pair_keys(plant: str | PlantSpec = "quadrotor") -> tuple[str, ...]:
    """Every key of a per-pair dict of :func:`evaluate_gain_grid` for ``plant``."""
    return grid_keys(plant) + REDUCED_KEYS


def _num(x) -> float | None:
    """A finite Python float, or ``None`` for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def load_eval_policy(path: str | Path, device: str | torch.device = "cpu"):
    """:func:`~cascade_rl.checkpoint.load_policy`, with every failure as a message naming the file.

    The returned policy writes only the deterministic ``"action"``, so the actor's log-prob
    (``return_log_prob``), which it would compute and drop at every step, is switched off: the
    actions are unchanged and a 99 × 100 sweep runs about 10 % faster.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a readable cascade_rl policy.
    """
    try:
        policy = load_policy(path, device)
    except (FileNotFoundError, ValueError):
        raise
    except Exception as err:  # a policy file whose spec/weights do not build an actor
        raise ValueError(f"cannot build a policy from {path}: {err}") from err
    for module in policy.modules():
        if hasattr(module, "return_log_prob"):
            module.return_log_prob = False
    return policy


@torch.no_grad()

def run_policy_job(cfg, schema: type, run, run_dir: str | Path) -> int:
    """The shared body of the policy entry points (``transfer``, ``sweep``, ``certify``).

    Validates ``cfg`` against ``schema``, loads ``settings.policy`` with
    :func:`load_eval_policy` and calls ``run(settings, run_dir, policy)``.

    Returns:
        0, or 2 after printing ``error: ...`` when a config value is invalid or the policy file
        is missing or corrupt (nothing is written then).
    """
    try:
        settings = to_settings(cfg, schema)
        policy = load_eval_policy(settings.policy, settings.device)
    except (ConfigError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    run(settings, run_dir, policy)
    return 0


def _rollout(env: EnvBase, policy, initial_states: torch.Tensor, steps: int,
             plant: PlantSpec | None = None, gains: tuple | None = None) -> dict:
    """Deterministic rollout from ``initial_states`` keeping only what the figures need.

    Returns float64 tensors ``[*B, T]``: ``cost``, ``reward``, ``reference`` (the policy's raw
    inner reference, the quadrotor's ``theta*``) and, on the closed loop, ``tracking_error`` and
    ``moment`` (the inner loop's control input before the plant's clip: the PD moment); the
    ``[*B, obs_dim]`` ``final`` outer state; on the closed loop ``xi0`` ``[*B, n]``, the error
    state of the plant's certificate at the first step (the quadrotor's
    ``[theta_0 - theta*_0, theta_dot_0, q_0]``).
    """
    plant = plant or get_plant("quadrotor")
    ref_i, ctrl_i = plant.reference_index, plant.control_index
    td = env.reset(TensorDict({"observation": initial_states}, env.batch_size))
    closed = "tracking_error" in env.observation_spec.keys()
    keys = ["cost", "reward"] + (["tracking_error", "plant_action"] if closed else [])
    record: dict[str, list] = {k: [] for k in keys + ["reference"]}
    xi0 = None
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for t in range(steps):
            td = env.step(policy(td))
            record["reference"].append(td.get("action")[..., ref_i])
            for k in keys:
                v = td.get(("next", k))
                record[k].append(v[..., ctrl_i] if k == "plant_action" else v[..., 0])
            if closed and t == 0:
                xi0 = plant.initial_error_state(td, env, *(gains or (None, None)))
            final = td.get(("next", "observation"))
            td = step_mdp(td)
    out = {k: torch.stack(v, -1).double() for k, v in record.items()}
    if closed:
        out["moment"] = out.pop("plant_action")
        out["xi0"] = xi0
    out["final"] = final.double()
    return out


def _episode_figures(ro: dict, plant: PlantSpec) -> dict:
    """Per-episode figures ``[*B]`` from :func:`_rollout`'s tensors."""
    return {
        "failed": (ro["cost"].sum(-1) >= 1).double(),
        "return": ro["reward"].sum(-1),
        "final_distance": plant.final_distance(ro["final"]),
    }


def evaluate_reduced(policy, initial_states: torch.Tensor, *, env: EnvConfig, seed: int = 2024,
                     device: str | torch.device = "cpu") -> dict:
    """The policy on the reduced model from ``initial_states`` ``[N, obs_dim]`` (true cost,
    margin 0), for the plant ``env.name``.

    Returns:
        ``{"reduced_failure_probability", "reduced_return", "reduced_final_distance"}``: means
        over the N episodes (probability, undiscounted return, m).
    """
    n = initial_states.shape[0]
    plant = get_plant(env.name)
    red = plant.make_reduced_env(env, n, cost_margin=0.0, seed=seed, device=device)
    fig = _episode_figures(_rollout(red, policy, initial_states.to(red.device), env.max_steps,
                                    plant), plant)
    return {f"reduced_{k if k != 'failed' else 'failure_probability'}": _num(v.mean())
            for k, v in fig.items()}


def _fit(e: torch.Tensor, d: torch.Tensor, chunk: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`~cascade_rl.safety.fit_alpha_beta` on ``[G, T]``, a few pairs at a time.

    The fit builds ``[G, 999, T]`` intermediates; in chunks they stay in cache (about 3x faster
    on the paper's grid) and each pair's result is the same as fitting it alone.
    """
    parts = [fit_alpha_beta(e[i:i + chunk], d[i:i + chunk]) for i in range(0, e.shape[0], chunk)]
    return torch.cat([a for a, _ in parts]), torch.cat([b for _, b in parts])


def _pair_dicts(wn: torch.Tensor, z: torch.Tensor, ro: dict, *, env: EnvConfig,
                inner_loop: InnerLoopConfig, delta: float, margin: float,
                plant: PlantSpec) -> list[dict]:
    """Figures and bound terms of ``G`` pairs from a closed-loop rollout ``[G, N, T]``.

    ``wn``, ``z``: the plant's two gains ``[G]`` (the quadrotor's ``omega_n``, ``zeta``).
    """
    fig = _episode_figures(ro, plant)
    bound = plant.reference_bound(env)
    ref = ro["reference"].clamp(-bound, bound)
    terms = rollout_terms(ro["tracking_error"], ref)
    cert = plant.certificate(wn, z, env=env, inner_loop=inner_loop, margin=margin)
    e0_p = p_norm(ro["xi0"], cert.P[:, None]).mean(-1)
    alpha_fit, beta_fit = _fit(terms.e, terms.d)
    L = plant.lipschitz(env)
    L_p = L * cert.c_e
    analytic = transfer_bound(delta, L_p, cert.alpha, cert.beta, e0_p, terms.D)
    fitted = transfer_bound(delta, L, alpha_fit, beta_fit, terms.e0, terms.D)
    saturated = (ro["moment"].abs() > plant.control_limit(inner_loop)).flatten(1).any(-1)
    err = ro["tracking_error"]
    names, sat_key = plant.gain_names, plant.saturation_key
    sat_reason = plant.saturated_reason  # the quadrotor's: SATURATED_REASON
    out = []
    for g in range(wn.shape[0]):
        p_fail = _num(fig["failed"][g].mean())
        p_safe = _num((1.0 - fig["failed"][g]).mean())
        code = int(analytic.reason[g])  # no contraction outranks saturation, which outranks
        a_vac = bool(analytic.vacuous[g]) or bool(saturated[g])  # the noise and sign reasons
        a_reason = sat_reason if saturated[g] and code != NO_CONTRACTION else REASONS[code]
        out.append({
            names[0]: float(wn[g]), names[1]: float(z[g]), "diverged": False,
            "failure_probability": p_fail, "safe_probability": p_safe,
            "tracking_error": _num(err[g].mean(-1).mean()),
            "max_tracking_error": _num(err[g].max()),
            "return": _num(fig["return"][g].mean()),
            "final_distance": _num(fig["final_distance"][g].mean()),
            sat_key: bool(saturated[g]),
            "e0": _num(terms.e0[g]), "e0_P": _num(e0_p[g]), "D": _num(terms.D[g]),
            "rho": _num(cert.rho[g]), "alpha": _num(cert.alpha[g]), "beta": _num(cert.beta[g]),
            "c_e": _num(cert.c_e[g]), "alpha_fit": _num(alpha_fit[g]),
            "beta_fit": _num(beta_fit[g]), "L": _num(L), "L_P": _num(L_p[g]),
            "delta_bound": float(delta),
            "bound": None if a_vac else _num(analytic.value[g]), "bound_vacuous": a_vac,
            "bound_reason": a_reason,
            "bound_fit": _num(fitted.value[g]), "bound_fit_vacuous": bool(fitted.vacuous[g]),
            "bound_fit_reason": REASONS[int(fitted.reason[g])],
        })
    return out


def _diverged_dict(wn: float, z: float, *, env: EnvConfig, inner_loop: InnerLoopConfig,
                   delta: float, margin: float, plant: PlantSpec | None = None) -> dict:
    """A pair whose closed loop went non-finite: failed, nothing measured, bounds vacuous."""
    plant = plant or get_plant(env.name)
    cert = plant.certificate(wn, z, env=env, inner_loop=inner_loop, margin=margin)
    L = plant.lipschitz(env)
    names = plant.gain_names
    row = dict.fromkeys(grid_keys(plant))
    row.update({
        names[0]: float(wn), names[1]: float(z), "diverged": True, "failure_probability": 1.0,
        "safe_probability": 0.0, plant.saturation_key: False, "rho": _num(cert.rho),
        "alpha": _num(cert.alpha), "beta": _num(cert.beta), "c_e": _num(cert.c_e),
        "L": _num(L), "L_P": _num(L * cert.c_e), "delta_bound": float(delta),
        "bound_vacuous": True, "bound_reason": DIVERGED_REASON,
        "bound_fit_vacuous": True, "bound_fit_reason": DIVERGED_REASON,
    })
    return row


def evaluate_gain_grid(
    policy,
    omega_n: torch.Tensor | Sequence[float],
    zeta: torch.Tensor | Sequence[float],
    initial_states: torch.Tensor,
    *,
    env: EnvConfig,
    inner_loop: InnerLoopConfig,
    delta: float = 0.025,
    lyapunov_margin: float = 0.2,
    seed: int = 2024,
    device: str | torch.device = "cpu",
) -> list[dict]:
    """Transfer figures and Theorem-1 terms of ``G`` gain pairs, run as one batch ``[G, N]``.

    The closed loop evaluates the *true* cost ``1{p_x > 9}`` (``env.cost_margin`` is ignored);
    ``env`` supplies the horizon ``max_steps``, the bounds ``dF_max``/``theta_max`` and
    ``noise_std``; ``inner_loop`` the filter and the moment limit (its own gains are ignored).

    Another plant (``env.name``, e.g. ``"motor_cart"``) runs the same way on its own envs:
    ``omega_n``/``zeta`` then carry its two gains (the cart's ``k_p``, ``k_i``), which are also
    the keys of its rows (:func:`pair_keys`), and ``initial_states`` is ``[N, obs_dim]``.

    Args:
        policy: deterministic ``TensorDictModule`` ``"observation" -> "action"`` ``[dF, theta*]``.
        omega_n (Tensor or sequence of float): ``[G]`` natural frequencies, rad/s (the plant's
            first gain).
        zeta (Tensor or sequence of float): ``[G]`` damping ratios (the plant's second gain).
        initial_states (Tensor): ``[N, 4]`` outer initial states shared by every pair.

    Keyword Args:
        env (EnvConfig): plant, task horizon, bounds and noise.
        inner_loop (InnerLoopConfig): ``time_constant``, ``reset_mode``, ``moment_max``.
        delta (float): reduced-order failure tolerance of the theorem. Defaults to 0.025.
        lyapunov_margin (float): ``margin`` of :func:`~cascade_rl.safety.analytic_alpha_beta`,
            in (0, 1]. Defaults to 0.2.
        seed (int): seed of the envs' generators (process noise). Defaults to 2024.
        device: where the envs and the policy run. Defaults to ``"cpu"``.

    Returns:
        ``G`` dicts (keys :data:`PAIR_KEYS`), in the order of the gains. A pair whose closed loop
        went non-finite has ``diverged = True`` and ``failure_probability = 1.0``.

    Examples:
        >>> from cascade_rl.models import make_actor
        >>> from cascade_rl.checkpoint import DeterministicPolicy
        >>> from cascade_rl.evaluation import evaluation_initial_states
        >>> pol = DeterministicPolicy(make_actor([-5.0, -0.1], [5.0, 0.1]))
        >>> rows = evaluate_gain_grid(pol, [2.0, 6.0], [0.5, 0.5], evaluation_initial_states(4),
        ...                           env=EnvConfig(max_steps=10), inner_loop=InnerLoopConfig())
        >>> [r["omega_n"] for r in rows], rows[0]["bound_reason"]
        ([2.0, 6.0], 'no transition noise (L = inf)')
    """
    plant = get_plant(env.name)
    names = plant.gain_names
    gains = [torch.as_tensor(x, dtype=torch.float64).reshape(-1) for x in (omega_n, zeta)]
    labels = list(zip(gains[0].tolist(), gains[1].tolist()))  # as given, for the output
    wn, z = (x.to(torch.get_default_dtype()) for x in gains)
    if wn.shape != z.shape:
        raise ValueError(f"{names[0]} {tuple(wn.shape)} and {names[1]} {tuple(z.shape)} must "
                         "match")
    d = plant.obs_dim
    if initial_states.ndim != 2 or initial_states.shape[-1] != d:
        raise ValueError(f"initial_states must be [N, {d}], got {tuple(initial_states.shape)}")
    reduced = evaluate_reduced(policy, initial_states, env=env, seed=seed, device=device)
    delta_bound = max(float(delta), reduced["reduced_failure_probability"])
    kw = {"env": env, "inner_loop": inner_loop, "delta": delta_bound, "margin": lyapunov_margin,
          "plant": plant}
    n = initial_states.shape[0]

    def run(idx: list[int]) -> list[dict]:
        g = len(idx)
        wg, zg = wn[idx], z[idx]
        cl = plant.make_closed_loop_env((g, n), wg[:, None].expand(g, n),
                                        zg[:, None].expand(g, n), env=env,
                                        inner_loop=inner_loop, seed=seed, device=device)
        try:
            ro = _rollout(cl, policy, initial_states.to(cl.device).expand(g, n, d),
                          env.max_steps, plant, (wg, zg))
        except ValueError as err:
            if "non-finite" not in str(err):
                raise
            if g > 1:  # find the offending pairs: halves, down to single pairs
                return run(idx[: g // 2]) + run(idx[g // 2:])
            return [_diverged_dict(float(wg[0]), float(zg[0]), **kw)]
        return _pair_dicts(wg, zg, ro, **kw)

    rows = run(list(range(wn.shape[0]))) if wn.numel() else []
    return [{**row, names[0]: w, names[1]: zz, **reduced} for row, (w, zz) in zip(rows, labels)]


def split_reduced(pairs: list[dict]) -> tuple[list[dict], dict]:
    """Per-pair dicts -> (grid rows with :data:`GRID_KEYS`, or the plant's :func:`grid_keys`,
    and the reduced figures once)."""
    reduced = {k: pairs[0].get(k) for k in REDUCED_KEYS} if pairs else {}
    keys = [k for k in pairs[0] if k not in REDUCED_KEYS] if pairs else list(GRID_KEYS)
    return [{k: p.get(k) for k in keys} for p in pairs], reduced


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_settings(policy_path: str | Path, *, env: EnvConfig, inner_loop: InnerLoopConfig,
                 num_initial_states: int, seed: int, delta: float, lyapunov_margin: float,
                 device: str, threads: int) -> dict:
    """The ``"settings"`` block of ``transfer.json``/``sweep.json`` (everything but the gains).

    The plant's own entries (the quadrotor's ``dt``, ``dF_max``, ``theta_max``, ``F_max``,
    ``cost_margin``, ``time_constant``, ``reset_mode``, ``moment_max``) come from its
    :meth:`~cascade_rl.envs.registry.PlantSpec.settings`; ``plant`` and ``gain_names`` close the
    block (the report labels its axes with them).
    """
    plant = get_plant(env.name)
    path = Path(policy_path).resolve()
    return {
        "policy": str(path), "policy_sha256": _sha256(path),
        "num_initial_states": int(num_initial_states), "seed": int(seed), "delta": float(delta),
        "noise_std": float(env.noise_std), "horizon": int(env.max_steps),
        **plant.settings(env, inner_loop), "lyapunov_margin": float(lyapunov_margin),
        "device": str(device), "threads": int(threads),
        "plant": plant.name, "gain_names": list(plant.gain_names),
    }
