"""Bad command lines: one ``error:`` line naming the key and the value, exit code 2, before any
work and without writing anything (no run dir, no ``.hydra/`` record, no result file).

The command-line cases run as ``python -m cascade_rl.<cmd>`` subprocesses, a few at once (module
fixtures, slow tier); the same checks are repeated in process (``Command.precheck``,
``run_from_config``, ``main``). Covered: bad values, unknown keys, every value of a multirun,
a multirun's inputs, the jobs a multirun still loses (listed at the end, and by the report),
run dirs and outputs that cannot be written (under a file, a dangling symlink, a folder in the
way), an empty gain grid, ``algo.reward_scale`` out of range, a negative seed, CUDA without
CUDA.
"""

from __future__ import annotations

import pytest
import torch
from cli_helpers import assert_one_error, run_many
from policy_helpers import SMALL, SMALL_TRAIN, save_test_policy

from cascade_rl import certify, sweep, train, transfer
from cascade_rl.cli import BadInput
from cascade_rl.config.settings import compose

COMMANDS = {"train": train.command, "transfer": transfer.command, "sweep": sweep.command,
            "certify": certify.command}


def _errors(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]


def _refused_by_precheck(name: str, argv: list[str], capsys) -> str:
    """``python -m cascade_rl.<name> ARGV``'s check before Hydra starts: one error line."""
    with pytest.raises(BadInput):
        COMMANDS[name].precheck(argv)
    errors = _errors(capsys)
    assert len(errors) == 1, errors
    return errors[0]


def _refused_by_body(name: str, overrides: list[str], run_dir, capsys) -> str:
    """What the command does in its Hydra job: exit code 2 and one error line."""
    code = COMMANDS[name].run_from_config(compose(name, overrides), run_dir)
    errors = _errors(capsys)
    assert code == 2 and len(errors) == 1, (code, errors)
    return errors[0]


#: The "failed_jobs" multirun's job dirs (conf/transfer.yaml's ``hydra.sweep.subdir``).
JOB_DIRS = [f"{j}_omega_n={w}_zeta=0.7" for j, w in enumerate((2, 4, 6))]


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """The cases that need a real process (Hydra's multirun, its run dir), run once,
    concurrently: name -> Result; and their folder, the good policy, a regular file."""
    root = tmp_path_factory.mktemp("cli")
    good = save_test_policy(root / "good.pt")
    a_file = root / "a_file"
    a_file.write_text("not a folder")
    cases = {
        "multirun_bad_value": ("cascade_rl.transfer", [
            "-m", f"policy={good}", *SMALL, "inner_loop.omega_n=2,0",
            f"hydra.sweep.dir={root / 'm_bad'}"]),
        "multirun_missing_policy": ("cascade_rl.transfer", [
            "-m", f"policy=/nope.pt,{good},/nope2.pt", *SMALL,
            f"hydra.sweep.dir={root / 'm_missing'}"]),
        "failed_jobs": ("cascade_rl.transfer", [
            "-m", f"policy={good}", "inner_loop.omega_n=2,4,6", *SMALL,
            f"hydra.sweep.dir={root / 'm_failed'}"]),
        "run_dir_under_a_file": ("cascade_rl.train", [*SMALL_TRAIN,
                                                      f"hydra.run.dir={a_file / 'x'}"]),
        "run_dir_dangling": ("cascade_rl.train", [*SMALL_TRAIN,
                                                  f"hydra.run.dir={root / 'dangling'}"]),
    }
    for job in (0, 2):  # a folder where these jobs' transfer.json goes: known only in the job
        (root / "m_failed" / JOB_DIRS[job] / "transfer.json").mkdir(parents=True)
    (root / "dangling").symlink_to(root / "nowhere")
    return run_many(cases, root, workers=3), root, good, a_file


# --------------------------------------------------------------------------------- the CLI
@pytest.mark.slow
def test_every_multirun_value_and_input_is_checked_before_any_job(cli):
    results, root, *_ = cli
    assert_one_error(results["multirun_bad_value"], "inner_loop.omega_n=0.0", "allowed")
    assert not (root / "m_bad").exists(), "no sweep dir for a refused multirun"
    assert_one_error(results["multirun_missing_policy"], "checkpoint not found: /nope.pt")
    assert not (root / "m_missing").exists(), "no sweep dir for a refused multirun"


