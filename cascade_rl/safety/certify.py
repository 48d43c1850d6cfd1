"""From a target deployed safety to the training constraint (``python -m cascade_rl.certify``).

Theorem 1 (``P_K(safe up to T) >= 1 - delta - L/(1-alpha) (e0 + beta D)``) read backwards: a
policy trained on the reduced model to a failure tolerance ``delta_R`` is certified to fail on
the full-order closed loop with probability at most ``target_delta`` whenever

    delta_R = target_delta - L/(1-alpha) (e0 + beta D) > 0           (the paper's Section IV)

and its reduced-model failure is at most ``delta_R``. For one gain pair (the ``inner_loop``'s)
or a grid (``gains``), :func:`cascade_rl.evaluation.jobs.certify` measures the terms from
rollouts of the policy (:func:`cascade_rl.evaluation.gain_grid.evaluate_gain_grid`, the sweep's
code path, with ``env.noise_std``) and :func:`certify_rows` splits the *transfer term*
``L/(1-alpha) (e0 + beta D)`` into its initial-error part ``L/(1-alpha) e0`` and its reference-
variation part ``L/(1-alpha) beta D``, and reports ``delta_R`` for both routes of the bound
(``analytic``: the Lyapunov certificate in the P-norm; ``fitted``: the empirical fit, valid on
the data only). Where no positive ``delta_R`` exists it says why (no noise: ``L`` infinite; no
contraction; saturation; or the transfer term alone exceeds the target) and which term
dominates (``certify.csv``, columns :data:`TABLE_COLUMNS`, is
:func:`cascade_rl.evaluation.certify_csv.format_certify_csv`).
"""

from __future__ import annotations

import math
from dataclasses import replace

from cascade_rl.safety.theorem import NO_CONTRACTION, NO_NOISE, REASONS, certified_delta_r

__all__ = ["ROUTES", "TABLE_COLUMNS", "route_terms", "certify_pair", "certify_rows",
           "pair_message", "summary_message", "l_unit"]

#: The two routes of the bound: ``(L, alpha, beta, e0)`` keys of a grid row (``D`` is shared).
ROUTES = {"analytic": ("L_P", "alpha", "beta", "e0_P"),
          "fitted": ("L", "alpha_fit", "beta_fit", "e0")}

#: Per-route keys of :func:`certify_pair` (prefixed ``analytic_``/``fitted_``).
ROUTE_KEYS = ("transfer_term", "e0_term", "D_term", "delta_R", "feasible", "certified",
              "reason", "dominant", "noise_std_for_target")

#: Columns of ``certify.csv`` after the gain names.
TABLE_COLUMNS = (
    "failure_probability", "reduced_failure_probability", "e0", "e0_P", "D", "alpha", "beta",
    "alpha_fit", "beta_fit", "L", "L_P", "bound", "bound_fit",
) + tuple(f"{r}_{k}" for r in ROUTES for k in ROUTE_KEYS)


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def route_terms(row: dict, route: str) -> dict:
    """``{"L", "alpha", "beta", "e0", "D"}`` of one route from a grid row (``None`` = not defined).

    Examples:
        >>> row = {"L": 0.5, "alpha_fit": 0.8, "beta_fit": 1.0, "e0": 0.01, "D": 0.1}
        >>> route_terms(row, "fitted")
        {'L': 0.5, 'alpha': 0.8, 'beta': 1.0, 'e0': 0.01, 'D': 0.1}
    """
    names = ROUTES[route]
    return {"L": row.get(names[0]), "alpha": row.get(names[1]), "beta": row.get(names[2]),
            "e0": row.get(names[3]), "D": row.get("D")}


