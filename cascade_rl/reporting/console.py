"""Console text of the commands: a grid as a text matrix, the certified region, the bound
summary, one gain pair, a certify table."""

from __future__ import annotations

import math

from cascade_rl.config.limits import MIN_PAIR_ERROR, zero_failure_episodes
from cascade_rl.reporting.table import Table, gains_of, row_key, sorted_rows, table_axes

__all__ = ["format_pair", "format_certify_table", "cost_margin_note", "format_grid",
           "bound_summary", "region_summary", "scope_line", "BOUND_ROUTES", "SCOPE"]

#: What the Monte-Carlo certificate is about (printed with it).
SCOPE = ("scope: the simulated full-order closed loop from initial conditions drawn from the "
         "evaluation distribution (docs/spec.md §6); nothing more")


def cost_margin_note(env, cost_text: str, command: str) -> str | None:
    """The note that an evaluation command ignores the training-only ``env.cost_margin``
    (``None`` without one).

    Examples:
        >>> from types import SimpleNamespace
        >>> cost_margin_note(SimpleNamespace(cost_margin=0.05), "1{p_x > 9}", "sweep")
        'note: env.cost_margin=0.05 ignored: the sweep evaluates the true cost 1{p_x > 9}'
    """
    if not env.cost_margin:
        return None
    return (f"note: env.cost_margin={env.cost_margin} ignored: the {command} evaluates the true "
            f"cost {cost_text}")


def format_pair(pair: dict, gain_names: tuple[str, ...], unit: str = "") -> str:
    """A two-line summary of one per-pair dict of
    :func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid`.

    Examples:
        >>> print(format_pair({"omega_n": 6.0, "zeta": 0.5, "diverged": True},
        ...                   ("omega_n", "zeta")))
        omega_n=6 zeta=0.5: DIVERGED (non-finite closed loop), counted as failure probability 1.0
    """

    def bound(key: str) -> str:
        if f"{key}_vacuous" not in pair:  # a row from before the key existed
            return "-"
        if pair[f"{key}_vacuous"]:
            return f"vacuous ({pair[f'{key}_reason']})"
        return f"{pair[key]:.4f}"

    head = " ".join(f"{k}={pair[k]:g}" for k in gain_names) + ": "
    if pair["diverged"]:
        return head + "DIVERGED (non-finite closed loop), counted as failure probability 1.0"
    u = f" {unit}" if unit else ""
    return (
        head + f"failure probability {pair['failure_probability']:.3f} (reduced model "
        f"{pair['reduced_failure_probability']:.3f}), tracking error "
        f"{pair['tracking_error']:.3e}{u}, e0 {pair['e0']:.3e}{u}, D {pair['D']:.3e}{u}\n"
        f"  P(safe) >= bound: analytic {bound('bound')}; fitted {bound('bound_fit')}; "
        f"coupling {bound('bound_coupling')}"
    )


def format_certify_table(pairs: list[dict], gain_names: tuple[str, ...]) -> str:
    """The per-pair lines of ``certify``: failure, D, e0, transfer terms and ``delta_R`` of both
    routes, and the dominating term."""
    g1, g2 = gain_names
    lines = [f"{g1:>8} {g2:>6} {'p_fail':>6} {'D':>7} {'e0':>7} "
             f"{'T_an':>9} {'dR_an':>9} {'T_fit':>9} {'dR_fit':>9}  dominant"]

    def f(v):
        return f"{v:9.3g}" if v is not None else f"{'-':>9}"

    for p in pairs:
        fp, d, e0 = (math.nan if p.get(k) is None else p[k]
                     for k in ("failure_probability", "D", "e0"))
        lines.append(f"{p[g1]:8g} {p[g2]:6g} {fp:6.2f} {d:7.3g} {e0:7.3g} "
                     f"{f(p['analytic_transfer_term'])} {f(p['analytic_delta_R'])} "
                     f"{f(p['fitted_transfer_term'])} {f(p['fitted_delta_R'])}  "
                     f"{p['analytic_dominant']}/{p['fitted_dominant']}")
    return "\n".join(lines)


