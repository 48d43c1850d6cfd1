"""A policy or checkpoint file is data: nothing is unpickled or imported from a file.

A plant named in a file (a policy's metadata, in the ``env.plant`` or the legacy ``env.name``
key, as ``package.module.Class`` or ``package.module:Class``; a checkpoint's or a sweep.json's
stored config) is compared as a string with the plant the config selects and never imported:
with a marker-writing module of that name beside the file and in the working directory (on
``sys.path``), ``transfer``, ``sweep``, ``certify``, ``train resume=true``, ``report`` and the
console scripts refuse the file in one line and the marker is never written (naming the stdlib
module ``this`` does not print the Zen). Hydra's ``--experimental-rerun`` (it unpickles its
file) is refused by every command in one line.

A file holding a pickled object whose ``__reduce__`` runs a shell command is refused with a
``ValueError`` naming the file, and the command never runs — in the library
(``load_checkpoint``, ``load_policy``, ``load_eval_policy``) and on every entry point that reads
one (``transfer``, ``sweep``, ``certify``: ``policy=``; ``train``: ``checkpoint=`` and
``resume=true``), each exiting 2 after one ``error:`` line. The project's own policy and
checkpoint files still load. A policy with non-finite weights, for another plant, or of other
observation/action sizes is refused at load, naming the file.
"""

from __future__ import annotations

import functools
import os
import pickle
import subprocess

import pytest
import torch
from cli_helpers import ENV, assert_one_error, run_many
from policy_helpers import save_test_policy, small_train_cfg

import cascade_rl
from cascade_rl.plants.motor_cart import MotorCartEnvConfig
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig
from cascade_rl.policy.file import (
    POLICY_FORMAT,
    load_checkpoint,
    load_eval_policy,
    load_policy,
    save_policy,
)
from cascade_rl.policy.network import make_actor

#: What a module named by a file would do if it were imported: write MARKER beside itself.
EVIL_MODULE = ("import pathlib\npathlib.Path(__file__).with_name('MARKER').write_text('ran')\n"
               "class EvilPlant:\n    pass\n")
#: Plant names a policy or checkpoint may carry: (key under config.env, value).
NAMED_PLANTS = [("plant", "evilplant.EvilPlant"), ("plant", "evilplant:EvilPlant"),
                ("name", "evilplant.EvilPlant"), ("plant", "this.Zen")]


