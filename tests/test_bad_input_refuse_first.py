"""Refuse first, write nothing, and no link followed out of a run dir.

Every refusal happens before any training or rollout and leaves no run dir or record: a
deleted or emptied config node (``~confidence``, ``confidence={}``) like ``grid={}``; an
``output`` naming a folder (``sub/``); an empty ``policy=``; a ``curriculum.anchor`` of the
wrong length (the quadrotor's and the motor cart's); a ``--config-dir`` that is not a folder;
the main job's ``policy.pt`` or ``sweep.json`` a folder (before the training). A symlink planted
on the way to an output inside a run dir (``RUN/.hydra``, an output's folder) is refused with
one line, its target untouched; an output file that is a link is replaced when written.
"""

from __future__ import annotations

import pytest
from policy_helpers import SMALL, SMALL_TRAIN, save_test_policy

from cascade_rl import certify, main, sweep, train, transfer
from cascade_rl.cli import BadInput
from cascade_rl.config.settings import compose
from cascade_rl.io import atomic_write_text, links_below

COMMANDS = {"train": train.command, "transfer": transfer.command, "sweep": sweep.command,
            "certify": certify.command}


def _errors(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return save_test_policy(tmp_path_factory.mktemp("p") / "p.pt")


def _argv(name, policy, extra):
    base = SMALL_TRAIN if name == "train" else [f"policy={policy}", *SMALL]
    return [*base, *extra]


CASES = [
    ("sweep", ["~confidence"], "invalid override ~confidence: deleting the config node"),
    ("sweep", ["confidence={}"], "invalid config value confidence={}: an emptied config node"),
    ("transfer", ["~eval"], "invalid override ~eval"),
    ("certify", ["limits={}"], "invalid config value limits={}"),
    ("train", ["~algo"], "invalid override ~algo"),
    ("train", ["lagrangian=null"], "invalid config value lagrangian=null"),
    ("sweep", ["grid={}"], "invalid config value grid={}"),
    ("train", ["output=sub/"], "invalid config value output='sub/': allowed a file name"),
    ("sweep", ["output=out/"], "invalid config value output='out/'"),
    ("transfer", ["output=."], "invalid config value output='.'"),
    ("transfer", ["policy="], "invalid config value policy='': allowed a policy file"),
    ("train", ["curriculum.anchor=[1,2]"], "curriculum.anchor=[1.0, 2.0]: allowed 4 finite"),
    ("train", ["env=motor_cart", "curriculum.anchor=[1,2,3,4]"],
     "curriculum.anchor=[1.0, 2.0, 3.0, 4.0]: allowed 2 finite"),
    ("transfer", ["--config-dir", "/nonexistent"], "invalid value --config-dir=/nonexistent"),
    ("sweep", ["-m", "--config-dir=/nonexistent", "seed=1,2"], "--config-dir=/nonexistent"),
]


@pytest.mark.parametrize("name, extra, needle", CASES)
def test_a_refusal_comes_first_and_writes_nothing(name, extra, needle, policy, tmp_path,
                                                  capsys):
    run_dir = tmp_path / "run"
    argv = _argv(name, policy, extra)
    if name == "transfer" and "policy=" in extra:
        argv = [a for a in argv if a != f"policy={policy}"]
    key = "hydra.sweep.dir" if "-m" in extra else "hydra.run.dir"
    with pytest.raises(BadInput):
        COMMANDS[name].precheck([*argv, f"{key}={run_dir}"])
    errors = _errors(capsys)
    assert len(errors) == 1 and needle in errors[0], (needle, errors)
    assert not run_dir.exists()


def test_a_config_dir_is_composed_and_checked_before_hydra(policy, tmp_path, capsys):
    extra = tmp_path / "extra"
    extra.mkdir()
    with pytest.raises(BadInput):
        transfer.command.precheck([f"policy={policy}", "--config-dir", str(extra), "delta=7",
                                   f"hydra.run.dir={tmp_path / 'run'}"])
    assert "invalid config value delta=7.0" in _errors(capsys)[0]
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("folder", ["policy.pt", "sweep.json", "table.csv"])
def test_the_main_job_refuses_an_output_folder_before_the_training(folder, tmp_path, capsys,
                                                                    monkeypatch):
    from cascade_rl.training import run as train_run

    monkeypatch.setattr(train_run, "run", lambda *a, **k: pytest.fail("trained first"))
    results = tmp_path / "results"
    (results / folder).mkdir(parents=True)
    with pytest.raises(SystemExit) as exit_:
        main.main(["--results", str(results), *SMALL_TRAIN])
    assert exit_.value.code == 2
    errors = _errors(capsys)
    assert len(errors) == 1 and f"{results / folder} is a folder" in errors[0], errors
    assert sorted(p.name for p in results.iterdir()) == [folder]


def test_the_main_job_refuses_an_emptied_node(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main.main(["--results", str(tmp_path / "r"), *SMALL_TRAIN, "--sweep", "confidence={}"])
    assert "confidence={}" in _errors(capsys)[0]
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------- no followed link
def test_a_planted_hydra_link_is_refused_its_target_untouched(policy, tmp_path, capsys):
    run_dir, outside = tmp_path / "run", tmp_path / "outside"
    run_dir.mkdir()
    outside.mkdir()
    (run_dir / ".hydra").symlink_to(outside)
    with pytest.raises(BadInput):
        transfer.command.precheck([f"policy={policy}", *SMALL, f"hydra.run.dir={run_dir}"])
    line = _errors(capsys)[0]
    assert f"{run_dir / '.hydra'} is a symlink to {outside}" in line, line
    assert list(outside.iterdir()) == []
    code = transfer.command.run_from_config(compose("transfer", [f"policy={policy}", *SMALL]),
                                            run_dir)  # the same in the Hydra job
    assert code == 2 and list(outside.iterdir()) == []


@pytest.mark.parametrize("name, extra", [("sweep", ["output=sub/sweep.json"]),
                                         ("train", ["output=sub/policy.pt"]),
                                         ("train", ["logger=csv"])])
def test_a_link_on_the_way_to_any_output_is_refused(name, extra, policy, tmp_path, capsys):
    run_dir, outside = tmp_path / "run", tmp_path / "outside"
    run_dir.mkdir()
    outside.mkdir()
    (run_dir / ("csv" if "logger=csv" in extra else "sub")).symlink_to(outside)
    with pytest.raises(BadInput):
        COMMANDS[name].precheck([*_argv(name, policy, extra), f"hydra.run.dir={run_dir}"])
    assert "is a symlink to" in _errors(capsys)[0]
    assert list(outside.iterdir()) == []


def test_the_record_replaces_a_link_planted_after_the_checks(tmp_path):
    run_dir, outside = tmp_path / "run", tmp_path / "outside"
    run_dir.mkdir()
    outside.mkdir()
    (run_dir / ".hydra").symlink_to(outside)
    atomic_write_text("a: 1\n", run_dir / ".hydra" / "config.yaml", root=run_dir)
    assert not (run_dir / ".hydra").is_symlink() and list(outside.iterdir()) == []
    assert (run_dir / ".hydra" / "config.yaml").read_text() == "a: 1\n"
    assert links_below(run_dir, run_dir / ".hydra" / "config.yaml") == []


def test_an_output_file_that_is_a_link_is_replaced_its_target_untouched(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "sweep.json").symlink_to(target)
    atomic_write_text("{}", tmp_path / "run" / "sweep.json", root=tmp_path / "run")
    assert target.read_text() == "keep"
    assert not (tmp_path / "run" / "sweep.json").is_symlink()
