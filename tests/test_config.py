"""The config layer: composed ``conf/*.yaml`` -> validated settings typed by the plant's schemas;
every bad value is a :class:`ConfigError` naming the key (and the value)."""

import re

import pytest
from omegaconf import OmegaConf

from cascade_rl.config import ConfigError, SweepConfig, TrainConfig, TransferConfig
from cascade_rl.config.settings import compose, compose_settings, to_settings
from cascade_rl.plants.motor_cart import MotorCartEnvConfig, MotorCartInnerLoopConfig
from cascade_rl.plants.quadrotor import QuadrotorEnvConfig, QuadrotorInnerLoopConfig

BAD = [
    ("algo.lr", -1.0), ("algo.gamma", 1.5), ("algo.clip_epsilon", 0.0),
    ("algo.loss_mode", "bogus"), ("algo.epochs", 0), ("lagrangian.delta", 1.5),
    ("lagrangian.delta", 0.0), ("lagrangian.mode", "newton"), ("lagrangian.lambda_0", -1.0),
    ("lagrangian.lr_up", -0.1), ("env.num_envs", 0), ("env.noise_std", -0.1),
    ("env.cost_margin", -0.1), ("env.theta_max", 0.0), ("env.plant", "helicopter"),
    ("actor.activation", "gelu"), ("actor.output_bound", 0.0), ("logger.backend", "mlflow"),
    ("curriculum.start_weight", 2.0), ("eval.every", 0), ("threads", 0),
    ("inner_loop.omega_n", 0.0), ("inner_loop.moment_max", -1.0),
]


def _named(key, value) -> str:
    """The regex of ``key=value`` as a ConfigError writes it."""
    return re.escape(f"{key}={value!r}")


def _with(name: str, key: str, value):
    """``conf/<name>.yaml`` (no logger) with ``key`` set to ``value`` after composition."""
    cfg = compose(name, ["logger=none"])
    if key == "actor.output_bound":  # a list; one bad entry
        value, key_value = [5.0, value], value
    else:
        key_value = value
    OmegaConf.update(cfg, key, value, force_add=True)
    return cfg, key_value


@pytest.mark.parametrize("key, value", BAD)
def test_invalid_train_values_name_the_key(key, value):
    cfg, shown = _with("train", key, value)
    with pytest.raises(ConfigError, match=_named(key, shown)):
        to_settings(cfg, TrainConfig)


def test_type_errors_are_caught_by_the_schema():
    with pytest.raises(ConfigError, match="lr"):
        compose_settings("train", ["algo.lr=fast"])
    with pytest.raises(ConfigError, match="inner_loop"):  # typed by the plant's schema
        compose_settings("train", ["inner_loop.zeta=soft"])


@pytest.mark.parametrize("schema", [TransferConfig, SweepConfig])
@pytest.mark.parametrize("key, value", [("inner_loop.omega_n", 0.0), ("inner_loop.zeta", -0.2),
                                        ("delta", 0.0), ("inner_loop.reset_mode", "x")])
def test_invalid_transfer_values(schema, key, value):
    name = "transfer" if schema is TransferConfig else "sweep"
    cfg, shown = _with(name, key, value)
    with pytest.raises(ConfigError, match=_named(key, shown)):
        to_settings(cfg, schema)


def test_defaults_are_valid():
    s = compose_settings("train")
    assert s.algo.gamma == 0.994 and s.lagrangian.delta == 0.025
    assert s.env.plant == "quadrotor" and s.grid == {
        "omega_n": [float(w) for w in range(2, 13)],
        "zeta": pytest.approx([0.1 * z for z in range(2, 11)])}
    for name in ("transfer", "sweep", "certify"):
        assert compose_settings(name).env.plant == "quadrotor"


# ------------------------------------------------------------------- env.plant and its schemas
@pytest.mark.parametrize("overrides, env_type, inner_type, gains", [
    ([], QuadrotorEnvConfig, QuadrotorInnerLoopConfig, ["omega_n", "zeta"]),
    (["env=motor_cart"], MotorCartEnvConfig, MotorCartInnerLoopConfig, ["k_p", "k_i"]),
    (["env=motor_cart", "env.plant=cascade_rl.plants.motor_cart.MotorCartPlant"],
     MotorCartEnvConfig, MotorCartInnerLoopConfig, ["k_p", "k_i"]),
])
def test_env_plant_chooses_the_schemas(overrides, env_type, inner_type, gains):
    for name in ("train", "sweep"):
        s = compose_settings(name, overrides)
        assert type(s.env) is env_type and type(s.inner_loop) is inner_type
        assert list(s.grid) == gains


