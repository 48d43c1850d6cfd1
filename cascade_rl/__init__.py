"""cascade_rl: safe zero-shot transfer for cascade dynamical systems, on TorchRL."""

__version__ = "0.1.0"
