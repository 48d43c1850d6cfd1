import pytest
from omegaconf import OmegaConf

from cascade_rl.config import ConfigError, SweepConfig, TrainConfig, TransferConfig, to_settings

BAD = [
    ("algo.lr", -1.0), ("algo.gamma", 1.5), ("algo.clip_epsilon", 0.0),
    ("algo.loss_mode", "bogus"), ("algo.epochs", 0), ("lagrangian.delta", 1.5),
    ("lagrangian.delta", 0.0), ("lagrangian.mode", "newton"), ("lagrangian.lambda_0", -1.0),
    ("lagrangian.lr_up", -0.1), ("env.num_envs", 0), ("env.noise_std", -0.1),
    ("env.cost_margin", -0.1), ("env.theta_max", 0.0), ("env.name", "helicopter"),
    ("actor.activation", "gelu"), ("actor.theta_bound", 0.0), ("logger.backend", "mlflow"),
    ("curriculum.start_weight", 2.0), ("eval.every", 0), ("threads", 0),
]


@pytest.mark.parametrize("key, value", BAD)
def test_invalid_train_values_name_the_key(key, value):
    cfg = OmegaConf.create({})
    OmegaConf.update(cfg, key, value, force_add=True)
    with pytest.raises(ConfigError, match=rf"{key}={value!r}".replace("(", r"\(")
                       .replace(".", r"\.")):
        to_settings(cfg, TrainConfig)


def test_type_errors_are_caught_by_the_schema():
    with pytest.raises(Exception, match="lr"):
        to_settings(OmegaConf.create({"algo": {"lr": "fast"}}), TrainConfig)


@pytest.mark.parametrize("schema", [TransferConfig, SweepConfig])
@pytest.mark.parametrize("key, value", [("inner_loop.omega_n", 0.0), ("inner_loop.zeta", -0.2),
                                        ("delta", 0.0), ("inner_loop.reset_mode", "x")])
def test_invalid_transfer_values(schema, key, value):
    cfg = OmegaConf.create({})
    OmegaConf.update(cfg, key, value, force_add=True)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        to_settings(cfg, schema)


def test_defaults_are_valid():
    s = to_settings(OmegaConf.create({}), TrainConfig)
    assert s.algo.gamma == 0.994 and s.lagrangian.delta == 0.025