@pytest.mark.parametrize("name", COMMANDS)
@pytest.mark.parametrize("typo, hint", [
    ("inner_loop.omgea_n=3", "unknown config key inner_loop.omgea_n (did you mean "
                             "inner_loop.omega_n?)"),
    ("+inner_loop.omgea_n=3", "unknown config key inner_loop.omgea_n (did you mean "
                              "inner_loop.omega_n?)"),
    ("+eval.sed=3", "unknown config key eval.sed (did you mean eval.seed?)"),
    ("+x=1", "unknown config key x"),
])
def test_unknown_keys_are_refused_by_every_command(name, typo, hint, capsys):
    assert hint in _refused_by_precheck(name, [typo], capsys)


def test_make_run_refuses_a_typo_before_any_work(tmp_path, capsys):
    from cascade_rl.main import main

    with pytest.raises(SystemExit) as info:
        main(["--results", str(tmp_path / "R"), "env.num_envz=3"])
    errors = _errors(capsys)
    assert info.value.code == 2 and len(errors) == 1, errors
    assert "env.num_envz" in errors[0] and "did you mean env.num_envs" in errors[0]
    assert not (tmp_path / "R").exists(), "nothing before the check"


def test_make_run_refuses_a_sweep_of_another_plant(tmp_path, capsys):
    from cascade_rl.main import main

    with pytest.raises(SystemExit) as info:
        main(["--results", str(tmp_path / "R"), "env=motor_cart"])
    errors = _errors(capsys)
    assert info.value.code == 2 and len(errors) == 1, errors
    assert "--sweep env.plant='quadrotor'" in errors[0] and "--sweep env=motor_cart" in errors[0]
    assert not (tmp_path / "R").exists()


@pytest.mark.slow
def test_a_multirun_lists_every_failed_job_and_the_report_says_why(cli, capsys):
    from cascade_rl import report

    results, root, *_ = cli
    res = results["failed_jobs"]
    assert res.returncode == 2, res.explain()
    assert "error: 2 of 3 jobs failed:" in res.errors, res.explain()
    job_lines = [ln for ln in res.errors if ln.startswith("error: job ")]
    assert len(job_lines) == 2, res.explain()
    assert job_lines[0].startswith("error: job 0 (") and "inner_loop.omega_n=2" in job_lines[0]
    assert job_lines[1].startswith("error: job 2 (") and "inner_loop.omega_n=6" in job_lines[1]
    for job, line in zip((0, 2), job_lines):
        assert str(root / "m_failed" / JOB_DIRS[job] / "transfer.json") in line
        assert "is a folder" in line
    assert "Traceback" not in res.stderr
    assert (root / "m_failed" / JOB_DIRS[1] / "transfer.json").is_file()
    for job in range(3):  # every job has its record (the report reads the asked-for pairs)
        assert (root / "m_failed" / JOB_DIRS[job] / ".hydra" / "config.yaml").is_file()
    capsys.readouterr()
    assert report.main([str(root / "m_failed")]) == 0
    out = capsys.readouterr()
    warnings = [ln for ln in (out.out + out.err).splitlines() if ln.startswith("warning: job")]
    assert len(warnings) == 2, warnings
    assert "job 0 failed" in warnings[0] and "is a folder" in warnings[0]
    assert "job 2 failed" in warnings[1] and "is a folder" in warnings[1]
    assert "missing gain pairs (2)" in out.out


# --------------------------------------------------------------------- the smaller cases
def test_a_grid_too_large_is_refused_before_any_work_with_the_estimate(capsys):
    line = _refused_by_precheck("sweep", ["eval.num_initial_states=1000000"], capsys)
    assert "eval.num_initial_states=1000000" in line and "29.8 GiB" in line


def test_a_bad_curriculum_anchor_is_one_line(tmp_path, capsys):
    line = _refused_by_body("train", [*SMALL_TRAIN, "curriculum.anchor=[1,2]"], tmp_path,
                            capsys)
    assert "curriculum.anchor=[1.0, 2.0]" in line and "4 finite numbers" in line
    assert not (tmp_path / "checkpoint.pt").exists()