def certify_pair(row: dict, target_delta: float, route: str = "analytic", *,
                 l_unit: float | None = None) -> dict:
    """The certified reduced-order tolerance at one gain pair, for one route of the bound.

    Args:
        row (dict): a per-pair dict of
            :func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid` (the keys of
            :data:`ROUTES`, ``D``, ``diverged``, ``bound_reason``, ``c_e`` for the analytic
            route, and optionally ``reduced_failure_probability``).
        target_delta (float): the desired full-order failure probability.
        route (str): ``"analytic"`` or ``"fitted"``.

    Keyword Args:
        l_unit (float, optional): the Lipschitz constant (per unit of tracking error) at
            ``noise_std = 1``
            (``L = l_unit / noise_std``); with it, ``noise_std_for_target`` is the noise at
            which these ``e0``, ``D``, ``alpha``, ``beta`` would give ``delta_R > 0``
            (indicative only: ``e0`` and ``D`` change with the noise).

    Returns:
        ``{"transfer_term", "e0_term", "D_term", "delta_R", "feasible", "certified", "reason",
        "dominant", "noise_std_for_target"}``: the transfer term ``L/(1-alpha)(e0 + beta D)``
        and its two parts, ``delta_R = target_delta - transfer_term`` (``None`` unless
        positive), ``certified``: feasible and the measured reduced failure is ``<= delta_R``,
        ``reason`` (``"ok"`` or why not), ``dominant`` (``"e0"``, ``"D"``, or the missing
        hypothesis ``"L"``/``"alpha"``/``"saturation"``/``"divergence"``).

    Examples:
        >>> row = {"L": 0.5, "alpha_fit": 0.8, "beta_fit": 1.0, "e0": 0.01, "D": 0.1,
        ...        "diverged": False, "bound_reason": "ok", "reduced_failure_probability": 0.0}
        >>> c = certify_pair(row, 0.3, "fitted")
        >>> round(c["transfer_term"], 6), round(c["delta_R"], 6), c["dominant"], c["certified"]
        (0.275, 0.025, 'D', True)
        >>> c = certify_pair(row, 0.2, "fitted")
        >>> c["delta_R"], c["feasible"], c["reason"]
        (None, False, 'bound is non-positive')
        >>> c = certify_pair({**row, "L": None}, 0.3, "fitted", l_unit=1.0)
        >>> c["reason"], c["dominant"], round(c["noise_std_for_target"], 4)
        ('no transition noise (L = inf)', 'L', 1.8333)
    """
    t = route_terms(row, route)
    out = dict.fromkeys(ROUTE_KEYS)
    out.update(feasible=False, certified=False)
    if row.get("diverged"):
        out.update(reason=row.get("bound_reason") or "closed loop diverged", dominant="divergence")
        return out
    reason = str(row.get("bound_reason", "ok"))
    if route == "analytic" and "saturated" in reason:  # the linear certificate does not apply
        out.update(reason=reason, dominant="saturation")
        return out
    if not (_finite(t["alpha"]) and t["alpha"] < 1 and _finite(t["beta"]) and _finite(t["e0"])
            and _finite(t["D"])):
        out.update(reason=REASONS[NO_CONTRACTION], dominant="alpha")
        return out
    gain = 1.0 / (1.0 - t["alpha"])
    per_l = gain * (t["e0"] + t["beta"] * t["D"])  # the transfer term per unit of L
    if l_unit is not None:
        unit = l_unit * (row.get("c_e") or math.nan) if route == "analytic" else l_unit
        out["noise_std_for_target"] = _num(unit * per_l / target_delta)
    if not _finite(t["L"]):
        out.update(reason=REASONS[NO_NOISE], dominant="L")
        return out
    e_term, d_term = t["L"] * gain * t["e0"], t["L"] * gain * t["beta"] * t["D"]
    cd = certified_delta_r(target_delta, t["L"], t["alpha"], t["beta"], t["e0"], t["D"])
    feasible = bool(cd.feasible)
    out.update(transfer_term=_num(e_term + d_term), e0_term=_num(e_term), D_term=_num(d_term),
               dominant="D" if d_term >= e_term else "e0", reason=REASONS[int(cd.reason)],
               feasible=feasible, delta_R=_num(cd.delta_r) if feasible else None)
    p_r = row.get("reduced_failure_probability")
    out["certified"] = bool(feasible and p_r is not None and p_r <= out["delta_R"])
    return out


def certify_rows(rows: list[dict], target_delta: float, *, l_unit: float | None = None,
                 gain_names: tuple[str, ...]) -> dict:
    """:func:`certify_pair` for every row and both routes, and the grid-wide ``delta_R``.

    Returns:
        ``{"pairs": [row + "<route>_<key>" ...], "summary": {route: {"delta_R", "feasible",
        "certified", "feasible_pairs", "num_pairs", "worst": {gains, transfer_term, dominant,
        reason}}}}``. A grid-wide ``delta_R`` (the smallest over the pairs) exists only where
        every pair is feasible: one tolerance must certify the target at each gain.
    """
    pairs, summary = [], {}
    for row in rows:
        out = dict(row)
        for route in ROUTES:
            c = certify_pair(row, target_delta, route, l_unit=l_unit)
            out.update({f"{route}_{k}": v for k, v in c.items()})
        pairs.append(out)
    for route in ROUTES:
        feas = [p for p in pairs if p[f"{route}_feasible"]]
        all_ok = bool(pairs) and len(feas) == len(pairs)
        worst = max(pairs, key=lambda p: (not p[f"{route}_feasible"],
                                          p[f"{route}_transfer_term"] or math.inf), default=None)
        summary[route] = {
            "delta_R": min(p[f"{route}_delta_R"] for p in pairs) if all_ok else None,
            "feasible": all_ok,
            "certified": all_ok and all(p[f"{route}_certified"] for p in pairs),
            "feasible_pairs": len(feas), "num_pairs": len(pairs),
            "worst": None if worst is None else {
                **{k: worst.get(k) for k in gain_names},
                "transfer_term": worst[f"{route}_transfer_term"],
                "dominant": worst[f"{route}_dominant"], "reason": worst[f"{route}_reason"]},
        }
    return {"pairs": pairs, "summary": summary}


