"""Batched transfer evaluation of one policy over a grid of inner-loop gains (docs/spec.md §5-§6).

:func:`evaluate_gain_grid` is the one code path behind ``cascade_rl.transfer`` (one gain pair)
and ``cascade_rl.sweep`` (a whole grid): it runs the deterministic policy on the plant's
closed-loop full-order env for ``G`` gain pairs × ``N`` initial conditions as one batch of envs
of shape ``[G, N]`` (per-env gains), once on the reduced model from the same ``N`` initial
conditions, both through :func:`~cascade_rl.evaluation.rollout.rollout_records`, and returns one
flat, JSON-ready dict per pair: the measured figures and the Theorem-1 terms and bounds (keys:
:func:`pair_keys`: the plant's gain names, then :data:`FIGURE_KEYS` and :data:`REDUCED_KEYS`).

Units: the plant's (its outer state's for distances, its inner state's for tracking errors,
``labels.tracking_unit``), ``L`` per unit of tracking error (``L_P`` per P-norm unit),
probabilities in [0, 1]. Non-finite numbers (``alpha`` where the loop does not contract, a
vacuous bound) are ``None`` (JSON ``null``), never NaN.

Bound terms (see ``docs/sweep.md``; the conventions in ``docs/new_plant.md``):

* ``e0``, ``D``: :func:`~cascade_rl.safety.rollout_terms` on the per-step tracking error
  ``|x_t - r_t|`` (the env's ``("next", "tracking_error")``) and the policy's inner reference
  ``r_t`` (the action's entry ``plant.reference_index``, clipped to
  ``plant.reference_bounds(env)``, low and high each on its own).
* analytic ``alpha``, ``beta``, ``c_e``: the plant's
  :meth:`~cascade_rl.plants.CascadePlant.certificate` (P-norm of its error state ``xi``,
  Lyapunov ``margin``); the bound is ``1 - delta - L_P / (1 - alpha) (e0_P + beta D)`` with
  ``L_P = L c_e`` and ``e0_P = mean_n ||xi_0||_P``. Refused (``bound_reason`` the plant's
  ``labels.saturated_reason``) where the control input leaves
  ``plant.control_bounds(inner_loop)`` (below ``low`` or above ``high``) on any step.
* fitted ``alpha_fit``, ``beta_fit``: :func:`~cascade_rl.safety.fit_alpha_beta` on the per-step
  episode means; bound ``1 - delta - L / (1 - alpha_fit) (e0 + beta_fit D)``.
* ``L``: the plant's :meth:`~cascade_rl.plants.CascadePlant.lipschitz`.
* ``delta``: the larger of the configured tolerance and the reduced model's measured failure
  probability (the theorem needs a ``delta`` the reduced-order policy meets).
* coupling routes (``env.noise_std > 0``, plants with a
  :meth:`~cascade_rl.plants.CascadePlant.transition_gap`): a
  :class:`~cascade_rl.safety.coupling.CouplingMonitor` on the closed-loop rollout sums the exact
  per-step TV (``tv_sum``) and the coupling's log likelihood ratio (``decoupling``);
  :func:`~cascade_rl.safety.coupling.coupling_bound` gives ``bound_coupling = 1 -
  reduced_failure_upper - decoupling_upper`` (and route A's ``bound_tv``), valid at
  ``confidence`` per pair (``docs/certify.md``, "The coupling bound").

Every plant (``env.plant``) runs the same code path with its own envs, gains (the row keys,
e.g. ``k_p``/``k_i`` for the motor cart; see :func:`grid_keys`), inner reference, certificate and
Lipschitz constant (:class:`~cascade_rl.plants.CascadePlant`).

Divergence: the env raises ``ValueError`` on a non-finite state. A batch that raises is split in
halves and re-run until the offending pairs are alone; such a pair is reported with
``diverged = True``, ``failure_probability = 1.0`` (counted as failed: the state left the
numbers) and ``None`` for everything measured. With a finite control limit (the quadrotor's
default moment limit, 10 N·m) an unstable loop saturates instead and stays finite, so unstable
gains show as failures, large ``max_tracking_error``, ``control_saturated`` and
``alpha = None`` rather than as ``diverged``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import torch

from cascade_rl.config.memory import MAX_BYTES, check_grid_memory
from cascade_rl.evaluation.rollout import episode_figures, rollout_records
from cascade_rl.plants import CascadePlant, EnvConfig, InnerLoopConfig, get_plant
from cascade_rl.safety import (
    NO_CONTRACTION,
    REASONS,
    fit_alpha_beta,
    p_norm,
    rollout_terms,
    transfer_bound,
)
from cascade_rl.safety.confidence import clopper_pearson_lower, clopper_pearson_upper
from cascade_rl.safety.coupling import (
    NO_MODEL_REASON,
    NO_NOISE_REASON,
    NON_POSITIVE_REASON,
    CouplingMonitor,
    coupling_bound,
)

__all__ = [
    "FIGURE_KEYS", "REDUCED_KEYS", "DIVERGED_REASON",
    "evaluate_gain_grid", "evaluate_reduced",
    "split_reduced", "run_settings", "grid_keys", "pair_keys", "check_grid_memory", "MAX_BYTES",
]

#: Reason of a vacuous bound at a pair whose closed loop went non-finite.
DIVERGED_REASON = "closed loop diverged (non-finite state)"

#: Reduced-model figures, the same for every pair (``sweep.json`` keeps them once).
REDUCED_KEYS = ("reduced_failure_probability", "reduced_return", "reduced_final_distance")
#: The figures of one row of ``sweep.json``'s ``"grid"`` and of the report's table, in order,
#: after the plant's gain names (a row's keys: :func:`grid_keys`).
FIGURE_KEYS = (
    "diverged", "failure_probability", "safe_probability", "failure_count",
    "failure_upper", "certified", "refuted", "certificate_episodes", "tracking_error",
    "max_tracking_error", "return", "final_distance", "control_saturated", "e0", "e0_P", "D",
    "rho", "alpha", "beta", "c_e", "alpha_fit", "beta_fit", "L", "L_P", "delta_bound",
    "bound", "bound_vacuous", "bound_reason", "bound_fit", "bound_fit_vacuous",
    "bound_fit_reason", "tv_sum", "decoupling", "decoupling_upper", "reduced_failure_upper",
    "bound_coupling", "bound_coupling_vacuous", "bound_coupling_reason", "bound_tv",
    "bound_tv_vacuous", "bound_tv_reason", "bound_tv_point",
)


def grid_keys(plant: CascadePlant) -> tuple[str, ...]:
    """The keys of a grid row for ``plant``: its gain names, then :data:`FIGURE_KEYS`.

    Examples:
        >>> grid_keys(get_plant("motor_cart"))[:3]
        ('k_p', 'k_i', 'diverged')
        >>> len(grid_keys(get_plant("quadrotor")))
        44
    """
    return tuple(plant.gain_names) + FIGURE_KEYS


def pair_keys(plant: CascadePlant) -> tuple[str, ...]:
    """Every key of a per-pair dict of :func:`evaluate_gain_grid` for ``plant``."""
    return grid_keys(plant) + REDUCED_KEYS


def _num(x) -> float | None:
    """A finite Python float, or ``None`` for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def _figures(records: dict, plant: CascadePlant) -> dict:
    """Per-episode figures ``[*B]`` in float64 (``failed`` as 0.0 / 1.0)."""
    fig = episode_figures({k: v.double() for k, v in records.items()}, plant)
    fig["failed"] = fig["failed"].double()
    return fig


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
    fig = _figures(records, plant)
    return {"reduced_failure_probability": _num(fig["failed"].mean()),
            "reduced_return": _num(fig["return"].mean()),
            "reduced_final_distance": _num(fig["final_distance"].mean())}


