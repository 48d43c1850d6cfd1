"""Every run's cost, computed from its config alone and bounded before it starts.

:func:`run_cost` says what a command will run — episodes and env-steps (and, for the adaptive
certificate, the per-pair episode count of its last look) — from the validated settings, and
:func:`check_cost` refuses, with one line naming the keys and the figure, a run above
``limits`` (:class:`LimitsConfig`: ``limits.max_episodes``, ``limits.max_env_steps``,
overridable on the command line, ``docs/configuration.md``). The certificate's statement is
refused too where float64 cannot hold it: a per-pair error ``(1 - level) / m`` (``joint``) or
``1 - level`` (``per_pair``) that rounds to 0 or to 1. Figures are floats throughout, so a
target of ``1e-300`` is a figure (``7.6e+301`` episodes), never an overflow.

The evaluation commands' episodes: ``N`` initial conditions on the reduced model and at each of
the ``m`` pairs (``eval.num_initial_states``), plus, with ``confidence.design=adaptive``, at
most ``n_R`` per pair (:func:`~cascade_rl.safety.sequential.plan_rounds`: every pair run to the
last look). Training's env-steps: ``algo.iterations x env.num_envs x env.max_steps`` plus the
evaluations (``eval.num_initial_states`` episodes every ``eval.every`` iterations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cascade_rl.config.checks import ConfigError, check_fields, setting

__all__ = ["LimitsConfig", "MAX_EPISODES", "MAX_ENV_STEPS", "MIN_PAIR_ERROR",
           "zero_failure_episodes", "look_errors", "run_cost", "check_cost",
           "check_confidence_statement"]

#: Default ``limits.max_episodes``: episodes one command may run (all pairs, rounds, models).
MAX_EPISODES = 10**8
#: Default ``limits.max_env_steps``: env-steps one command may run (about 3.5 h of the sweep on
#: the 2-core machine of docs/performance.md at its ~8e5 env-steps/s).
MAX_ENV_STEPS = 10**10
#: The smallest per-pair error a certificate may spend: below it ``1 - error`` is 1.0 in float64.
MIN_PAIR_ERROR = 1e-15


@dataclass
class LimitsConfig:
    """What one run may cost (checked from the config before any work, :func:`check_cost`).

    ``max_episodes``: episodes in all (every pair, round and the reduced model);
    ``max_env_steps``: env-steps in all (episodes x ``env.max_steps``; training's frames and
    evaluations). Raise them on purpose (``limits.max_env_steps=1e11``)."""

    max_episodes: float = setting(
        MAX_EPISODES, "the most episodes one run may make (every pair, adaptive round and the "
        "reduced model; training: its episodes and evaluations); a run whose config needs more "
        "is refused at start-up with the figure, e.g. `confidence.target_failure=1e-12` "
        "adaptive (7.6e14); raise it on purpose", low=1)
    max_env_steps: float = setting(
        MAX_ENV_STEPS, "the most env-steps one run may make (episodes x env.max_steps; "
        "training: algo.iterations x env.num_envs x env.max_steps and the evaluations); 1e10 "
        "is about 3.5 h of the sweep on the 2-core machine of docs/performance.md", low=1)

    def check(self, p: str) -> None:
        check_fields(self, p)


def zero_failure_episodes(alpha: float, target: float) -> float:
    """``ln(alpha) / ln(1 - target)``: the (real) episode count whose Clopper–Pearson bound at
    error ``alpha`` certifies ``target`` with no failure, as a float (``inf`` past float64, never
    an overflow; at least 1).

    Examples:
        >>> round(zero_failure_episodes(0.05, 0.01), 2)
        298.07
        >>> zero_failure_episodes(0.05 / 99, 1e-300) > 1e300, zero_failure_episodes(0.05, 5e-324)
        (True, inf)
    """
    alpha, target = float(alpha), float(target)
    if not (0.0 < alpha <= 1.0 and 0.0 < target < 1.0):
        raise ValueError(f"need alpha in (0, 1] and target in (0, 1), got {alpha}, {target}")
    return max(1.0, math.log(alpha) / math.log1p(-target))


def _pair_error(conf, num_pairs: int) -> float:
    return (1.0 - float(conf.level)) / (max(int(num_pairs), 1) if conf.region == "joint" else 1)


def look_errors(conf, num_pairs: int) -> dict[str, float]:
    """The errors each pair spends at its looks (``docs/certify.md``): the fixed design's one
    look, or the adaptive design's last look and each earlier one
    (:func:`~cascade_rl.safety.sequential.plan_rounds`), keyed by what sets them."""
    err = _pair_error(conf, num_pairs)
    if conf.design != "adaptive" or conf.rounds == 1:
        return {"each pair's error": err}
    return {"each pair's error": err, "the last look's error": err * conf.final_share,
            "each earlier look's error": err * (1.0 - conf.final_share) / (conf.rounds - 1)}


def check_confidence_statement(conf, num_pairs: int, p: str = "confidence") -> None:
    """Refuses a statement float64 cannot compute: an error a pair spends at a look
    (:func:`look_errors`: ``(1 - level) / m`` with ``region=joint``, ``1 - level`` with
    ``per_pair``, split over the looks by ``final_share``) below :data:`MIN_PAIR_ERROR`, where
    ``1 - error`` (the bound's level) rounds to 1, or at 1 (a level that rounds to 0).

    Raises:
        ConfigError: naming the keys, the figure and the range.
    """
    keys = f"{p}.level" + (f" with {num_pairs} pairs ({p}.region=joint)"
                           if conf.region == "joint" else "")
    for what, err in look_errors(conf, num_pairs).items():
        if not MIN_PAIR_ERROR <= err < 1.0:
            adaptive = what != "each pair's error"
            key = (f"{p}.final_share={conf.final_share!r}" if adaptive
                   else f"{p}.level={conf.level!r}")
            raise ConfigError(
                f"invalid config value {key}: {what} from {keys}"
                + (f", {p}.rounds={conf.rounds} and {p}.final_share={conf.final_share!r}"
                   if adaptive else "")
                + f" is {err:.3g}, outside [{MIN_PAIR_ERROR:g}, 1) where float64 holds the "
                "bound's level 1 - error; "
                + ("lower the level" if err < MIN_PAIR_ERROR and not adaptive else
                   "move final_share away from 0 and 1 or lower the level" if adaptive else
                   "raise the level"))


def _num_pairs(settings) -> int:
    grid = getattr(settings, "gains", None) or (settings.grid if hasattr(settings, "report")
                                                else None)
    if not grid:
        return 1
    return math.prod(len(v) for v in grid.values())


def run_cost(settings, exact=None) -> dict:
    """What ``settings`` (a validated command config) will run, from the config alone.

    ``exact``: the evaluation commands' own count of their plan
    (:func:`~cascade_rl.evaluation.certification.certification_cost`, passed in by
    :func:`~cascade_rl.config.settings.to_settings`: the config sits below the evaluation),
    used once the float estimate here is finite.

    Returns:
        ``{"episodes", "env_steps", "what", "keys"}``: floats (never an overflow), a phrase
        saying what they count and the keys that set them; with the adaptive design also
        ``"pair_episodes"`` (``n_R``, each pair's episodes at the last look).

    Examples:
        >>> from cascade_rl.config.settings import compose_settings
        >>> c = run_cost(compose_settings("sweep"))
        >>> c["episodes"], c["env_steps"]
        (100000.0, 20000000.0)
    """
    steps = float(settings.env.max_steps)
    if hasattr(settings, "algo"):  # training
        e = settings.env
        it = float(settings.algo.iterations)
        evals = math.floor(it / settings.eval.every) + 1
        frames = it * e.num_envs * steps
        episodes = it * e.num_envs + evals * settings.eval.num_initial_states
        return {"episodes": episodes, "env_steps": frames + evals *
                settings.eval.num_initial_states * steps,
                "what": f"{int(it)} iterations x {e.num_envs} envs x {int(steps)} steps and "
                        f"{evals} evaluations of {settings.eval.num_initial_states} episodes",
                "keys": "algo.iterations, env.num_envs, env.max_steps, eval.every, "
                        "eval.num_initial_states"}
    n = float(settings.eval.num_initial_states)
    m = _num_pairs(settings)
    episodes = n * (m + 1)
    what = f"{int(n)} initial conditions x ({m} pairs + the reduced model)"
    keys = "eval.num_initial_states, the grid"
    out = {}
    conf = settings.confidence
    if conf.design == "adaptive":
        err = _pair_error(conf, m)
        last = err * (conf.final_share if conf.rounds > 1 else 1.0)
        n_last = zero_failure_episodes(last, conf.target_failure)
        n_last = max(n_last, float(min(conf.first_round, n_last)))
        # in floats: ceil of a float near 1e308 times the pairs is an int no float holds
        episodes += m * float(math.ceil(n_last)) if math.isfinite(n_last) else math.inf
        what += (f" + up to {n_last:.3g} adaptive episodes per pair (its last look) x {m} "
                 "pairs")
        keys = ("confidence.target_failure, confidence.level, confidence.region, "
                "confidence.final_share, " + keys)
        out["pair_episodes"] = n_last
    if exact is not None and math.isfinite(episodes) and episodes <= 2.0**53:
        exact = exact(settings)  # the plan's own counts
        episodes = exact["episodes"]
        if exact["pairs"] != m:
            what = what.replace(f"({m} pairs", f"({exact['pairs']} pairs of this shard")
    return {"episodes": float(episodes), "env_steps": float(episodes) * steps, "what": what,
            "keys": keys, **out}


def check_cost(settings, exact=None) -> dict:
    """Refuses ``settings`` whose :func:`run_cost` exceeds its ``limits`` (and, for the
    evaluation commands, a certificate statement float64 cannot hold,
    :func:`check_confidence_statement`); returns the cost.

    Raises:
        ConfigError: one line naming the keys, the figure and the limit.

    Examples:
        >>> from cascade_rl.config.settings import compose_settings
        >>> compose_settings("sweep", ["confidence.design=adaptive",
        ...                            "confidence.target_failure=1e-12"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid config value \
confidence.target_failure=1e-12: the run needs about 7.62e+14 episodes ...
    """
    conf = getattr(settings, "confidence", None)
    if conf is not None:
        check_confidence_statement(conf, _num_pairs(settings))
    cost = run_cost(settings, exact)
    lim = settings.limits
    adaptive = conf is not None and conf.design == "adaptive"
    first = ("confidence.target_failure", conf.target_failure) if adaptive else None
    for figure, limit in (("episodes", lim.max_episodes), ("env_steps", lim.max_env_steps)):
        if not cost[figure] <= limit:
            key, value = first or _first_key(settings)
            name = figure.replace("_", "-")
            raise ConfigError(
                f"invalid config value {key}={value!r}: the run needs about {cost[figure]:.3g} "
                f"{name} ({cost['what']}), above limits.max_{figure}={limit:.3g}; lower "
                f"{cost['keys']}, or raise limits.max_{figure} on purpose")
    return cost


def _first_key(settings) -> tuple[str, object]:
    if hasattr(settings, "algo"):
        return "algo.iterations", settings.algo.iterations
    return "eval.num_initial_states", settings.eval.num_initial_states
