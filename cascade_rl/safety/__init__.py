"""Safety certificates for zero-shot transfer in cascade systems (Theorem 1).

:mod:`.certificate` (the Lyapunov certificate of a plant's linear error model), :mod:`.fit`
(rollout terms and the empirical fit), :mod:`.theorem` (the bound and its inversion), all
re-exported here; :mod:`.certify` (the certificate of a target safety), :mod:`.coupling` and
:mod:`.confidence`.
"""

from cascade_rl.safety.certificate import *  # noqa: F403  (the names of certificate.__all__)
from cascade_rl.safety.certificate import __all__ as _certificate
from cascade_rl.safety.fit import *  # noqa: F403
from cascade_rl.safety.fit import __all__ as _fit
from cascade_rl.safety.theorem import *  # noqa: F403
from cascade_rl.safety.theorem import __all__ as _theorem

__all__ = [*_certificate, *_fit, *_theorem]
