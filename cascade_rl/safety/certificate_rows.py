"""The Monte-Carlo certificate columns of result rows, checked and recomputed from their counts.

A report reads ``sweep.json`` / ``transfer.json`` files it did not make; their certificate
columns (``failure_count``, ``certificate_episodes``, ``failure_upper``, ``certified``,
``refuted``) must be what the counts give under the statement in ``settings``
(``docs/certify.md``): :func:`certificate_problem` says what is not (certified and refuted at
once, a count above its episodes, a bound that is not the Clopper–Pearson bound of the counts,
a decision the bound does not make, an adaptive plan that is no plan), and :func:`joint_rows`
recomputes a multirun's per-job bounds under the joint statement over the pairs found. The
reporting code only reads, validates and draws; the statistics are here.
"""

from __future__ import annotations

import math

import torch

from cascade_rl.safety.confidence import (
    binomial_cdf,
    clopper_pearson_lower,
    clopper_pearson_upper,
    decision_thresholds,
    pair_level,
)

__all__ = ["certificate_problem", "plan_problem", "joint_rows", "MAX_CHECKED_EPISODES"]

#: Rows with more episodes than this are checked for their decisions, not their bound's value.
MAX_CHECKED_EPISODES = 10**6
#: How far a stored bound's binomial tail may be from its error (relative, plus an absolute
#: 1e-12): the bounds are bisected to 2^-60.
_TAIL_RTOL = 1e-4


def _count(value, lo: int) -> int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if not math.isfinite(value) or not float(value).is_integer() or value < lo or value > 2**53:
        return None
    return int(value)


def _prob(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and 0.0 <= value <= 1.0)


def plan_problem(settings: dict) -> str | None:
    """What is wrong with a result's certificate statement and, for the adaptive design, its
    plan (``settings["certificate"]``: ``sizes`` positive and strictly increasing integers,
    one ``alphas`` entry in (0, 1) each, ``rounds`` a record per look made, ``episodes`` a count);
    ``None`` when nothing is."""
    for key in ("confidence_level", "target_failure", "pair_confidence_level"):
        v = settings.get(key)
        if v is not None and not (_prob(v) and 0.0 < v < 1.0):
            return f"settings.{key}={v!r}: a number in (0, 1) is needed"
    if settings.get("region") not in (None, "joint", "per_pair"):
        return f"settings.region={settings.get('region')!r}: 'joint' or 'per_pair' is needed"
    if settings.get("design") != "adaptive":
        return None
    cert = settings.get("certificate")
    if not isinstance(cert, dict):
        return "settings.certificate: the adaptive design's plan (a mapping) is needed"
    sizes, alphas = cert.get("sizes"), cert.get("alphas")
    if not isinstance(sizes, list) or not sizes or any(_count(s, 1) is None for s in sizes) or any(
            b <= a for a, b in zip(sizes, sizes[1:])):
        return (f"settings.certificate.sizes={sizes!r}: positive, strictly increasing episode "
                "counts are needed")
    if not isinstance(alphas, list) or len(alphas) != len(sizes) or not all(
            _prob(a) and 0.0 < a < 1.0 for a in alphas):
        return (f"settings.certificate.alphas={alphas!r}: one error in (0, 1) per look is "
                "needed")
    rounds = cert.get("rounds")
    if rounds is not None and (not isinstance(rounds, list) or len(rounds) > len(sizes) or any(
            not isinstance(r, dict) or any(_count(r.get(k), 0) is None for k in (
                "round", "pairs", "episodes_per_pair", "episodes") if k in r) for r in rounds)):
        return (f"settings.certificate.rounds={rounds!r}: at most one round record per look "
                f"({len(sizes)}), each with counts, is needed")
    if cert.get("episodes") is not None and _count(cert.get("episodes"), 0) is None:
        return f"settings.certificate.episodes={cert.get('episodes')!r}: a count is needed"
    return None


def _look_error(settings: dict, n: int) -> tuple[float | None, str | None]:
    """The error the bound of a row with ``n`` episodes was computed at (``None`` and why
    when ``n`` fits no look of the plan)."""
    if settings.get("design") == "adaptive":
        cert = settings["certificate"]
        if n not in cert["sizes"]:
            return None, (f"certificate_episodes={n}: not a look of the plan "
                          f"(settings.certificate.sizes={cert['sizes']})")
        return float(cert["alphas"][cert["sizes"].index(n)]), None
    level = settings.get("pair_confidence_level", settings.get("confidence_level"))
    return (None, None) if level is None else (1.0 - float(level), None)


