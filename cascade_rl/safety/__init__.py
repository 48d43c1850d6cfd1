"""Safety certificates for zero-shot transfer in cascade systems (Theorem 1): the terms and
bounds of :mod:`.bound` (re-exported here) and the certificate of a target safety,
:mod:`.certify`."""

from cascade_rl.safety.bound import *  # noqa: F403  (the names of bound.__all__)
from cascade_rl.safety.bound import __all__  # noqa: F401