class _RunsACommand:
    """Unpickling this runs ``touch MARKER`` (what a hostile policy file would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def hostile_files(folder):
    """Malicious files in ``folder``: a policy (torch.save), a raw pickle and a checkpoint.

    Returns:
        (marker path, {name: path})
    """
    marker = folder / "MARKER"
    evil = _RunsACommand(marker)
    files = {"policy": folder / "evil_policy.pt", "pickle": folder / "evil.pkl",
             "pickle2": folder / "evil2.pkl", "checkpoint": folder / "evil_checkpoint.pt"}
    torch.save({"format": POLICY_FORMAT, "spec": {}, "state_dict": {}, "meta": evil},
               files["policy"])
    for name, protocol in (("pickle", pickle.DEFAULT_PROTOCOL), ("pickle2", 2)):
        with open(files[name], "wb") as f:  # a plain pickle, not a torch zip file
            pickle.dump({"format": POLICY_FORMAT, "spec": evil}, f, protocol=protocol)
    torch.save({"iteration": 1, "actor": evil, "actor_opt": {}, "multiplier": {},
                "history": []}, files["checkpoint"])
    return marker, files


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("kind", ["policy", "pickle", "pickle2", "checkpoint"])
@pytest.mark.parametrize("loader", [load_checkpoint, load_policy, cascade_rl.load_policy,
                                    lambda p: load_eval_policy(p, env=QuadrotorEnvConfig())])
def test_a_pickled_object_is_refused_and_never_runs(tmp_path, kind, loader):
    marker, files = hostile_files(tmp_path)
    # torch's safe unpickler stops a protocol-4 plain pickle at its first FRAME opcode, before
    # the object: "cannot read"; everywhere else it meets the object and names it
    match = "cannot read checkpoint" if kind == "pickle" else "refusing to load .* GLOBAL"
    with pytest.raises(ValueError, match=match) as info:
        loader(files[kind])
    assert str(files[kind]) in str(info.value)
    assert not marker.exists(), "the pickled command ran"


@pytest.mark.slow
def test_every_entry_point_refuses_a_hostile_file_before_any_work(tmp_path):
    marker, files = hostile_files(tmp_path)
    bad = str(files["policy"])
    resume_dir = tmp_path / "resume_run"
    resume_dir.mkdir()
    (resume_dir / "checkpoint.pt").write_bytes(files["checkpoint"].read_bytes())
    small = ["env.max_steps=20", "eval.num_initial_states=4"]
    train = small + ["env.num_envs=4", "algo.iterations=1", "logger=none", "progress=false"]
    results = run_many({
        "transfer": ("cascade_rl.transfer", [f"policy={bad}", *small,
                                             f"hydra.run.dir={tmp_path / 'transfer'}"]),
        "sweep": ("cascade_rl.sweep", [f"policy={bad}", *small,
                                       f"hydra.run.dir={tmp_path / 'sweep'}"]),
        "certify": ("cascade_rl.certify", [f"policy={bad}", *small,
                                           f"hydra.run.dir={tmp_path / 'certify'}"]),
        "train_checkpoint": ("cascade_rl.train", [f"checkpoint={files['checkpoint']}", *train,
                                                  f"hydra.run.dir={tmp_path / 'train'}"]),
        "train_resume": ("cascade_rl.train", ["resume=true", *train,
                                              f"hydra.run.dir={resume_dir}"]),
    }, tmp_path, workers=3)
    for name, result in results.items():
        path = resume_dir / "checkpoint.pt" if name == "train_resume" else (
            files["checkpoint"] if name == "train_checkpoint" else bad)
        assert_one_error(result, "refusing to load", str(path))
    assert not marker.exists(), "the pickled command ran"
    for name in ("transfer", "sweep", "certify"):  # nothing written
        assert not list((tmp_path / name).glob("*.json")), name


def test_the_projects_own_files_still_load(tmp_path):
    from cascade_rl.training.trainer import PPOLagrangianTrainer

    policy = load_policy(save_test_policy(tmp_path / "policy.pt"))
    assert policy(torch.zeros(3, 4)).shape == (3, 2)
    cfg = small_train_cfg()
    trainer = PPOLagrangianTrainer(cfg, tmp_path / "run")
    path = trainer.save_checkpoint()
    state = load_checkpoint(path)
    assert state["iteration"] == 0 and "actor" in state
    again = PPOLagrangianTrainer(small_train_cfg(), tmp_path / "run")
    again.resume(path)  # same config: accepted
    trainer.save_policy(tmp_path / "trained.pt")
    assert load_eval_policy(tmp_path / "trained.pt", env=cfg.env).meta["config"]["seed"] == 0
    trainer.shutdown()
    again.shutdown()


# ------------------------------------------------------------------------- policy contents
def _weight_key(path):
    return next(k for k, v in torch.load(path)["state_dict"].items()
                if torch.is_floating_point(v) and v.ndim == 2)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_weights_are_refused_at_load(tmp_path, bad):
    path = save_test_policy(tmp_path / "policy.pt")
    data = torch.load(path)
    key = _weight_key(path)
    data["state_dict"][key][0, 0] = bad
    torch.save(data, path)
    with pytest.raises(ValueError, match="non-finite weights") as info:
        load_policy(path)
    assert str(path) in str(info.value) and key in str(info.value)


def _cart_policy(path, meta=None):
    spec = {"action_low": [-2.0], "action_high": [2.0], "obs_dim": 2, "obs_loc": [0.0, 0.0],
            "obs_scale": [1.0, 1.0]}
    save_policy(make_actor(**spec), path, spec=spec, meta=meta)
    return path


def test_a_policy_for_another_plant_is_refused_naming_both(tmp_path):
    path = _cart_policy(tmp_path / "cart.pt", meta={"config": {"env": {"plant": "motor_cart"}}})
    with pytest.raises(ValueError) as info:
        load_eval_policy(path, env=QuadrotorEnvConfig())
    msg = str(info.value)
    assert str(path) in msg and "'motor_cart'" in msg and "quadrotor" in msg
    load_eval_policy(path, env=MotorCartEnvConfig())  # its own plant: fine


def test_a_policy_of_other_sizes_is_refused_naming_both(tmp_path):
    cart = _cart_policy(tmp_path / "cart.pt")  # no meta: only the sizes tell
    with pytest.raises(ValueError, match=r"maps 2 observation entries to 1 .* needs 4 -> 2"):
        load_eval_policy(cart, env=QuadrotorEnvConfig())
    quad = save_test_policy(tmp_path / "quad.pt")
    with pytest.raises(ValueError, match=r"maps 4 observation entries to 2 .* needs 2 -> 1") as e:
        load_eval_policy(quad, env=MotorCartEnvConfig())
    assert str(quad) in str(e.value)


def test_a_policy_with_a_bad_spec_is_a_value_error(tmp_path):
    torch.save({"format": POLICY_FORMAT, "spec": {"bogus": 1}, "state_dict": {}},
               tmp_path / "spec.pt")
    with pytest.raises(ValueError, match="cannot build a policy from .*spec.pt"):
        load_policy(tmp_path / "spec.pt")
    path = save_test_policy(tmp_path / "policy.pt")
    data = torch.load(path)
    data["state_dict"] = {k: v[:1] for k, v in data["state_dict"].items()}  # wrong shapes
    torch.save(data, path)
    with pytest.raises(ValueError, match="cannot build a policy from"):
        cascade_rl.load_policy(path)
    (tmp_path / "not_torch.pt").write_text("hello")
    with pytest.raises(ValueError, match="cannot read checkpoint"):
        load_policy(tmp_path / "not_torch.pt")
    with pytest.raises(FileNotFoundError, match="is a directory"):
        load_policy(tmp_path)



# ------------------------------------------------------- a plant named in a file is data
@functools.cache
def _checkpoint_state() -> dict:
    """A fresh run's checkpoint state (built once)."""
    import tempfile

    from cascade_rl.training.trainer import PPOLagrangianTrainer

    with tempfile.TemporaryDirectory() as d:
        trainer = PPOLagrangianTrainer(small_train_cfg(), d)
        state = trainer.state_dict()
        trainer.shutdown()
    return state