@pytest.mark.slow
def test_an_unwritable_output_is_refused_before_any_work(cli, tmp_path, capsys):
    results, root, _, a_file = cli
    assert_one_error(results["run_dir_under_a_file"], "hydra.run.dir", str(a_file / "x"),
                     "is a file, not a folder")
    assert_one_error(results["run_dir_dangling"], "hydra.run.dir", "is a dangling symlink")
    assert not (root / "nowhere").exists()
    for name in COMMANDS:  # Hydra's run dir: checked before Hydra makes it
        line = _refused_by_precheck(name, [f"hydra.run.dir={a_file / 'y'}"], capsys)
        assert "hydra.run.dir" in line and str(a_file) in line
    line = _refused_by_precheck("transfer", ["-m", "inner_loop.omega_n=2,3",
                                             f"hydra.sweep.dir={a_file / 'm'}"], capsys)
    assert "hydra.sweep.dir" in line
    line = _refused_by_body("train", [*SMALL_TRAIN, f"output={a_file / 'policy.pt'}"],
                            tmp_path / "run", capsys)
    assert "output=" in line and str(a_file / "policy.pt") in line
    assert not (tmp_path / "run" / "checkpoint.pt").exists(), "refused before the training"
    line = _refused_by_body("certify", [f"policy={root / 'good.pt'}", *SMALL,
                                        f"table={a_file / 't.csv'}"], tmp_path / "c", capsys)
    assert "table=" in line


def test_make_run_refuses_an_unwritable_results_dir(tmp_path, capsys):
    from cascade_rl.main import main

    (tmp_path / "f").write_text("x")
    with pytest.raises(SystemExit) as info:
        main(["--results", str(tmp_path / "f" / "r"), *SMALL_TRAIN])
    errors = _errors(capsys)
    assert info.value.code == 2 and len(errors) == 1, errors
    assert "--results" in errors[0] and str(tmp_path / "f") in errors[0]


def test_a_negative_seed_is_a_config_error(capsys):
    assert "invalid config value seed=-1" in _refused_by_precheck("train", ["seed=-1"], capsys)
    for name in COMMANDS:
        line = _refused_by_precheck(name, ["eval.seed=-1"], capsys)
        assert "invalid config value eval.seed=-1" in line, name


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_cuda_is_blamed_on_device(tmp_path, capsys):
    for name in COMMANDS:
        for device in ("cuda", "cuda:0"):
            line = _refused_by_precheck(name, [f"device={device}"], capsys)
            assert f"invalid config value device='{device}'" in line, line
            assert "CUDA is not available" in line and "policy" not in line
    good = save_test_policy(tmp_path / "good.pt")
    line = _refused_by_body("transfer", [f"policy={good}", "device=cuda"], tmp_path, capsys)
    assert "device='cuda'" in line and str(good) not in line




@pytest.mark.parametrize("name, argv, key", [
    ("sweep", ["grid={}"], "grid={}"),
    ("sweep", ["grid=[]"], "grid=[]"),
    ("certify", ["gains={ }"], "gains={ }"),
    ("train", ["safety.gains={}"], "safety.gains={}"),
])
def test_an_empty_gain_grid_is_refused(name, argv, key, capsys):
    line = _refused_by_precheck(name, argv, capsys)
    assert f"invalid config value {key}" in line and "an empty grid" in line


def test_make_run_refuses_an_empty_sweep_grid(tmp_path, capsys):
    from cascade_rl.main import main

    with pytest.raises(SystemExit) as info:
        main(["--results", str(tmp_path / "R"), "--sweep", "grid={}"])
    errors = _errors(capsys)
    assert info.value.code == 2 and len(errors) == 1 and "grid={}" in errors[0], errors
    assert not (tmp_path / "R").exists()


@pytest.mark.parametrize("value", ["1e38", "1001", "nan"])
def test_an_absurd_reward_scale_is_refused(value, capsys):
    line = _refused_by_precheck("train", [f"algo.reward_scale={value}"], capsys)
    assert "algo.reward_scale" in line and "1000" in line


