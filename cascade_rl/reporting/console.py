"""Console text of the commands: one gain pair, a certify table (the grids are
:func:`cascade_rl.reporting.report.format_grid`)."""

from __future__ import annotations

import math

from cascade_rl.evaluation.certify_csv import format_certify_csv

__all__ = ["format_pair", "format_certify_table", "format_certify_csv", "cost_margin_note"]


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