def _files_naming(folder, key, plant):
    """In ``folder``: ``evilplant.py`` (writes MARKER when imported), a policy and a training
    checkpoint whose stored config names ``plant`` under ``env.<key>``, a sweep.json naming it.

    Returns:
        (marker, policy, run dir holding checkpoint.pt, sweep dir)
    """
    import copy
    import json

    (folder / "evilplant.py").write_text(EVIL_MODULE)
    policy = save_test_policy(folder / "named.pt")
    data = torch.load(policy, weights_only=True)
    data["meta"] = {"config": {"env": {key: plant}}}
    torch.save(data, policy)
    run_dir = folder / "run"
    state = copy.deepcopy(_checkpoint_state())
    state["config"]["env"] = {key: plant}
    run_dir.mkdir()
    torch.save(state, run_dir / "checkpoint.pt")
    sweep_dir = folder / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.json").write_text(json.dumps({
        "settings": {"plant": plant, "env": {key: plant}, "gain_names": ["omega_n", "zeta"]},
        "grid": [{"omega_n": 2.0, "zeta": 0.5, "failure_probability": 0.0}]}))
    return folder / "MARKER", policy, run_dir, sweep_dir


@pytest.mark.parametrize("key, plant", NAMED_PLANTS)
def test_a_plant_named_in_a_file_is_compared_never_imported(tmp_path, monkeypatch, capsys,
                                                             key, plant):
    from policy_helpers import SMALL, SMALL_TRAIN

    from cascade_rl import certify, sweep, train, transfer
    from cascade_rl.config.settings import compose
    from cascade_rl.reporting.table import collect

    marker, policy, run_dir, sweep_dir = _files_naming(tmp_path, key, plant)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for command in (transfer.command, sweep.command, certify.command):
        argv = [f"policy={policy}", *SMALL, "grid.omega_n=[2]", "grid.zeta=[0.5]"][
            : 3 if command is not sweep.command else 5]
        out = tmp_path / "out" / command.name
        code = command.run_from_config(compose(command.name, argv), out)
        assert code == 2 and f"trained on the plant {plant!r}" in command.last_error
        assert not out.exists()
    code = train.command.run_from_config(compose("train", [*SMALL_TRAIN, "resume=true"]),
                                         run_dir)
    assert code == 2 and f"env.{key}" in train.command.last_error
    assert len(collect(sweep_dir).rows) == 1  # a report reads no plant code at all
    assert not marker.exists(), "a module named by a file was imported"
    assert "Beautiful is better than ugly" not in capsys.readouterr().out


