"""The portable policy file: plain data (tensors, numbers, strings) read with
``torch.load(..., weights_only=True)``, so a file can never run code when it is read; the
deterministic policy module a file loads as.

:func:`save_policy` writes what :func:`load_policy` rebuilds without the training config;
:func:`load_checkpoint` is the plain-data reader of every file cascade_rl saves (a policy file
here, a training checkpoint in :mod:`cascade_rl.training.checkpoint`).
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule

from cascade_rl.io import atomic_save
from cascade_rl.policy.deterministic import check_tanh, deterministic_action
from cascade_rl.policy.network import make_actor
from cascade_rl.validation import check_policy_tensors

__all__ = ["load_checkpoint", "save_policy", "load_policy", "load_eval_policy",
           "check_policy_fits", "DeterministicPolicy", "POLICY_FORMAT"]

POLICY_FORMAT = "cascade_rl.policy/1"


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Loads a checkpoint or policy file as plain data (``weights_only=True``: no code runs).

    Raises:
        FileNotFoundError: no such file (or a directory).
        ValueError: corrupt, not a torch file, or holding anything but plain data (e.g. a
            pickled object), naming the file.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a directory, not a file" if path.is_dir() else "not found"
        raise FileNotFoundError(f"checkpoint {what}: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        found = [ln.strip() for ln in str(err).splitlines()
                 if "unsupported global" in ln.lower()]  # torch 2.4-2.13 wordings
        if not found:  # not a pickled object: corrupt or not a torch file
            raise ValueError(f"cannot read checkpoint {path}: corrupt or not a torch file "
                             f"({type(err).__name__})") from err
        raise ValueError(f"refusing to load {path}: it holds more than tensors and plain data "
                         f"(a file made by cascade_rl never does; {found[0]})") from None
    except Exception as err:  # corrupt or not a torch file
        lines = str(err).strip().splitlines()
        raise ValueError(f"cannot read checkpoint {path}: corrupt or not a torch file "
                         f"({lines[0] if lines else type(err).__name__})") from err


def save_policy(actor, path: str | os.PathLike, *, spec: dict, meta: dict | None = None) -> None:
    """Saves a policy that :func:`load_policy` rebuilds without the training config.

    Args:
        actor: the actor built by :func:`cascade_rl.policy.network.make_actor`.
        path: destination file.

    Keyword Args:
        spec (dict): the :func:`~cascade_rl.policy.network.make_actor` keyword arguments.
        meta (dict, optional): anything else worth keeping (training config, iteration, scores).
    """
    atomic_save(
        {"format": POLICY_FORMAT, "spec": spec, "state_dict": actor.state_dict(),
         "meta": meta or {}},
        path,
    )


def load_policy(path: str | os.PathLike, device: str | torch.device = "cpu") -> TensorDictModule:
    """Loads a saved policy as a deterministic ``TensorDictModule`` ``"observation" -> "action"``.

    The returned module maps ``[*B, obs_dim]`` observations to ``[*B, n_a]`` reduced actions
    (the squashed mean of the trained distribution; the quadrotor's ``[dF, theta*]``) and runs
    on the plant's reduced env and on its closed loop.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a cascade_rl policy, is corrupt, has non-finite weights
            or a spec/weights that do not build an actor (naming the file).
    """
    data = load_checkpoint(path)
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise ValueError(f"{path} is not a cascade_rl policy file (format {POLICY_FORMAT})")
    if not isinstance(data.get("spec"), dict) or not isinstance(data.get("state_dict"), dict):
        raise ValueError(f"{path} is not a cascade_rl policy file: no 'spec'/'state_dict'")
    check_policy_tensors(data["state_dict"], path)
    try:
        actor = make_actor(**data["spec"])
        actor.load_state_dict(data["state_dict"])
    except (TypeError, ValueError, KeyError, RuntimeError) as err:  # a bad spec or weights
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(f"cannot build a policy from {path}: its spec {data['spec']!r} or its "
                         f"weights do not fit make_actor ({first})") from err
    actor.eval()
    module = DeterministicPolicy(actor).to(device)
    module.meta = data.get("meta", {})
    module.spec = dict(data["spec"])
    return module


def check_policy_fits(policy, path, env) -> None:
    """Refuses a policy made for another plant or another observation/action size.

    Args:
        policy: from :func:`load_policy` (its ``meta`` and the actor's spec are read).
        path: the file, for the message.
        env (EnvConfig): the plant's env config it is about to run on.

    Raises:
        ValueError: naming the file, what it was made for and what the env needs.
    """
    from cascade_rl.plants import get_plant, same_plant

    plant = get_plant(env.plant)  # the plant the config selects (imported by the config)
    spec = getattr(policy, "spec", {}) or {}
    meta = policy.meta if isinstance(getattr(policy, "meta", None), dict) else {}
    config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    trained_on = config.get("env") if isinstance(config.get("env"), dict) else {}
    made_for = trained_on.get("plant", trained_on.get("name"))  # ``name``: older files
    # data, never imported: a string compared with the selected plant
    if made_for is not None and not same_plant(made_for, env.plant, plant.name):
        raise ValueError(f"policy file {path} was trained on the plant {made_for!r}, not on "
                         f"env.plant={env.plant!r}")
    obs_dim = int(spec.get("obs_dim", 4))
    n_action = len(spec.get("action_high", []))
    want_obs, want_action = plant.physics.outer_dim, len(plant.action_bounds(env)[1])
    if (obs_dim, n_action) != (want_obs, want_action):
        raise ValueError(f"policy file {path} maps {obs_dim} observation entries to {n_action} "
                         f"action entries; {plant.name} needs {want_obs} -> {want_action}")


def load_eval_policy(path: str | Path, device: str | torch.device = "cpu", env=None,
                     tanh: str = "torch"):
    """:func:`load_policy`, with every failure naming the file; with ``env`` (the plant's env
    config) also :func:`check_policy_fits`; ``tanh`` is the hidden layers' kernel of its
    deterministic action (:data:`~cascade_rl.config.common.TANH_KERNELS`; the evaluation
    commands' ``tanh`` setting).

    The returned policy writes only the deterministic ``"action"``, so the actor's log-prob
    (``return_log_prob``), which it would compute and drop at every step, is switched off: the
    actions are unchanged and a 99 × 100 sweep runs about 10 % faster.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a readable cascade_rl policy, or an unknown ``tanh``.
    """
    check_tanh(tanh)  # before the file is read
    try:
        policy = load_policy(path, device)
    except (FileNotFoundError, ValueError):
        raise
    except Exception as err:  # a policy file whose spec/weights do not build an actor
        raise ValueError(f"cannot build a policy from {path}: {err}") from err
    if env is not None:
        check_policy_fits(policy, path, env)
    for module in policy.modules():
        if hasattr(module, "return_log_prob"):
            module.return_log_prob = False
    policy.tanh = tanh
    return policy


class DeterministicPolicy(TensorDictModule):
    """Wraps a probabilistic actor: writes its deterministic action and nothing else.

    ``tanh`` (attribute, default ``"torch"``): the hidden layers' kernel
    (:mod:`cascade_rl.policy.deterministic`); with ``"sigmoid"`` the module computes, outside
    autograd, the very action :func:`~cascade_rl.policy.deterministic.deterministic_action` does
    on tensors, so the TensorDict path and the tensor path agree bit for bit either way."""

    def __init__(self, actor, tanh: str = "torch"):
        super().__init__(_ActorMean(actor), in_keys=["observation"], out_keys=["action"])
        self.tanh = tanh

    @property
    def actor(self):
        """The probabilistic actor it wraps."""
        return self.module.actor

    @property
    def tanh(self) -> str:
        return self.module.tanh

    @tanh.setter
    def tanh(self, kernel: str) -> None:
        self.module.tanh = check_tanh(kernel)


class _ActorMean(torch.nn.Module):
    def __init__(self, actor):
        super().__init__()
        self.actor = actor
        self.tanh = "torch"
        self._folded = (None, None)  # (key, act): the folded action of these weights

    def __getstate__(self) -> dict:  # pickled to a worker: without the cached closure
        return {**self.__dict__, "_folded": (None, None)}

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        if self.tanh != "torch" and not torch.is_grad_enabled():
            # the weights' storage and version: a load_state_dict or a move folds again
            key = (self.tanh, tuple((p.data_ptr(), p._version, p.device)
                                    for p in self.actor.parameters()))
            if self._folded[0] != key:
                self._folded = (key, deterministic_action(self.actor, self.tanh))
            if self._folded[1] is not None:
                return self._folded[1](observation)
        td = TensorDict({"observation": observation}, batch_size=observation.shape[:-1])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(td).get("action")