def certificate_problem(row: dict, settings: dict, *, cache: dict | None = None) -> str | None:
    """What is wrong with one row's certificate columns under ``settings`` (``None``: nothing,
    or no certificate columns): both ``certified`` and ``refuted``, counts that are not
    counts or exceed the episodes, a ``failure_upper`` outside [0, 1] or that is not the
    Clopper–Pearson bound of the counts at the look's level, ``certified``/``refuted`` other
    than what the counts decide at that level (``decision_thresholds``), or (fixed design) a
    ``failure_probability`` that is not ``failure_count / certificate_episodes``.

    ``cache`` (a dict) keeps the thresholds per ``(n, error)`` across the rows of one file.

    Examples:
        >>> s = {"design": "fixed", "pair_confidence_level": 0.95, "target_failure": 0.01}
        >>> certificate_problem({"failure_count": 0, "certificate_episodes": 299,
        ...                      "failure_upper": 0.0099695, "certified": True,
        ...                      "refuted": True}, s)
        'certified and refuted are both true'
    """
    keys = ("failure_count", "certificate_episodes", "failure_upper", "certified", "refuted")
    if all(row.get(k) is None for k in keys):
        return None
    cert, ref = row.get("certified"), row.get("refuted")
    for key, v in (("certified", cert), ("refuted", ref)):
        if v is not None and not isinstance(v, bool):
            return f"{key}={v!r}: true or false is needed"
    if cert and ref:
        return "certified and refuted are both true"
    n = _count(row.get("certificate_episodes"), 1)
    if n is None:
        return (f"certificate_episodes={row.get('certificate_episodes')!r}: a positive episode "
                "count is needed")
    k = _count(row.get("failure_count"), 0)
    if k is None or k > n:
        return (f"failure_count={row.get('failure_count')!r}: a count in [0, "
                f"certificate_episodes={n}] is needed")
    u = row.get("failure_upper")
    if not _prob(u):
        return f"failure_upper={u!r}: a probability in [0, 1] is needed"
    target = settings.get("target_failure")
    alpha, why = _look_error(settings, n)
    if why:
        return why
    if target is None or alpha is None:
        return None
    if settings.get("design") != "adaptive":
        p = row.get("failure_probability")
        if _prob(p) and abs(p - k / n) > 1e-6:
            return (f"failure_probability={p!r}: not failure_count / certificate_episodes = "
                    f"{k}/{n}")
    cache = {} if cache is None else cache
    if (n, alpha) not in cache:
        cache[(n, alpha)] = decision_thresholds(n, float(target), alpha)
    k_cert, k_ref = cache[(n, alpha)]
    if cert is not None and cert != (k <= k_cert):
        return (f"certified={cert}: {k}/{n} failures {'do' if k <= k_cert else 'do not'} "
                f"certify {target:g} at level {1 - alpha:.6g}")
    if ref is not None and ref != (k >= k_ref):
        return (f"refuted={ref}: {k}/{n} failures {'do' if k >= k_ref else 'do not'} refute "
                f"{target:g} at level {1 - alpha:.6g}")
    if k == n:
        good = u == 1.0
    elif n <= MAX_CHECKED_EPISODES:
        # u in float64: a bound near 1 (99 of 100 failures at a strict level) rounded to
        # float32 would move the tail by ~20 %, past the tolerance
        tail = float(binomial_cdf(torch.tensor(k), torch.tensor(n),
                                  torch.tensor(float(u), dtype=torch.float64)))
        good = abs(tail - alpha) <= _TAIL_RTOL * alpha + 1e-12
    else:
        good = True
    if not good:
        return (f"failure_upper={u!r}: not the Clopper-Pearson bound of {k}/{n} failures at "
                f"level {1 - alpha:.6g}")
    return None


def joint_rows(rows: list[dict], settings: dict) -> list[dict]:
    """A multirun's pairs under the joint statement its jobs asked for: each job bounded its
    own pair (a family of one), so the bounds are recomputed at the Bonferroni level over the
    ``m`` pairs found (``settings`` updated), as the sweep computes them. Adaptive jobs'
    episode counts depend on their data, so their bounds cannot be recomputed at another
    level: their statement stays per pair (``settings["region"]``)."""
    if settings.get("design") == "adaptive" and settings.get("region") == "joint":
        settings.update(region="per_pair", correction=None)
        return rows
    if settings.get("region") != "joint" or not rows or any(
            r.get("failure_count") is None or not r.get("certificate_episodes") for r in rows):
        return rows
    m = len(rows)
    level, target = settings["confidence_level"], settings["target_failure"]
    pair = pair_level(level, m, "joint")
    k = torch.tensor([int(r["failure_count"]) for r in rows])
    n = torch.tensor([int(r["certificate_episodes"]) for r in rows])
    upper = clopper_pearson_upper(k, n, pair).tolist()
    lower = clopper_pearson_lower(k, n, pair).tolist()
    settings.update(family_size=m, pair_confidence_level=pair)
    return [{**r, "failure_upper": u, "certified": u <= target, "refuted": lo > target}
            for r, u, lo in zip(rows, upper, lower)]
