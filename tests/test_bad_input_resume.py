"""Corrupt checkpoints on ``resume=true`` and degenerate policy files are refused at load.

A checkpoint with NaN/inf actor weights, a NaN multiplier, an ``iteration`` that is a string,
negative or a bool, a ``frames`` that is a float, a ``history`` that is not a list or weights
that are not a state dict is refused by ``load_resume_state`` with a ``ValueError`` naming the
file and the key, and by ``train resume=true`` in one line before any training (the run dir is
left as it was). A policy whose observation scale is 0 (or tiny) or whose weights are absurd
(3e38) is refused by ``load_policy`` naming the tensor.
"""

from __future__ import annotations

import copy

import pytest
import torch
from policy_helpers import SMALL_TRAIN, save_test_policy, small_train_cfg

from cascade_rl import train
from cascade_rl.config.settings import compose
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig
from cascade_rl.policy.file import load_eval_policy, load_policy
from cascade_rl.training.checkpoint import load_resume_state
from cascade_rl.training.trainer import PPOLagrangianTrainer


@pytest.fixture(scope="module")
def state():
    """A fresh run's checkpoint state (its config: :func:`small_train_cfg`'s)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        trainer = PPOLagrangianTrainer(small_train_cfg(), d)
        out = trainer.state_dict()
        trainer.shutdown()
    return out


def _first_weight(sd: dict) -> str:
    return next(k for k, v in sd.items() if torch.is_floating_point(v) and v.ndim == 2)


def _nan_actor(s):
    s["actor"][_first_weight(s["actor"])][0, 0] = float("nan")


def _inf_critic(s):
    s["critic"][_first_weight(s["critic"])][0, 0] = float("inf")


def _nan_multiplier(s):
    s["multiplier"]["multiplier"].fill_(float("nan"))


def _nan_moment(s):
    moments = s["actor_opt"]["state"]
    if not moments:  # a fresh optimiser has no moments yet: give it one
        s["actor_opt"]["state"] = {0: {"exp_avg": torch.tensor([float("nan")])}}
    else:
        next(iter(moments.values()))["exp_avg"].fill_(float("nan"))


CORRUPT = {
    "nan actor weight": (_nan_actor, "non-finite values (NaN or inf) in actor."),
    "inf critic weight": (_inf_critic, "non-finite values (NaN or inf) in critic."),
    "nan multiplier": (_nan_multiplier, "in multiplier.multiplier"),
    "nan optimiser moment": (_nan_moment, "in actor_opt."),
    "string iteration": (lambda s: s.__setitem__("iteration", "5"), "iteration='5'"),
    "negative iteration": (lambda s: s.__setitem__("iteration", -3), "iteration=-3"),
    "bool iteration": (lambda s: s.__setitem__("iteration", True), "iteration=True"),
    "float frames": (lambda s: s.__setitem__("frames", 1.5), "frames=1.5"),
    "history not a list": (lambda s: s.__setitem__("history", {"a": 1}), "history={'a': 1}"),
    "actor not a state dict": (lambda s: s.__setitem__("actor", [1, 2]), "actor=[1, 2]"),
    "string trained_at": (lambda s: s.__setitem__("trained_at", "x"), "trained_at='x'"),
    "config not a mapping": (lambda s: s.__setitem__("config", 3), "config is a int"),
    "not a mapping": (lambda s: None, "not a training checkpoint"),
}


@pytest.mark.parametrize("case", CORRUPT)
def test_a_corrupt_checkpoint_is_refused_naming_the_key(state, tmp_path, case):
    corrupt, message = CORRUPT[case]
    bad = copy.deepcopy(state)
    corrupt(bad)
    path = tmp_path / "checkpoint.pt"
    torch.save([bad] if case == "not a mapping" else bad, path)
    with pytest.raises(ValueError) as info:
        load_resume_state(path)
    assert str(path) in str(info.value) and message in str(info.value), str(info.value)


@pytest.mark.parametrize("case", ["nan actor weight", "nan multiplier", "string iteration",
                                  "negative iteration"])
def test_resume_on_a_corrupt_checkpoint_is_one_line_before_any_training(state, tmp_path,
                                                                        capsys, case):
    corrupt, message = CORRUPT[case]
    bad = copy.deepcopy(state)
    corrupt(bad)
    torch.save(bad, tmp_path / "checkpoint.pt")
    before = (tmp_path / "checkpoint.pt").read_bytes()
    code = train.run_from_config(compose("train", [*SMALL_TRAIN, "resume=true"]), tmp_path)
    errors = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert code == 2 and len(errors) == 1 and message in errors[0], errors
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"], "nothing written"
    assert (tmp_path / "checkpoint.pt").read_bytes() == before


def test_a_sound_checkpoint_still_resumes(state, tmp_path):
    torch.save(state, tmp_path / "checkpoint.pt")
    assert load_resume_state(tmp_path / "checkpoint.pt")["iteration"] == 0
    trainer = PPOLagrangianTrainer(small_train_cfg(), tmp_path)
    trainer.resume(tmp_path / "checkpoint.pt")
    trainer.shutdown()


def _scale_key(sd: dict) -> str:
    return next(k for k in sd if k.endswith(".scale"))


@pytest.mark.parametrize("break_it, message", [
    (lambda sd: sd[_scale_key(sd)].fill_(0.0), "observation scale 0"),
    (lambda sd: sd[_scale_key(sd)].fill_(1e-9), "observation scale 1e-09"),
    (lambda sd: sd[_first_weight(sd)].fill_(3e38), "a weight of magnitude 3e+38"),
    (lambda sd: sd[_first_weight(sd)].fill_(-1e7), "a weight of magnitude 1e+07"),
])
def test_a_degenerate_policy_is_refused_naming_the_tensor(tmp_path, break_it, message):
    path = save_test_policy(tmp_path / "policy.pt")
    data = torch.load(path, weights_only=True)
    break_it(data["state_dict"])
    torch.save(data, path)
    for load in (load_policy, lambda p: load_eval_policy(p, env=QuadrotorEnvConfig())):
        with pytest.raises(ValueError) as info:
            load(path)
        assert str(path) in str(info.value) and message in str(info.value), str(info.value)


def test_a_policy_spec_with_a_zero_scale_is_refused(tmp_path):
    path = save_test_policy(tmp_path / "policy.pt")
    data = torch.load(path, weights_only=True)
    data["spec"]["obs_scale"] = [0.0, 1.0, 1.0, 1.0]
    torch.save(data, path)
    with pytest.raises(ValueError, match="scale must be > 0"):
        load_policy(path)
