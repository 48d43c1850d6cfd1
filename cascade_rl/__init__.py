"""cascade_rl: safe zero-shot transfer for cascade dynamical systems, on TorchRL."""

from cascade_rl.checkpoint import load_policy

__version__ = "0.1.0"
__all__ = ["load_policy", "__version__"]
