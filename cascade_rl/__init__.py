"""cascade_rl: safe zero-shot transfer for cascade dynamical systems, on TorchRL.

Layout: ``plants/`` (one package per plant behind :class:`~cascade_rl.plants.CascadePlant`),
``envs/`` (the env base and the closed-loop wrapper), ``transforms/``, ``objectives/``,
``safety/`` (Theorem 1), ``policy/`` (network, distribution, policy file), ``training/``,
``evaluation/``, ``reporting/``, ``config/``; the commands ``train``, ``transfer``, ``sweep``,
``certify``, ``report`` and ``main`` are thin modules at the top level over them. The imports
run one way, bottom to top (``docs/concepts.md``, "Layers").
"""

__version__ = "0.1.0"
__all__ = ["load_policy", "__version__"]


def __getattr__(name: str):
    """``cascade_rl.load_policy`` on first use: importing any module of the package runs this
    file first, so it imports nothing at import time (the layers stay one way)."""
    if name == "load_policy":
        from cascade_rl.policy.file import load_policy

        return load_policy
    raise AttributeError(f"module 'cascade_rl' has no attribute {name!r}")
