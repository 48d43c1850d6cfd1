"""Every bad input gets one ``error:`` line naming it and exit code 2, before any work
(issue 12, items 4, 5, 6 and 7 and the smaller cases).

The command-line cases run as ``python -m cascade_rl.<cmd>`` subprocesses, a few at once (a
module fixture); the same checks are repeated in process (``Command.precheck``, ``main``) for
the other entry points. The env gaps and the gain grid are tested in process.
"""

from __future__ import annotations

import pytest
import torch
from cli_helpers import assert_one_error, run_many, tiny_sweep_doc
from policy_helpers import SMALL, SMALL_TRAIN, save_test_policy
from tensordict import TensorDict

from cascade_rl import certify, sweep, train, transfer
from cascade_rl.cli import BadInput
from cascade_rl.config.settings import compose
from cascade_rl.plants import motor_cart, quadrotor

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
        "failed_jobs": ("cascade_rl.transfer", [
            "-m", f"policy=/nope.pt,{good},/nope2.pt", *SMALL,
            f"hydra.sweep.dir={root / 'm_failed'}"]),
        "run_dir_under_a_file": ("cascade_rl.train", [*SMALL_TRAIN,
                                                      f"hydra.run.dir={a_file / 'x'}"]),
    }
    return run_many(cases, root, workers=3), root, good, a_file


# ------------------------------------------------------------------------ item 4: the CLI
def test_every_multirun_value_is_checked_before_any_job(cli):
    results, root, *_ = cli
    assert_one_error(results["multirun_bad_value"], "inner_loop.omega_n=0.0", "allowed")
    assert not (root / "m_bad").exists(), "no sweep dir for a refused multirun"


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


def test_a_multirun_lists_every_failed_job_and_the_report_says_why(cli, capsys):
    from cascade_rl import report

    results, root, *_ = cli
    res = results["failed_jobs"]
    assert res.returncode == 2, res.explain()
    assert "error: 2 of 3 jobs failed:" in res.errors, res.explain()
    job_lines = [ln for ln in res.errors if ln.startswith("error: job ")]
    assert len(job_lines) == 2, res.explain()
    assert job_lines[0].startswith("error: job 0 (policy=/nope.pt")
    assert job_lines[1].startswith("error: job 2 (policy=/nope2.pt")
    assert "checkpoint not found: /nope.pt" in job_lines[0]
    assert "checkpoint not found: /nope2.pt" in job_lines[1]
    assert "Traceback" not in res.stderr
    capsys.readouterr()
    assert report.main([str(root / "m_failed")]) == 0
    out = capsys.readouterr()
    warnings = [ln for ln in (out.out + out.err).splitlines() if ln.startswith("warning: job")]
    assert len(warnings) == 2, warnings
    assert "job 0 failed" in warnings[0] and "checkpoint not found: /nope.pt" in warnings[0]
    assert "job 2 failed" in warnings[1] and "checkpoint not found: /nope2.pt" in warnings[1]


# --------------------------------------------------------------------- the smaller cases
def test_a_grid_too_large_is_refused_before_any_work_with_the_estimate(capsys):
    line = _refused_by_precheck("sweep", ["eval.num_initial_states=1000000"], capsys)
    assert "eval.num_initial_states=1000000" in line and "29.8 GiB" in line


def test_a_bad_curriculum_anchor_is_one_line(tmp_path, capsys):
    line = _refused_by_body("train", [*SMALL_TRAIN, "curriculum.anchor=[1,2]"], tmp_path,
                            capsys)
    assert "curriculum.anchor=[1.0, 2.0]" in line and "4 finite numbers" in line
    assert not (tmp_path / "checkpoint.pt").exists()


def test_an_unwritable_output_is_refused_before_any_work(cli, tmp_path, capsys):
    results, root, _, a_file = cli
    assert_one_error(results["run_dir_under_a_file"], "hydra.run.dir", str(a_file / "x"),
                     "is a file, not a folder")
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


@pytest.fixture(scope="module")
def sweep_doc():
    return tiny_sweep_doc()


