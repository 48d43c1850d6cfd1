"""The rows of the gain grid: their keys (:data:`FIGURE_KEYS`, :data:`REDUCED_KEYS`,
:func:`grid_keys`, :func:`pair_keys`) and each pair's figures, Theorem-1 terms, coupling
columns and confidence columns, from a closed-loop rollout of
:func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid`.

Units: the plant's (its outer state's for distances, its inner state's for tracking errors,
``labels.tracking_unit``), ``L`` per unit of tracking error (``L_P`` per P-norm unit),
probabilities in [0, 1]. Non-finite numbers (``alpha`` where the loop does not contract, a
vacuous bound) are ``None`` (JSON ``null``), never NaN.

Bound terms (see ``docs/sweep.md``; the conventions in ``docs/new_plant.md``):

* ``e0``, ``D``: :func:`~cascade_rl.safety.rollout_terms` on the per-step tracking error
  ``|x_t - r_t|`` (the env's ``("next", "tracking_error")``) and the policy's inner reference
  ``r_t`` (the action's entry ``plant.physics.reference_index``, clipped to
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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch

from cascade_rl.evaluation.rollout import episode_figures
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

__all__ = ["FIGURE_KEYS", "REDUCED_KEYS", "DIVERGED_REASON", "grid_keys", "pair_keys", "num",
           "row_figures", "diverged_row", "pair_dicts", "with_confidence"]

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


def num(x) -> float | None:
    """A finite Python float, or ``None`` for NaN/inf."""
    x = float(x)
    return x if math.isfinite(x) else None


def row_figures(records: dict, plant: CascadePlant) -> dict:
    """Per-episode figures ``[*B]`` in float64 (``failed`` as 0.0 / 1.0)."""
    fig = episode_figures({k: v.double() for k, v in records.items()}, plant)
    fig["failed"] = fig["failed"].double()
    return fig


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
            "tv_sum": num(cb.tv_sum[i]), "decoupling": num(cb.decoupling[i]),
            "decoupling_upper": num(cb.decoupling_upper[i]),
            "reduced_failure_upper": num(cb.reduced_upper[i]),
            "bound_coupling": None if cb.vacuous[i] else num(cb.bound[i]),
            "bound_coupling_vacuous": bool(cb.vacuous[i]),
            "bound_coupling_reason": NON_POSITIVE_REASON if cb.vacuous[i] else "ok",
            "bound_tv": None if cb.vacuous_tv[i] else num(cb.bound_tv[i]),
            "bound_tv_vacuous": bool(cb.vacuous_tv[i]),
            "bound_tv_reason": NON_POSITIVE_REASON if cb.vacuous_tv[i] else "ok",
            "bound_tv_point": num(point) if point > 0 else None,
        })
    return out


def pair_dicts(gains: dict[str, torch.Tensor], records: dict, *, env: EnvConfig,
                inner_loop: InnerLoopConfig, delta: float, margin: float,
                plant: CascadePlant, monitor: CouplingMonitor | None = None,
                coupling: dict | None = None) -> list[dict]:
    """Figures and bound terms of ``G`` pairs from a closed-loop rollout ``[G, N, T]``.

    ``gains``: the plant's two gains, name -> ``[G]``.
    """
    ro = {k: v.double() for k, v in records.items()}
    fig = row_figures(records, plant)
    ref = ro["reference"].clamp(*plant.reference_bounds(env))  # each side on its own
    terms = rollout_terms(ro["tracking_error"], ref)
    cert = plant.certificate(gains, env=env, inner_loop=inner_loop, margin=margin)
    e0_p = p_norm(ro["xi0"], cert.P[:, None]).mean(-1)
    alpha_fit, beta_fit = _fit(terms.e, terms.d)
    L = plant.safety.lipschitz(env)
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
        p_fail = num(fig["failed"][g].mean())
        p_safe = num((1.0 - fig["failed"][g]).mean())
        code = int(analytic.reason[g])  # no contraction outranks saturation, which outranks
        a_vac = bool(analytic.vacuous[g]) or bool(saturated[g])  # the noise and sign reasons
        a_reason = sat_reason if saturated[g] and code != NO_CONTRACTION else REASONS[code]
        out.append({
            **{name: float(v[g]) for name, v in gains.items()}, "diverged": False,
            "failure_probability": p_fail, "safe_probability": p_safe,
            "tracking_error": num(err[g].mean(-1).mean()),
            "max_tracking_error": num(err[g].max()),
            "return": num(fig["return"][g].mean()),
            "final_distance": num(fig["final_distance"][g].mean()),
            "control_saturated": bool(saturated[g]),
            "e0": num(terms.e0[g]), "e0_P": num(e0_p[g]), "D": num(terms.D[g]),
            "rho": num(cert.rho[g]), "alpha": num(cert.alpha[g]), "beta": num(cert.beta[g]),
            "c_e": num(cert.c_e[g]), "alpha_fit": num(alpha_fit[g]),
            "beta_fit": num(beta_fit[g]), "L": num(L), "L_P": num(L_p[g]),
            "delta_bound": float(delta),
            "bound": None if a_vac else num(analytic.value[g]), "bound_vacuous": a_vac,
            "bound_reason": a_reason,
            "bound_fit": num(fitted.value[g]), "bound_fit_vacuous": bool(fitted.vacuous[g]),
            "bound_fit_reason": REASONS[int(fitted.reason[g])], **coupled[g],
        })
    return out


def diverged_row(gains: Mapping[str, float], *, env: EnvConfig, inner_loop: InnerLoopConfig,
                   delta: float, margin: float, plant: CascadePlant | None = None) -> dict:
    """A pair whose closed loop went non-finite: failed, nothing measured (saturation
    included: ``control_saturated`` is ``None``), bounds vacuous."""
    plant = plant or get_plant(env.plant)
    cert = plant.certificate({k: float(v) for k, v in gains.items()}, env=env,
                             inner_loop=inner_loop, margin=margin)
    L = plant.safety.lipschitz(env)
    row = dict.fromkeys(grid_keys(plant))
    row.update({
        **{name: float(v) for name, v in gains.items()}, "diverged": True,
        "failure_probability": 1.0,
        "safe_probability": 0.0, "control_saturated": None, "rho": num(cert.rho),
        "alpha": num(cert.alpha), "beta": num(cert.beta), "c_e": num(cert.c_e),
        "L": num(L), "L_P": num(L * cert.c_e), "delta_bound": float(delta),
        "bound_vacuous": True, "bound_reason": DIVERGED_REASON,
        "bound_fit_vacuous": True, "bound_fit_reason": DIVERGED_REASON,
        "bound_coupling_vacuous": True, "bound_coupling_reason": DIVERGED_REASON,
        "bound_tv_vacuous": True, "bound_tv_reason": DIVERGED_REASON,
    })
    return row


def with_confidence(rows: list[dict], n: int, confidence: float, target: float,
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