def test_a_key_of_another_plant_is_refused():
    # the quadrotor's dF_max is no key of the motor cart's env (with or without Hydra's +)
    for override in ("env.dF_max=3.0", "+env.dF_max=3.0"):
        with pytest.raises(ConfigError, match=r"env\.dF_max"):
            compose_settings("train", ["env=motor_cart", override])
    with pytest.raises(ConfigError, match=r"inner_loop\.omega_n"):
        compose_settings("sweep", ["env=motor_cart", "+inner_loop.omega_n=3"])


@pytest.mark.parametrize("name", ["train", "transfer", "sweep", "certify"])
@pytest.mark.parametrize("override", ["inner_loop.omgea_n=3", "+inner_loop.omgea_n=3",
                                      "env.max_step=10", "+env.max_step=10"])
def test_unknown_key_under_env_or_inner_loop_is_refused(name, override):
    key = override.lstrip("+").split("=")[0]
    with pytest.raises(ConfigError, match=re.escape(key)):
        compose_settings(name, [override])


@pytest.mark.parametrize("override, key", [
    ("grid.omega_n=[0,2]", "grid.omega_n=0"),  # omega_n > 0
    ("grid.zeta=[0.5,-0.1]", "grid.zeta=-0.1"),
    ("grid.zeta=[]", "grid.zeta=[]"),
    ("grid.zeta=[0.5,0.5]", "grid.zeta=[0.5, 0.5]"),  # distinct values
    ("+grid.k_p=[1]", "grid.k_p"),  # a gain of another plant
    ("grid.k_p=[1]", "grid.k_p"),
    ("+grid.omgea_n=[1]", "grid.omgea_n"),
])
def test_bad_grid_names_the_gain(override, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        compose_settings("sweep", [override])


def test_bad_motor_cart_grid_names_the_gain():
    with pytest.raises(ConfigError, match=re.escape("grid.k_i=-1.0")):
        compose_settings("sweep", ["env=motor_cart", "grid.k_i=[1,-1.0]"])
    with pytest.raises(ConfigError, match=re.escape("grid.zeta")):
        compose_settings("sweep", ["env=motor_cart", "+grid.zeta=[0.5]"])


@pytest.mark.parametrize("overrides, n", [
    (["actor.output_bound=[5.0]"], 2),  # the quadrotor's action is [dF, theta*]
    (["actor.output_bound=[5.0,0.1,1.0]"], 2),
    (["env=motor_cart", "actor.output_bound=[5.0,0.1]"], 1),  # the cart's is [f*]
])
def test_output_bound_needs_one_entry_per_action_entry(overrides, n):
    with pytest.raises(ConfigError, match=rf"actor\.output_bound=.*null or {n} bound"):
        compose_settings("train", overrides)
    assert compose_settings("train", ["env=motor_cart", "actor.output_bound=[1.0]"]) \
        .actor.output_bound == [1.0]


def test_safety_gains_partial_mapping_is_the_product_with_inner_loop():
    s = compose_settings("train", ["safety.gains={zeta: [0.5, 0.7]}", "inner_loop.omega_n=4"])
    assert s.safety.gains == {"omega_n": [4.0], "zeta": [0.5, 0.7]}
    s = compose_settings("train", ["safety.gains={omega_n: [2, 6], zeta: [0.3]}"])
    assert s.safety.gains == {"omega_n": [2.0, 6.0], "zeta": [0.3]}
    s = compose_settings("train", ["env=motor_cart", "safety.gains={k_i: [1, 2]}"])
    assert s.safety.gains == {"k_p": [1.0], "k_i": [1.0, 2.0]}
    assert compose_settings("train").safety.gains is None  # null: inner_loop's pair
    # certify's gains, likewise
    s = compose_settings("certify", ["gains={omega_n: [2, 6]}", "inner_loop.zeta=0.3"])
    assert s.gains == {"omega_n": [2.0, 6.0], "zeta": [0.3]}
    for bad, key in (("safety.gains={k_p: [1]}", "safety.gains.k_p"),
                     ("safety.gains={zeta: [-1]}", "safety.gains.zeta=-1")):
        with pytest.raises(ConfigError, match=re.escape(key)):
            compose_settings("train", [bad])
