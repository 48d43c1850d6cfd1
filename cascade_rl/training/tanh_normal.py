"""The old import path of :mod:`cascade_rl.policy.distribution` (the distribution lives in the
policy package, below training and evaluation)."""

from cascade_rl.policy.distribution import *  # noqa: F401,F403
from cascade_rl.policy.distribution import __all__  # noqa: F401