def format_grid(rows: list[dict], key: str, title: str, missing: list[dict] = ()) -> str:
    """A text matrix of ``key`` for the console: the second gain's values as rows (top =
    largest), the first gain's as columns (the gains are the rows' first two keys)."""
    gains = gains_of(rows, missing)
    table = Table(sorted_rows(rows, gains), list(missing))
    ws, zs = table_axes(table, gains)
    cells = {row_key(r, gains): r for r in rows}
    corner = f"{gains[1]}\\{gains[0]}"
    lines = [f"{title} (rows {gains[1]}, columns {gains[0]}):",
             f"{corner:<7} " + " ".join(f"{w:>6g}" for w in ws)]
    for z in reversed(zs):
        out = []
        for w in ws:
            r = cells.get((w, z))
            v = None if r is None else r.get(key)
            out.append("  miss" if r is None else "  div." if r.get("diverged")
                       else "     -" if v is None else f"{v:6.3g}")
        lines.append(f"{z:>7g} " + " ".join(out))
    return "\n".join(lines)


#: The routes of the transfer bound: (name, grid key); docs/certify.md.
BOUND_ROUTES = (("analytic", "bound"), ("fitted", "bound_fit"), ("coupling-TV", "bound_tv"),
                ("coupling", "bound_coupling"))


def bound_summary(rows: list[dict]) -> str:
    """One console line: per route of the bound, the non-vacuous pairs and the best bound.

    Examples:
        >>> bound_summary([{"omega_n": 2.0, "zeta": 0.5, "bound_coupling": 0.61}])
        'P(safe) lower bounds, non-vacuous pairs (best): analytic 0/1; fitted 0/1; \
coupling-TV 0/1; coupling 1/1 (0.61 at 2, 0.5)'
    """
    parts = []
    for name, key in BOUND_ROUTES:
        ok = [r for r in rows if r.get(key) is not None]
        text = f"{name} {len(ok)}/{len(rows)}"
        if ok:
            best = max(ok, key=lambda r: r[key])
            g = list(best)[:2]
            text += f" ({best[key]:.3g} at {best[g[0]]:g}, {best[g[1]]:g})"
        parts.append(text)
    return "P(safe) lower bounds, non-vacuous pairs (best): " + "; ".join(parts)