@pytest.mark.parametrize("name", COMMANDS)
def test_a_refused_command_creates_no_run_dir(name, tmp_path, capsys):
    run_dir = tmp_path / "run"
    line = _refused_by_precheck(name, ["eval.seed=-1", f"hydra.run.dir={run_dir}"], capsys)
    assert "eval.seed=-1" in line
    code = COMMANDS[name].run_from_config(compose(name, ["eval.seed=-1"]), run_dir)
    assert code == 2 and not run_dir.exists()


@pytest.mark.parametrize("name, overrides, what", [
    ("train", [*SMALL_TRAIN], "checkpoint.pt"),
    ("train", [*SMALL_TRAIN], "metrics.json"),
    ("train", [*SMALL_TRAIN], "policy.pt"),
    ("transfer", SMALL, "transfer.json"),
    ("sweep", [*SMALL, "grid.omega_n=[2]", "grid.zeta=[0.5]"], "sweep.json"),
    ("sweep", [*SMALL, "grid.omega_n=[2]", "grid.zeta=[0.5]", "report=true"],
     "failure_heatmap.png"),
    ("certify", SMALL, "certify.csv"),
])
def test_an_output_that_is_a_folder_is_refused_before_any_work(name, overrides, what, tmp_path,
                                                                capsys):
    run_dir = tmp_path / "run"
    (run_dir / what).mkdir(parents=True)
    policy = [] if name == "train" else [f"policy={save_test_policy(tmp_path / 'p.pt')}"]
    line = _refused_by_body(name, [*policy, *overrides], run_dir, capsys)
    assert str(run_dir / what) in line and "is a folder" in line
    assert sorted(p.name for p in run_dir.iterdir()) == [what], "nothing written"
    line = _refused_by_precheck(name, [*policy, *overrides, f"hydra.run.dir={run_dir}"], capsys)
    assert str(run_dir / what) in line


@pytest.mark.slow
def test_a_busy_run_dir_is_refused_before_its_record_is_touched(tmp_path, capsys):
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text("seed: 0\n")
    hold = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\nfrom cascade_rl.training.run_lock import RunLock\n"
        "RunLock(sys.argv[1]).acquire()\nprint('held', flush=True)\ntime.sleep(60)\n"),
        str(run_dir)], stdout=subprocess.PIPE, text=True)
    try:
        assert hold.stdout.readline().strip() == "held"
        for name in COMMANDS:
            policy = [] if name == "train" else [f"policy={save_test_policy(tmp_path / 'p.pt')}"]
            argv = [*policy, *(SMALL_TRAIN if name == "train" else SMALL), "seed=7"
                    if name == "train" else "eval.seed=7"]
            line = _refused_by_precheck(name, [*argv, f"hydra.run.dir={run_dir}"], capsys)
            assert "in use by process" in line and str(hold.pid) in line
            line = _refused_by_body(name, argv, run_dir, capsys)
            assert "in use by process" in line
        assert (run_dir / ".hydra" / "config.yaml").read_text() == "seed: 0\n"
        assert sorted(p.name for p in run_dir.iterdir()) == [".hydra", ".lock"]
    finally:
        hold.kill()
        hold.wait()


