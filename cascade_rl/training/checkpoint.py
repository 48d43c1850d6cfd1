"""Training checkpoints (``checkpoint.pt``, written by the trainer): plain data read with
:func:`~cascade_rl.policy.file.load_checkpoint` (``weights_only=True``: no code runs).
The policy file lives in :mod:`cascade_rl.policy.file`, below training and evaluation."""

from __future__ import annotations

import os

import torch

from cascade_rl.policy.file import (
    load_checkpoint,
)

__all__ = ["load_resume_state"]


#: What a training checkpoint holds: key -> (types allowed, what it is).
_RESUME_KEYS = {"iteration": (int, "an int >= 0"), "frames": (int, "an int >= 0"),
                "history": (list, "a list"), "actor": (dict, "a state dict"),
                "critic": (dict, "a state dict"), "actor_opt": (dict, "an optimiser state"),
                "critic_opt": (dict, "an optimiser state"), "multiplier": (dict, "a state dict")}


#: The multiplier's state (not its hyperparameters, where ``lambda_max`` may be inf).
_MULTIPLIER_STATE = ("multiplier", "integral", "p_ema", "c_ema", "c_hist")


def _first_non_finite(value, name: str, allow_inf: bool = False) -> str | None:
    """The dotted name of the first float tensor or float in ``value`` (nested dicts, lists)
    holding a NaN or inf (only a NaN with ``allow_inf``), or ``None``."""
    if isinstance(value, (float, torch.Tensor)):
        t = torch.as_tensor(value)
        if not (t.is_floating_point() or t.is_complex()):
            return None
        ok = ~torch.isnan(t) if allow_inf else torch.isfinite(t)
        return None if bool(ok.all()) else name
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        bad = _first_non_finite(v, f"{name}.{k}", allow_inf)
        if bad is not None:
            return bad
    return None


def load_resume_state(path: str | os.PathLike) -> dict:
    """Loads a training checkpoint for ``resume=true`` and checks it is one, whole and sane:
    each key of :data:`_RESUME_KEYS` of the right type, ``iteration``/``frames`` ints >= 0
    (not bools or strings), ``trained_at`` an int or null, and every weight, optimiser moment
    and the multiplier finite. Plain data only (:func:`load_checkpoint`); a plant named in its
    stored config is compared as a string, never imported.

    Raises:
        FileNotFoundError: no such file.
        ValueError: naming the file and the first bad key.
    """
    state = load_checkpoint(path)
    if not isinstance(state, dict):
        raise ValueError(f"checkpoint {path} is not a training checkpoint (a "
                         f"{type(state).__name__}, not a mapping): give the run's checkpoint.pt")
    missing = [k for k in _RESUME_KEYS if k not in state]
    if missing:
        what = "a policy file" if "spec" in state else "not a training checkpoint"
        raise ValueError(f"checkpoint {path} is {what} (no {missing}): give the run's "
                         "checkpoint.pt")
    for key, (kind, allowed) in _RESUME_KEYS.items():
        v = state[key]
        if isinstance(v, bool) or not isinstance(v, kind) or (kind is int and v < 0):
            raise ValueError(f"checkpoint {path} is corrupt: {key}={v!r:.80} ({allowed} is "
                             "needed)")
    t = state.get("trained_at")
    if t is not None and (isinstance(t, bool) or not isinstance(t, int) or t < 0):
        raise ValueError(f"checkpoint {path} is corrupt: trained_at={t!r:.80} (an int >= 0 or "
                         "null is needed)")
    multiplier = state["multiplier"]
    for key in ("actor", "critic", "cost_critic", "actor_opt", "critic_opt", "multiplier"):
        bad = _first_non_finite(state.get(key), key, allow_inf=key == "multiplier")
        for k in _MULTIPLIER_STATE if key == "multiplier" and bad is None else ():
            bad = _first_non_finite(multiplier.get(k), f"multiplier.{k}")
            if bad is not None:
                break
        if bad is not None:
            raise ValueError(f"checkpoint {path} has non-finite values (NaN or inf) in {bad}: "
                             "refusing to resume from it")
    config = state.get("config")
    if config is not None and not isinstance(config, dict):
        raise ValueError(f"checkpoint {path} is corrupt: config is a {type(config).__name__}, "
                         "not a mapping")
    return state