def region_summary(settings: dict, rows: list[dict]) -> str:
    """The certified region of a sweep: the statement, how many pairs, where, each pair left
    out with its failures and bound, and the certificate's scope.

    Examples:
        >>> s = {"gain_names": ["omega_n", "zeta"], "confidence_level": 0.95,
        ...      "target_failure": 0.01, "region": "joint", "correction": "Bonferroni",
        ...      "pair_confidence_level": 0.975, "design": "fixed"}
        >>> rows = [{"omega_n": 2.0, "zeta": 0.5, "certified": False, "failure_count": 3,
        ...          "certificate_episodes": 1000, "failure_upper": 0.0087, "refuted": False},
        ...         {"omega_n": 6.0, "zeta": 0.5, "certified": True, "failure_count": 0,
        ...          "certificate_episodes": 1000, "failure_upper": 0.0037, "refuted": False}]
        >>> print(region_summary(s, rows))  # doctest: +NORMALIZE_WHITESPACE
        certified region: 1 of 2 pairs (spanning omega_n in [6, 6], zeta in [0.5, 0.5]; the pairs
          not certified are listed below): failure <= 0.01
          jointly at 95% over the 2 pairs (Bonferroni: each pair's Clopper-Pearson upper bound
          at 97.5%), fixed design, 1000 episodes per pair
          not certified (1): omega_n=2 zeta=0.5 3/1000 failures, bound 0.0087
          scope: the simulated full-order closed loop from initial conditions drawn from the
          evaluation distribution (docs/spec.md §6); nothing more
        >>> "listed below" in region_summary(s, rows[1:])  # every pair certified: none listed
        False
    """
    g1, g2 = settings.get("gain_names") or gains_of(rows)
    level, target = settings["confidence_level"], settings["target_failure"]
    pair_lvl = settings.get("pair_confidence_level", level)
    cert = [r for r in rows if r.get("certified")]
    left = [r for r in rows if not r.get("certified")]
    where = (f" (spanning {g1} in [{min(r[g1] for r in cert):g}, {max(r[g1] for r in cert):g}], "
             f"{g2} in [{min(r[g2] for r in cert):g}, {max(r[g2] for r in cert):g}]"
             + ("; the pairs not certified are listed below)" if left else ")")
             if cert else "")
    design = settings.get("design", "fixed")
    plan = settings.get("certificate") or {}
    looks = len(plan.get("sizes") or ()) if design == "adaptive" else 0
    bound = (f"error {_pct(1.0 - pair_lvl)} spent over {looks} looks, a Clopper-Pearson "
             "bound at each look's share" if looks
             else f"Clopper-Pearson upper bound at {_pct(pair_lvl)}")
    if settings.get("region", "per_pair") == "joint":
        how = (f"jointly at {level:.0%} over the {len(rows)} pairs "
               f"({settings.get('correction') or 'Bonferroni'}: each pair's {bound})")
    else:
        how = (f"per pair at {level:.0%} (each pair's {bound}, on its own; the set of "
               "certified pairs does not hold jointly)")
    eps = sorted({r.get("certificate_episodes") for r in rows} - {None})
    if design == "adaptive":
        refuted = sum(1 for r in rows if r.get("refuted"))
        undecided = sum(1 for r in rows if not r.get("certified") and not r.get("refuted"))
        per = (f"adaptive design, {sum(r.get('certificate_episodes') or 0 for r in rows)} "
               f"episodes in all (looks at {list(plan.get('sizes') or [])} episodes per "
               f"pair; {refuted} refuted, {undecided} undecided)")
    else:
        per = f"fixed design, {eps[0] if len(eps) == 1 else eps} episodes per pair"
    lines = [f"certified region: {len(cert)} of {len(rows)} pairs{where}: failure <= "
             f"{target:g} {how}, {per}"]
    if left:
        items = []
        for r in left:
            u = r.get("failure_upper")
            verdict = ", refuted" if r.get("refuted") else ""
            items.append(f"{g1}={r[g1]:g} {g2}={r[g2]:g} {r.get('failure_count')}/"
                         f"{r.get('certificate_episodes')} failures, bound "
                         f"{'-' if u is None else f'{u:.3g}'}{verdict}")
        lines.append(f"  not certified ({len(left)}): " + "; ".join(items))
    n = eps[0] if len(eps) == 1 else None
    if n and design == "fixed":
        floor = 1.0 - (1.0 - pair_lvl) ** (1.0 / n)  # the bound with 0 failures
        if floor > target:
            need = zero_failure_episodes(max(1.0 - pair_lvl, MIN_PAIR_ERROR), target)
            need = f"{math.ceil(need)}" if need < 1e15 else f"{need:.3g}"
            lines.append(f"  with {n} episodes per pair even 0 failures only bound the failure "
                         f"by {floor:.3g}: eval.num_initial_states >= {need} can certify "
                         f"{target:g}")
    lines.append("  " + scope_line(settings))
    return "\n".join(lines)


def scope_line(settings: dict) -> str:
    """:data:`SCOPE`, or under a declared mismatch (``settings["mismatch"]``, not nominal) the
    scope over the joint distribution of initial condition and plant (``docs/certify.md``,
    "Under a declared mismatch").

    Examples:
        >>> print(scope_line({"mismatch": {"nominal": False, "description":
        ...       "mismatch=x: mass ~ U[0.8, 1.2] kg"}}))  # doctest: +NORMALIZE_WHITESPACE
        scope: the simulated full-order closed loop, each episode's plant drawn from
        mismatch=x: mass ~ U[0.8, 1.2] kg, its initial condition from the evaluation
        distribution (docs/spec.md §6); the controller designed from the nominal model;
        nothing more
    """
    m = settings.get("mismatch") or {}
    if not m or m.get("nominal", True):
        return SCOPE
    return ("scope: the simulated full-order closed loop, each episode's plant drawn from "
            f"{m['description'].split('; each episode')[0]}, its initial condition from the "
            "evaluation distribution (docs/spec.md §6); the controller designed from the "
            "nominal model; nothing more")


def _pct(level: float) -> str:
    """A confidence level as a percentage with the digits it needs (``0.9995`` -> ``99.95%``)."""
    text = f"{100 * level:.4g}"
    return f"{text}%"