# ------------------------------------------------- every command as a user meets it (slow)
#: case -> (command-line arguments after ``python -m``; ``{out}`` is the case's output dir,
#: strings the one error line must contain)
CASES = {
    "train": (["cascade_rl.train", "algo.lr=-1", "hydra.run.dir={out}"],
              ["algo.lr=-1"]),
    "train_unknown_key": (["cascade_rl.train", "+inner_loop.omgea_n=3", "hydra.run.dir={out}"],
                          ["inner_loop.omgea_n"]),
    "train_reward_scale": (["cascade_rl.train", "algo.reward_scale=1e38", "hydra.run.dir={out}"],
                           ["algo.reward_scale=1e+38"]),
    "train_hidden": (["cascade_rl.train", "actor.hidden=[100000,100000]",
                      "hydra.run.dir={out}"], ["actor.hidden=[100000, 100000]", "GiB"]),
    "train_envs": (["cascade_rl.train", "env.num_envs=1000000", "env.max_steps=100000",
                    "hydra.run.dir={out}"],
                   ["limits.max_episodes", "env.num_envs", "4e+08 episodes"]),
    "transfer": (["cascade_rl.transfer", "policy=/no/such/policy.pt", "inner_loop.omega_n=-1",
                  "hydra.run.dir={out}"], ["inner_loop.omega_n=-1"]),
    "transfer_missing_policy": (["cascade_rl.transfer", "policy=/no/such/policy.pt",
                                 "hydra.run.dir={out}"], ["/no/such/policy.pt"]),
    "transfer_multirun": (["cascade_rl.transfer", "-m", "inner_loop.omega_n=6,-2",
                           "hydra.sweep.dir={out}"], ["inner_loop.omega_n=-2"]),
    "sweep": (["cascade_rl.sweep", "grid.zeta=[0.5,-1]", "hydra.run.dir={out}"],
              ["grid.zeta=-1"]),
    "sweep_empty_grid": (["cascade_rl.sweep", "grid={}", "hydra.run.dir={out}"], ["grid={}"]),
    "certify": (["cascade_rl.certify", "target_delta=1.5", "hydra.run.dir={out}"],
                ["target_delta=1.5"]),
    "main": (["cascade_rl.main", "--results", "{out}", "algo.lr=-1"], ["algo.lr=-1"]),
    "report": (["cascade_rl.report", "/no/such/dir", "--output", "{out}"], ["/no/such/dir"]),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict:
    """case -> (its Result, its output dir), run a few at once."""
    base = tmp_path_factory.mktemp("cases")
    outs = {case: base / case / "run" for case in CASES}
    cases = {case: (args[0], [a.replace("{out}", str(outs[case])) for a in args[1:]])
             for case, (args, _) in CASES.items()}
    done = run_many(cases, base, workers=3)
    return {case: (done[case], outs[case]) for case in CASES}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_error_line_and_exit_2(case, results):
    res, out = results[case]
    line = assert_one_error(res, *CASES[case][1])
    assert res.stderr.splitlines() == [line], res.explain()  # that line and nothing else
    # nothing written: neither the run dir (a .hydra/ record included) nor any result file
    assert not out.exists(), sorted(out.rglob("*"))


def _fill_the_disk(monkeypatch) -> None:
    """Every atomic write's ``fsync`` fails as on a full disk (``ENOSPC``)."""
    import errno

    import cascade_rl.io

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(cascade_rl.io.os, "fsync", full)


@pytest.mark.parametrize("name, out", [("sweep", "sweep.json"), ("transfer", "transfer.json")])
def test_a_full_disk_is_one_line_naming_the_file_and_the_old_result_stays(
        name, out, tmp_path, monkeypatch, capsys):
    import os

    good = save_test_policy(tmp_path / "p.pt")
    overrides = [f"policy={good}", *SMALL, "grid.omega_n=[2,6]", "grid.zeta=[0.5]"][
        : None if name == "sweep" else -2]
    run_dir = tmp_path / "run"
    assert COMMANDS[name].run_from_config(compose(name, overrides), run_dir) == 0
    before = (run_dir / out).read_bytes()
    capsys.readouterr()

    _fill_the_disk(monkeypatch)
    line = _refused_by_body(name, overrides, run_dir, capsys)
    monkeypatch.undo()
    assert "No space left on device" in line and "ENOSPC" in line, line
    assert str(run_dir) in line, line
    assert (run_dir / out).read_bytes() == before  # the previous result intact
    assert not [p for p in os.listdir(run_dir) if p.endswith(".tmp")]  # no temporary file left


def test_a_full_disk_in_make_run_is_one_line(tmp_path, monkeypatch, capsys):
    from cascade_rl.main import main

    _fill_the_disk(monkeypatch)
    with pytest.raises(SystemExit) as stop:
        main(["--results", str(tmp_path / "r"), *SMALL_TRAIN, "--sweep", "grid.omega_n=[2]",
              "--sweep", "grid.zeta=[0.5]"])
    errors = _errors(capsys)
    assert stop.value.code == 2 and len(errors) == 1, errors
    assert "No space left on device" in errors[0] and "ENOSPC" in errors[0]
    assert str(tmp_path / "r") in errors[0]  # the file it could not write
