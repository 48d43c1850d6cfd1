"""The old import path of :mod:`cascade_rl.policy.network` (the networks live in the policy
package, below training and evaluation)."""

from cascade_rl.policy.network import *  # noqa: F401,F403
from cascade_rl.policy.network import __all__  # noqa: F401