def _fit(e: torch.Tensor, d: torch.Tensor, chunk: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`~cascade_rl.safety.fit_alpha_beta` on ``[G, T]``, a few pairs at a time.

    The fit builds ``[G, 999, T]`` intermediates; in chunks they stay in cache (about 3x faster
    on the paper's grid) and each pair's result is the same as fitting it alone.
    """
    parts = [fit_alpha_beta(e[i:i + chunk], d[i:i + chunk]) for i in range(0, e.shape[0], chunk)]
    return torch.cat([a for a, _ in parts]), torch.cat([b for _, b in parts])


def _coupling_columns(monitor: CouplingMonitor | None, g: int, *, env: EnvConfig,
                      coupling: dict, delta: float) -> list[dict]:
    """The coupling routes' keys of ``g`` pairs (``docs/certify.md``, "The coupling bound")
    from the monitor of their ``[g, N]`` rollout; ``coupling``: ``reduced_failures``,
    ``n_reduced``, ``confidence``; ``delta``: the analytic and fitted routes' ``delta``
    (for ``bound_tv_point``, on their footing: point estimates, no sampling error)."""
    keys = ("tv_sum", "decoupling", "decoupling_upper", "reduced_failure_upper",
            "bound_coupling", "bound_tv", "bound_tv_point")
    if monitor is None or not monitor.available or monitor.tv_sum is None:
        reason = NO_NOISE_REASON if not float(env.noise_std) > 0 else NO_MODEL_REASON
        return [{**dict.fromkeys(keys), "bound_coupling_vacuous": True,
                 "bound_coupling_reason": reason, "bound_tv_vacuous": True,
                 "bound_tv_reason": reason} for _ in range(g)]
    cb = coupling_bound(coupling["reduced_failures"], coupling["n_reduced"],
                        monitor.decoupling, monitor.tv_sum, monitor.steps,
                        coupling["confidence"])
    out = []
    for i in range(g):
        point = 1.0 - float(delta) - float(cb.tv_sum[i])
        out.append({
            "tv_sum": _num(cb.tv_sum[i]), "decoupling": _num(cb.decoupling[i]),
            "decoupling_upper": _num(cb.decoupling_upper[i]),
            "reduced_failure_upper": _num(cb.reduced_upper[i]),
            "bound_coupling": None if cb.vacuous[i] else _num(cb.bound[i]),
            "bound_coupling_vacuous": bool(cb.vacuous[i]),
            "bound_coupling_reason": NON_POSITIVE_REASON if cb.vacuous[i] else "ok",
            "bound_tv": None if cb.vacuous_tv[i] else _num(cb.bound_tv[i]),
            "bound_tv_vacuous": bool(cb.vacuous_tv[i]),
            "bound_tv_reason": NON_POSITIVE_REASON if cb.vacuous_tv[i] else "ok",
            "bound_tv_point": _num(point) if point > 0 else None,
        })
    return out


def _pair_dicts(gains: dict[str, torch.Tensor], records: dict, *, env: EnvConfig,
                inner_loop: InnerLoopConfig, delta: float, margin: float,
                plant: CascadePlant, monitor: CouplingMonitor | None = None,
                coupling: dict | None = None) -> list[dict]:
    """Figures and bound terms of ``G`` pairs from a closed-loop rollout ``[G, N, T]``.

    ``gains``: the plant's two gains, name -> ``[G]``.
    """
    ro = {k: v.double() for k, v in records.items()}
    fig = _figures(records, plant)
    ref = ro["reference"].clamp(*plant.reference_bounds(env))  # each side on its own
    terms = rollout_terms(ro["tracking_error"], ref)
    cert = plant.certificate(gains, env=env, inner_loop=inner_loop, margin=margin)
    e0_p = p_norm(ro["xi0"], cert.P[:, None]).mean(-1)
    alpha_fit, beta_fit = _fit(terms.e, terms.d)
    L = plant.lipschitz(env)
    L_p = L * cert.c_e
    analytic = transfer_bound(delta, L_p, cert.alpha, cert.beta, e0_p, terms.D)
    fitted = transfer_bound(delta, L, alpha_fit, beta_fit, terms.e0, terms.D)
    u_low, u_high = plant.control_bounds(inner_loop)  # a one-way actuator: u_low = 0
    saturated = ((ro["control"] < u_low) | (ro["control"] > u_high)).flatten(1).any(-1)
    err = ro["tracking_error"]
    sat_reason = plant.labels.saturated_reason
    coupled = _coupling_columns(monitor, ro["cost"].shape[0], env=env, coupling=coupling or {},
                                delta=delta)
    out = []
    for g in range(ro["cost"].shape[0]):
        p_fail = _num(fig["failed"][g].mean())
        p_safe = _num((1.0 - fig["failed"][g]).mean())
        code = int(analytic.reason[g])  # no contraction outranks saturation, which outranks
        a_vac = bool(analytic.vacuous[g]) or bool(saturated[g])  # the noise and sign reasons
        a_reason = sat_reason if saturated[g] and code != NO_CONTRACTION else REASONS[code]
        out.append({
            **{name: float(v[g]) for name, v in gains.items()}, "diverged": False,
            "failure_probability": p_fail, "safe_probability": p_safe,
            "tracking_error": _num(err[g].mean(-1).mean()),
            "max_tracking_error": _num(err[g].max()),
            "return": _num(fig["return"][g].mean()),
            "final_distance": _num(fig["final_distance"][g].mean()),
            "control_saturated": bool(saturated[g]),
            "e0": _num(terms.e0[g]), "e0_P": _num(e0_p[g]), "D": _num(terms.D[g]),
            "rho": _num(cert.rho[g]), "alpha": _num(cert.alpha[g]), "beta": _num(cert.beta[g]),
            "c_e": _num(cert.c_e[g]), "alpha_fit": _num(alpha_fit[g]),
            "beta_fit": _num(beta_fit[g]), "L": _num(L), "L_P": _num(L_p[g]),
            "delta_bound": float(delta),
            "bound": None if a_vac else _num(analytic.value[g]), "bound_vacuous": a_vac,
            "bound_reason": a_reason,
            "bound_fit": _num(fitted.value[g]), "bound_fit_vacuous": bool(fitted.vacuous[g]),
            "bound_fit_reason": REASONS[int(fitted.reason[g])], **coupled[g],
        })
    return out


def _diverged_dict(gains: Mapping[str, float], *, env: EnvConfig, inner_loop: InnerLoopConfig,
                   delta: float, margin: float, plant: CascadePlant | None = None) -> dict:
    """A pair whose closed loop went non-finite: failed, nothing measured, bounds vacuous."""
    plant = plant or get_plant(env.plant)
    cert = plant.certificate({k: float(v) for k, v in gains.items()}, env=env,
                             inner_loop=inner_loop, margin=margin)
    L = plant.lipschitz(env)
    row = dict.fromkeys(grid_keys(plant))
    row.update({
        **{name: float(v) for name, v in gains.items()}, "diverged": True,
        "failure_probability": 1.0,
        "safe_probability": 0.0, "control_saturated": False, "rho": _num(cert.rho),
        "alpha": _num(cert.alpha), "beta": _num(cert.beta), "c_e": _num(cert.c_e),
        "L": _num(L), "L_P": _num(L * cert.c_e), "delta_bound": float(delta),
        "bound_vacuous": True, "bound_reason": DIVERGED_REASON,
        "bound_fit_vacuous": True, "bound_fit_reason": DIVERGED_REASON,
        "bound_coupling_vacuous": True, "bound_coupling_reason": DIVERGED_REASON,
        "bound_tv_vacuous": True, "bound_tv_reason": DIVERGED_REASON,
    })
    return row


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
    d = plant.obs_dim
    if initial_states.ndim != 2 or initial_states.shape[-1] != d:
        raise ValueError(f"initial_states must be [N, {d}], got {tuple(initial_states.shape)}")
    n = initial_states.shape[0]
    check_grid_memory(n, env.max_steps, max_bytes)
    reduced = evaluate_reduced(policy, initial_states, env=env, seed=seed, device=device,
                               compile=compile)
    delta_bound = max(float(delta), reduced["reduced_failure_probability"])
    kw = {"env": env, "inner_loop": inner_loop, "delta": delta_bound, "margin": lyapunov_margin,
          "plant": plant}
    coupling = {"reduced_failures": round(reduced["reduced_failure_probability"] * n),
                "n_reduced": n, "confidence": confidence}
    noisy = float(env.noise_std) > 0

    def run(idx: list[int], seed: int) -> list[dict]:
        g = len(idx)
        sub = {k: v[idx] for k, v in values.items()}
        cl = plant.make_closed_loop_env(env, inner_loop, (g, n),
                                        {k: v[:, None].expand(g, n) for k, v in sub.items()},
                                        seed=seed, device=device)
        monitor = CouplingMonitor(lambda td: plant.transition_gap(td, env),
                                  float(env.noise_std)) if noisy else None
        try:
            records = rollout_records(cl, policy, initial_states.to(cl.device).expand(g, n, d),
                                      plant=plant, steps=env.max_steps, gains=sub,
                                      compile=compile, step_hook=monitor)
        except ValueError as err:
            if "non-finite" not in str(err):
                raise
            if g > 1:  # find the offending pairs: halves, down to single pairs
                return run(idx[: g // 2], seed) + run(idx[g // 2:], seed)
            return [_diverged_dict({k: float(v[0]) for k, v in sub.items()}, **kw)]
        return _pair_dicts(sub, records, **kw, monitor=monitor, coupling=coupling)

    per_chunk = max(1, int(max_envs) // n)
    rows = []
    for c, start in enumerate(range(0, len(labels), per_chunk)):
        rows += run(list(range(start, min(start + per_chunk, len(labels)))), seed + c)
    rows = _with_confidence(rows, n, confidence if certify_confidence is None
                            else certify_confidence, target_failure, names)
    return [{**row, **label, **reduced} for row, label in zip(rows, labels)]


def _with_confidence(rows: list[dict], n: int, confidence: float, target: float,
                     gain_names: Sequence[str]) -> list[dict]:
    """Adds ``failure_count``, ``failure_upper`` (Clopper–Pearson, ``confidence``),
    ``certified`` (``failure_upper <= target``), ``refuted`` (the lower bound at
    ``confidence`` ``> target``) and ``certificate_episodes`` (``n``) to each row, keys in
    :func:`grid_keys`' order (``gain_names``, then :data:`FIGURE_KEYS`)."""
    if not rows:
        return rows
    counts = [round(r["failure_probability"] * n) for r in rows]
    k_t, n_t = torch.tensor(counts), torch.full((len(rows),), n)
    upper = clopper_pearson_upper(k_t, n_t, confidence).tolist()
    lower = clopper_pearson_lower(k_t, n_t, confidence).tolist()
    out = []
    for row, k, u, lo in zip(rows, counts, upper, lower):
        row = {**row, "failure_count": int(k), "failure_upper": float(u),
               "certified": bool(u <= target), "refuted": bool(lo > target),
               "certificate_episodes": int(n)}
        out.append({key: row[key] for key in (*gain_names, *FIGURE_KEYS)})
    return out


def split_reduced(pairs: list[dict]) -> tuple[list[dict], dict]:
    """Per-pair dicts -> (grid rows with the plant's :func:`grid_keys`, and the reduced
    figures once)."""
    reduced = {k: pairs[0].get(k) for k in REDUCED_KEYS} if pairs else {}
    keys = [k for k in pairs[0] if k not in REDUCED_KEYS] if pairs else list(FIGURE_KEYS)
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
    :meth:`~cascade_rl.plants.CascadePlant.settings`; ``plant`` (``env.plant``, which the
    report resolves for its labels) and ``gain_names`` close the block.
    """
    plant = get_plant(env.plant)
    path = Path(policy_path).resolve()
    return {
        "policy": str(path), "policy_sha256": _sha256(path),
        "num_initial_states": int(num_initial_states), "seed": int(seed), "delta": float(delta),
        "noise_std": float(env.noise_std), "horizon": int(env.max_steps),
        **plant.settings(env, inner_loop), "lyapunov_margin": float(lyapunov_margin),
        "device": str(device), "threads": int(threads),
        "plant": env.plant, "gain_names": list(plant.gain_names),
        "labels": {"gains": [axis.label for axis in plant.gains],
                   "tracking_title": plant.labels.tracking_title,
                   "tracking_unit": plant.labels.tracking_unit},
    }