@pytest.mark.parametrize("break_it, message", [
    (lambda d: d["grid"].__setitem__(0, 3), "grid row 0 is malformed (a int, not a mapping)"),
    (lambda d: d["grid"][0].__setitem__("omega_n", "x"), "grid row 0 is malformed (omega_n='x'"),
    (lambda d: d["grid"][1].pop("zeta"), "grid row 1 is malformed (zeta=None"),
    (lambda d: d["grid"][0].__setitem__("failure_probability", "high"),
     "failure_probability='high'"),
    (lambda d: d["grid"][2].__setitem__("bound", [1]), "grid row 2 is malformed (bound=[1]"),
    (lambda d: d["settings"].__setitem__("gain_names", ["a"]), "settings.gain_names=['a']"),
    (lambda d: d.__setitem__("grid", {"a": 1}), "holds no rows"),
])
def test_a_malformed_sweep_json_is_one_line_naming_the_row(sweep_doc, tmp_path, capsys,
                                                          break_it, message):
    import copy
    import json

    from cascade_rl import report

    doc = copy.deepcopy(sweep_doc)
    break_it(doc)
    (tmp_path / "sweep.json").write_text(json.dumps(doc))
    assert report.main([str(tmp_path)]) == 2
    errors = _errors(capsys)
    assert len(errors) == 1 and message in errors[0] and "sweep.json" in errors[0], errors
    assert not (tmp_path / "table.csv").exists()


