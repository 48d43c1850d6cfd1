"""The gain grid's memory estimate, checked when the config is read (before any work) and
again by :func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid`."""

from __future__ import annotations

from cascade_rl.validation import check_memory

__all__ = ["BYTES_PER_ENV_STEP", "MAX_BYTES", "check_grid_memory"]

#: Memory per env and step of the gain grid's evaluation (records, float64 copies, bound terms),
#: a generous estimate in bytes.
BYTES_PER_ENV_STEP = 160

#: The default ``max_bytes`` of :func:`~cascade_rl.evaluation.gain_grid.evaluate_gain_grid`:
#: the memory one gain pair may take.
MAX_BYTES = 8 * 2**30


def check_grid_memory(n: int, steps: int, max_bytes: int = MAX_BYTES) -> None:
    """Refuses ``n`` initial conditions x ``steps`` steps when one gain pair's envs alone would
    need more than ``max_bytes`` (the pairs run in chunks, so only one pair must fit).

    Raises:
        ValueError: with the estimate in GiB.

    Examples:
        >>> check_grid_memory(1_000_000, 200)
        Traceback (most recent call last):
        ...
        ValueError: 1000000 initial conditions x 200 steps need about 29.8 GiB per gain pair \
(allowed 8.0 GiB): lower eval.num_initial_states or env.max_steps
    """
    check_memory(int(n) * int(steps) * BYTES_PER_ENV_STEP, max_bytes,
                 f"{n} initial conditions x {steps} steps", "lower eval.num_initial_states or "
                 "env.max_steps", per=" per gain pair")
