"""Configs whose memory estimate exceeds what they may use are refused before any work.

The sweep refuses a gain pair whose envs alone would need more than ``MAX_BYTES``
(``check_grid_memory``) and runs the grid in chunks with the same results; training refuses a
config whose estimate (``train_memory_bytes``: the rollout and the networks) exceeds this
machine's memory, naming the key, both at the command line and in ``start``.
"""

from __future__ import annotations

import pytest
from policy_helpers import SMALL_TRAIN, save_test_policy

from cascade_rl import train
from cascade_rl.cli import BadInput
from cascade_rl.config.checks import ConfigError
from cascade_rl.config.settings import compose_settings
from cascade_rl.training.run import start, train_memory_bytes
from cascade_rl.validation import machine_memory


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

@pytest.mark.parametrize("overrides, key", [
    (["actor.hidden=[100000,100000]"], "actor.hidden=[100000, 100000]"),
    (["env.num_envs=1000000", "env.max_steps=100000", "limits.max_env_steps=1e12"],
     "env.num_envs=1000000"),
])
def test_training_beyond_the_machines_memory_is_refused_naming_the_key(tmp_path, capsys,
                                                                       overrides, key):
    cfg = compose_settings("train", [*SMALL_TRAIN, *overrides])
    need = sum(train_memory_bytes(cfg).values())
    assert need > machine_memory()
    with pytest.raises(BadInput):
        train.command.precheck([*SMALL_TRAIN, *overrides, f"hydra.run.dir={tmp_path / 'r'}"])
    errors = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and f"invalid config value {key}" in errors[0], errors
    assert "GiB" in errors[0] and "this machine's memory" in errors[0]
    with pytest.raises(ConfigError, match="GiB"):  # the library's entry too
        start(cfg, tmp_path / "s")
    assert not (tmp_path / "r").exists() and not (tmp_path / "s").exists()


def test_the_default_training_fits_with_room():
    need = train_memory_bytes(compose_settings("train"))
    assert 0 < sum(need.values()) < 2**30