def test_a_malformed_multirun_result_is_skipped_with_a_warning(sweep_doc, tmp_path, capsys):
    import json

    from cascade_rl import report

    for i, row in enumerate(sweep_doc["grid"][:2]):
        res = {**row, **sweep_doc["reduced"], **({"omega_n": "bad"} if i else {})}
        (tmp_path / str(i)).mkdir()
        (tmp_path / str(i) / "transfer.json").write_text(json.dumps(
            {"settings": sweep_doc["settings"], "result": res}))
    assert report.main([str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert "warning: malformed transfer result skipped (omega_n='bad'" in out.out + out.err


# ---------------------------------------------------------------------- item 7: the grid
def _grid_inputs(n=6):
    import tempfile

    from cascade_rl.evaluation.rollout import evaluation_initial_states
    from cascade_rl.plants import get_plant
    from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig
    from cascade_rl.policy.file import load_eval_policy
    with tempfile.TemporaryDirectory() as d:
        policy = load_eval_policy(save_test_policy(f"{d}/p.pt"))
    ics = evaluation_initial_states(get_plant("quadrotor"), n, 0)
    gains = {"omega_n": [2.0, 4.0, 6.0, 8.0, 12.0], "zeta": [0.3, 0.5, 0.7, 0.9, 0.2]}
    return policy, gains, ics, QuadrotorEnvConfig(max_steps=25), QuadrotorInnerLoopConfig()


def test_the_grid_runs_in_chunks_with_the_same_results():
    from cascade_rl.evaluation.gain_grid import evaluate_gain_grid

    policy, gains, ics, env, inner = _grid_inputs()
    one = evaluate_gain_grid(policy, gains, ics, env=env, inner_loop=inner)
    for max_envs in (6, 13):  # one pair per chunk; two pairs per chunk
        chunked = evaluate_gain_grid(policy, gains, ics, env=env, inner_loop=inner,
                                     max_envs=max_envs)
        assert [list(r) for r in chunked] == [list(r) for r in one]
        for a, b in zip(chunked, one):
            for key, value in b.items():  # the same up to float32 rounding: the policy's
                if isinstance(value, float):  # matmuls see another batch shape
                    assert a[key] == pytest.approx(value, rel=1e-4, abs=1e-9), key
                else:
                    assert a[key] == value, key


def test_a_grid_too_large_is_refused_before_the_rollouts(monkeypatch):
    from cascade_rl.evaluation import gain_grid

    policy, gains, ics, env, inner = _grid_inputs()
    monkeypatch.setattr(gain_grid, "evaluate_reduced",
                        lambda *a, **k: pytest.fail("rolled out before the size check"))
    with pytest.raises(ValueError, match=r"6 initial conditions x 25 steps need about .* GiB"):
        gain_grid.evaluate_gain_grid(policy, gains, ics, env=env, inner_loop=inner,
                                     max_bytes=1000)


# -------------------------------------------------------------------- item 6: env gaps
ENVS = {
    "quadrotor reduced": lambda: quadrotor.ReducedQuadrotorEnv(batch_size=[3], seed=0),
    "quadrotor full": lambda: quadrotor.FullQuadrotorEnv(batch_size=[3], seed=0),
    "quadrotor closed loop": lambda: quadrotor.make_closed_loop_env(3, seed=0),
    "cart reduced": lambda: motor_cart.ReducedMotorCartEnv(batch_size=[3], seed=0),
    "cart full": lambda: motor_cart.FullMotorCartEnv(batch_size=[3], seed=0),
    "cart closed loop": lambda: motor_cart.make_closed_loop_env(3, seed=0),
}


@pytest.mark.parametrize("name", ENVS)
def test_a_partial_reset_checks_the_kept_rows(name):
    env = ENVS[name]()
    td = env.reset()
    td["outer_state"][1, 0] = float("nan")
    td["_reset"] = torch.tensor([[True], [False], [False]])
    with pytest.raises(ValueError, match=r"non-finite initial state 'outer_state' at env "
                                         r"indices \[\[1\]\]"):
        env.reset(td)


@pytest.mark.parametrize("name", ENVS)
def test_an_action_of_the_wrong_width_is_refused(name):
    env = ENVS[name]()
    n = env.action_spec.shape[-1]
    for width in (n + 1, n - 1):
        if width < 1:
            continue
        td = env.reset().set("action", torch.zeros(3, width))
        with pytest.raises(ValueError, match="action must have"):
            env.step(td)


@pytest.mark.parametrize("name", ENVS)
def test_a_float64_action_is_cast_to_float32(name):
    env, twin = ENVS[name](), ENVS[name]()  # same seed: the same initial states
    n = env.action_spec.shape[-1]
    td = env.reset().set("action", torch.full((3, n), 0.1, dtype=torch.float64))
    out = env.step(td)["next"]
    for key, value in out.items(True, True):  # states, filter state, reward, cost...
        if value.is_floating_point():
            assert value.dtype == torch.float32, key
    assert env.observation_spec["observation"].is_in(out["observation"])
    td = twin.reset().set("action", torch.full((3, n), 0.1, dtype=torch.float32))
    assert torch.equal(twin.step(td)["next", "observation"], out["observation"])  # same step


def test_huge_gains_are_refused_at_construction():
    with pytest.raises(ValueError, match="omega_n=1e\\+20.*non-finite gain"):
        quadrotor.make_closed_loop_env(2, omega_n=1e20, seed=0)


@pytest.mark.parametrize("make, arg, value, kind", [
    (lambda v: quadrotor.make_closed_loop_env(2, omega_n=v), "omega_n", "6", "str"),
    (lambda v: quadrotor.make_closed_loop_env(2, zeta=v), "zeta", [0.5, "x"], "list"),
    (lambda v: motor_cart.make_closed_loop_env(2, k_p=v), "k_p", "1", "str"),
    (lambda v: quadrotor.ReducedQuadrotorEnv(batch_size=v), "batch_size", -3, "(-3,)"),
    (lambda v: quadrotor.ReducedQuadrotorEnv(batch_size=v), "batch_size", "3", "str"),
    (lambda v: motor_cart.FullMotorCartEnv(batch_size=v), "batch_size", 2.5, "float"),
])
def test_wrong_argument_types_are_named(make, arg, value, kind):
    with pytest.raises(ValueError) as info:
        make(value)
    assert arg in str(info.value) and kind in str(info.value), str(info.value)


def test_given_initial_states_are_checked():
    env = quadrotor.ReducedQuadrotorEnv(batch_size=[2], seed=0)
    with pytest.raises(ValueError, match="non-finite initial state"):
        env.reset(TensorDict({"outer_state": torch.full((2, 4), float("inf"))}, [2]))
    with pytest.raises(ValueError, match="must have shape"):
        env.reset(TensorDict({"outer_state": torch.zeros(2, 3)}, [2]))