def test_the_selected_plant_matches_its_other_spellings_without_importing(tmp_path):
    from cascade_rl.plants import same_plant

    path = save_test_policy(tmp_path / "p.pt")
    for name in ("quadrotor", "cascade_rl.plants.quadrotor.QuadrotorPlant",
                 "cascade_rl.plants.quadrotor:QuadrotorPlant"):
        data = torch.load(path, weights_only=True)
        data["meta"] = {"config": {"env": {"plant": name}}}
        torch.save(data, tmp_path / "q.pt")
        load_eval_policy(tmp_path / "q.pt", env=QuadrotorEnvConfig())
        assert same_plant(name, "quadrotor")
    assert not same_plant("evilplant.EvilPlant", "quadrotor", "quadrotor")
    assert not same_plant(["quadrotor"], "quadrotor")  # not a string: another plant


@pytest.mark.slow
def test_every_command_and_console_script_runs_no_code_named_by_a_file(tmp_path):
    import shutil
    import sys
    from pathlib import Path

    marker, policy, run_dir, sweep_dir = _files_naming(tmp_path, "plant", "evilplant.EvilPlant")
    small = ["env.max_steps=20", "eval.num_initial_states=4"]
    train = [*small, "env.num_envs=4", "algo.iterations=1", "logger=none", "progress=false"]
    cases = {
        "transfer": ("cascade_rl.transfer", [f"policy={policy}", *small,
                                             f"hydra.run.dir={tmp_path / 't'}"]),
        "sweep": ("cascade_rl.sweep", [f"policy={policy}", *small,
                                       f"hydra.run.dir={tmp_path / 's'}"]),
        "certify": ("cascade_rl.certify", [f"policy={policy}", *small,
                                           f"hydra.run.dir={tmp_path / 'c'}"]),
        "train_resume": ("cascade_rl.train", ["resume=true", *train, f"hydra.run.dir={run_dir}"]),
    }
    results = run_many(cases, tmp_path, workers=3)  # cwd: beside evilplant.py
    for result in results.values():
        assert_one_error(result, "evilplant.EvilPlant")
    bin_dir = Path(sys.executable).parent
    for script, args in (("cascade-transfer", cases["transfer"][1]),
                         ("cascade-sweep", cases["sweep"][1]),
                         ("cascade-train", cases["train_resume"][1])):
        exe = shutil.which(script, path=str(bin_dir))
        assert exe is not None, f"{script} is not installed in {bin_dir} (`make venv` installs it)"
        proc = subprocess.run([exe, *args], cwd=tmp_path, env=ENV, capture_output=True,
                              text=True, timeout=240)
        assert proc.returncode == 2 and "evilplant.EvilPlant" in proc.stderr, proc.stderr
    exe = shutil.which("cascade-report", path=str(bin_dir))
    proc = subprocess.run([exe, str(sweep_dir)], cwd=tmp_path, env=ENV, capture_output=True,
                          text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    assert not marker.exists(), "a module named by a file was imported"


@pytest.mark.parametrize("flag", [["--experimental-rerun", "evil.pickle"],
                                  ["--experimental-rerun=evil.pickle"]])
def test_a_flag_that_unpickles_is_refused_by_every_command(tmp_path, flag, capsys):
    from cascade_rl import certify, sweep, train, transfer
    from cascade_rl.cli import BadInput

    with open(tmp_path / "evil.pickle", "wb") as f:
        pickle.dump(_RunsACommand(tmp_path / "MARKER"), f)
    for command in (train.command, transfer.command, sweep.command, certify.command):
        with pytest.raises(BadInput):
            command.precheck(flag)
        errors = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1 and "--experimental-rerun is refused" in errors[0], errors
    assert not (tmp_path / "MARKER").exists()


@pytest.mark.slow
def test_experimental_rerun_never_unpickles(tmp_path):
    with open(tmp_path / "evil.pickle", "wb") as f:
        pickle.dump(_RunsACommand(tmp_path / "MARKER"), f)
    results = run_many({name: (f"cascade_rl.{name}", ["--experimental-rerun", "evil.pickle"])
                        for name in ("transfer", "train")}, tmp_path, workers=2)
    for result in results.values():
        assert_one_error(result, "--experimental-rerun is refused")
    assert not (tmp_path / "MARKER").exists(), "the pickle ran"
