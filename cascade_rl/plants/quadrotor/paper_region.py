"""The quadrotor grid's figures around the paper's region and the transfer target of
``docs/transfer.md``, for the seed table (:func:`cascade_rl.reporting.seeds.judge`)."""

from __future__ import annotations

__all__ = ["paper_region"]

P = "failure_probability"


def paper_region(rows: list[dict]) -> dict:
    """The paper's region (``omega_n <= 5`` and ``zeta <= 0.6``): failing pairs inside and
    outside it, the worst pair outside it, and whether the transfer target holds (0 failures at
    every pair with ``omega_n >= 6``, at most 0.005 at the other pairs outside the region).

    Examples:
        >>> rows = [{"omega_n": 2.0, "zeta": 0.2, P: 0.3}, {"omega_n": 6.0, "zeta": 0.7, P: 0.0}]
        >>> out = paper_region(rows)
        >>> out["pairs_failing_inside"], out["pairs_failing_outside"], out["transfer_holds"]
        (1, 0, True)
    """
    def inside(r):
        return r["omega_n"] <= 5 and r["zeta"] <= 0.6 + 1e-9

    ins, outs = [r for r in rows if inside(r)], [r for r in rows if not inside(r)]
    worst = max(outs, key=lambda r: r[P]) if outs else None
    high = [r[P] for r in rows if r["omega_n"] >= 6]
    out = {
        "pairs_failing_outside": sum(r[P] > 0 for r in outs),
        "pairs_failing_inside": sum(r[P] > 0 for r in ins),
        "worst_outside": {"omega_n": worst["omega_n"], "zeta": worst["zeta"], P: worst[P]}
        if worst else None,
        "max_failure_omega_ge_6": max(high) if high else None,
        "max_failure_other_outside": max([r[P] for r in outs if r["omega_n"] < 6] or [0.0]),
        "mean_failure_inside": sum(r[P] for r in ins) / len(ins) if ins else None,
    }
    out["transfer_holds"] = ((out["max_failure_omega_ge_6"] or 0.0) == 0.0
                             and out["max_failure_other_outside"] <= 0.005)
    return out