_DOMINANT_TEXT = {
    "D": "the reference-variation term L beta D/(1-alpha)",
    "e0": "the initial-error term L e0/(1-alpha)",
}
_HINTS = {
    "D": "reduce D (constraint=reference_variation), raise the inner-loop gains or the noise",
    "e0": "reduce the initial tracking error e0 = E|x_0 - r_0| (inner state x, its reference r), "
          "or raise the noise",
}


def pair_message(pair: dict, target_delta: float, route: str,
                 gain_names: tuple[str, ...]) -> str:
    """One line: ``delta_R`` at the pair, or why none exists and which term dominates.

    Examples:
        >>> row = {"omega_n": 6.0, "zeta": 0.7, "analytic_delta_R": None,
        ...        "analytic_reason": "bound is non-positive", "analytic_dominant": "D",
        ...        "analytic_transfer_term": 2.1, "analytic_e0_term": 0.4,
        ...        "analytic_D_term": 1.7, "analytic_noise_std_for_target": 210.0}
        >>> names = ("omega_n", "zeta")
        >>> print(pair_message(row, 0.05, "analytic", names))  # doctest: +NORMALIZE_WHITESPACE
        omega_n=6 zeta=0.7 (analytic): no positive delta_R: the transfer term L/(1-alpha)(e0 +
        beta D) = 2.1 >= target_delta 0.05; dominated by the reference-variation term L beta
        D/(1-alpha) = 1.7 (81 %; initial-error term 0.4); with these e0, D the target would
        need noise_std >= 210 (reduce D (constraint=reference_variation), raise the inner-loop
        gains or the noise)
    """
    g = lambda k: pair.get(f"{route}_{k}")  # noqa: E731
    head = " ".join(f"{k}={pair[k]:g}" for k in gain_names) + f" ({route}): "
    d_r = g("delta_R")
    if d_r is not None:
        p_r = pair.get("reduced_failure_probability")
        p_text = "n/a" if p_r is None else f"{p_r:.3g}"
        if g("certified"):
            status = f"certified: the policy's reduced failure {p_text} <= delta_R"
        else:
            status = (f"not yet certified: the policy's reduced failure {p_text} > delta_R; "
                      f"retrain with lagrangian.delta={d_r:.3g}")
        return (head + f"delta_R = {d_r:.4g} (transfer term {g('transfer_term'):.3g}, dominated "
                f"by {g('dominant')}); {status}")
    dom = g("dominant")
    if dom in ("D", "e0"):
        other = "initial-error" if dom == "D" else "reference-variation"
        part, rest = (g("D_term"), g("e0_term")) if dom == "D" else (g("e0_term"), g("D_term"))
        share = 100.0 * part / g("transfer_term") if g("transfer_term") else float("nan")
        need = g("noise_std_for_target")
        need_text = f"; with these e0, D the target would need noise_std >= {need:.3g}" if (
            need is not None) else ""
        return (head + f"no positive delta_R: the transfer term L/(1-alpha)(e0 + beta D) = "
                f"{g('transfer_term'):.3g} >= target_delta {target_delta:g}; dominated by "
                f"{_DOMINANT_TEXT[dom]} = {part:.3g} ({share:.0f} %; {other} term {rest:.3g})"
                f"{need_text} ({_HINTS[dom]})")
    if dom == "L":
        need = g("noise_std_for_target")
        need_text = (f"; with these e0, D the target would need noise_std >= {need:.3g}"
                     if need is not None else "")
        return (head + "no positive delta_R: no transition noise, L is infinite and no "
                f"certificate can hold (set env.noise_std > 0){need_text}")
    return head + f"no positive delta_R: {g('reason')}"


def summary_message(summary: dict, target_delta: float,
                    gain_names: tuple[str, ...]) -> str:
    """The grid-wide verdict of :func:`certify_rows`' ``summary``, one line per route."""
    lines = []
    for route, s in summary.items():
        if s["feasible"]:
            verdict = "certified" if s["certified"] else "not yet certified"
            lines.append(f"{route}: delta_R = {s['delta_R']:.4g} certifies full-order failure "
                         f"<= {target_delta:g} at all {s['num_pairs']} pairs ({verdict})")
        else:
            w = s["worst"] or {}
            where = " ".join(f"{k}={w[k]:g}" for k in gain_names if w.get(k) is not None)
            term = ("" if w.get("transfer_term") is None
                    else f", transfer term {w['transfer_term']:.3g}")
            bad = s["num_pairs"] - s["feasible_pairs"]
            lines.append(f"{route}: IMPOSSIBLE: no positive delta_R at {bad}"
                         f" of {s['num_pairs']} pairs (worst {where}{term}: {w.get('reason')}, "
                         f"dominated by {w.get('dominant')})")
    return "\n".join(lines)


def l_unit(plant, env) -> float | None:
    """The plant's ``L`` at ``noise_std = 1`` (``L ∝ 1/noise_std``), or ``None`` without one."""
    try:
        return float(plant.safety.lipschitz(replace(env, noise_std=1.0)))
    except Exception:  # a plant without a noise model
        return None

