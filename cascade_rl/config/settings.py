"""Composed Hydra config -> validated, typed settings, with the plant's own schemas.

:func:`to_settings` merges the composed config into its schema, resolves ``env.plant`` to a
:class:`~cascade_rl.plants.CascadePlant`, types ``env`` and ``inner_loop`` with the plant's
schemas (unknown keys, with or without Hydra's ``+``, are refused there), checks the gain grid
against the plant's gains and runs every ``check``. :func:`register_configs` puts the command
schemas in Hydra's ConfigStore; the entry points call it (nothing registers at import).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cascade_rl.config import (
    CertifyConfig,
    LadderConfig,
    SweepConfig,
    TrainConfig,
    TransferConfig,
)
from cascade_rl.config.checks import ConfigError, check_list, fail
from cascade_rl.config.limits import check_cost
from cascade_rl.plants import BUILTIN, CascadePlant, EnvConfig, get_plant

__all__ = ["to_settings", "register_configs", "plant_of", "gain_grid", "typed_node", "compose",
           "compose_settings", "CONF_DIR", "COMMANDS"]

#: name of each command's schema in the ConfigStore (the ``defaults`` of ``conf/<command>.yaml``)
SCHEMAS = {"train_schema": TrainConfig, "transfer_schema": TransferConfig,
           "sweep_schema": SweepConfig, "certify_schema": CertifyConfig,
           "ladder_schema": LadderConfig}


def register_configs() -> None:
    """Registers the command schemas so ``conf/*.yaml`` are type-checked against them, and each
    built-in plant's ``env`` and ``inner_loop`` defaults (its schemas', untyped: ``env.plant``
    types them in :func:`to_settings`) as ``plant_defaults/<plant>``, which
    ``conf/env/<plant>.yaml`` pulls in: the values live in the plant's schemas only."""
    cs = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        cs.store(name=name, node=node)
    for short in BUILTIN:
        plant = get_plant(short)
        cs.store(group="plant_defaults", name=short, package="_global_", node={
            "env": OmegaConf.to_container(OmegaConf.structured(plant.env_config)),
            "inner_loop": OmegaConf.to_container(OmegaConf.structured(plant.inner_loop_config))})


def typed_node(key: str, schema: type, value: Any):
    """``value`` (a mapping or config node) as an instance of the dataclass ``schema``.

    Raises:
        ConfigError: an unknown key or a value of the wrong type, naming ``key``.
    """
    if value is None:
        value = {}
    if not isinstance(value, (dict, DictConfig)):
        fail(key, value, f"a mapping with the keys of {schema.__name__}")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), value)
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        bad = getattr(err, "full_key", None) or getattr(err, "key", None)
        allowed = sorted(f.name for f in fields(schema))
        if bad is not None and str(bad).split(".")[-1] not in allowed:
            name = str(bad).split(".")[-1]
            raise ConfigError(f"unknown config key {key}.{name}{_did_you_mean(name, allowed, key)}"
                              f": allowed {allowed}") from None
        msg = str(err).splitlines()[0]
        raise ConfigError(f"invalid config value under {key}: {msg}") from None


def _refuse_another_plants_group(name: str, plant: CascadePlant, env) -> None:
    """``env.plant=X`` over another plant's group file: the ``env`` node still holds that
    plant's keys, which the user never typed; name the missing group file instead of them.

    Raises:
        ConfigError: ``env`` holds every key another built-in plant's env schema adds to
            :class:`~cascade_rl.plants.EnvConfig`, which ``plant``'s schema lacks.
    """
    own = {f.name for f in fields(plant.env_config)}
    stray = sorted(set(env) - own)
    base = {f.name for f in fields(EnvConfig)}
    # a whole group file's worth: every key of its own that another plant's schema adds (a
    # single stray key is a typo or a foreign key the user typed, named as such below)
    groups = [{f.name for f in fields(get_plant(short).env_config)} - base for short in BUILTIN]
    if any(g and g <= set(stray) for g in groups):
        raise ConfigError(
            f"invalid config value env.plant={name!r}: the env node still holds {stray} from "
            "another plant's group file; select the plant's own group, env=<file> (conf/env/; "
            "a plant outside cascade_rl ships one on hydra.searchpath, docs/new_plant.md), "
            "instead of overriding env.plant alone")


def _did_you_mean(name: str, allowed, prefix: str = "") -> str:
    close = difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.6)
    return f" (did you mean {prefix + '.' if prefix else ''}{close[0]}?)" if close else ""


def _leaf_keys(node, prefix: str = "") -> list[str]:
    """Dotted keys of a composed config (for suggestions)."""
    out = []
    for k, v in node.items():
        key = f"{prefix}{k}"
        out.append(key)
        if isinstance(v, DictConfig):
            out += _leaf_keys(v, key + ".")
    return out


def plant_of(settings) -> CascadePlant:
    """The plant of validated settings (their ``env.plant``)."""
    return get_plant(settings.env.plant)


def gain_grid(plant: CascadePlant, key: str, grid, *, defaults=None) -> dict[str, list[float]]:
    """A gain grid (name -> distinct values) checked against the plant's gains.

    Names missing from ``grid`` take ``defaults[name]`` (a one-value list) when given.

    Raises:
        ConfigError: an unknown gain, a missing one, or a value out of its range.
    """
    if isinstance(grid, DictConfig):
        grid = OmegaConf.to_container(grid)
    if grid is not None and not isinstance(grid, dict):
        fail(key, grid, f"a mapping gain name -> list of values, e.g. "
                        f"'{{{plant.gain_names[0]}: [1, 2]}}'")
    grid = dict(grid or {})
    unknown = sorted(set(grid) - set(plant.gain_names))
    if unknown:
        fail(f"{key}.{unknown[0]}", grid[unknown[0]], f"the gains of {plant.name}: "
                                                      f"{list(plant.gain_names)}")
    out = {}
    for axis in plant.gains:
        values = grid.get(axis.name)
        if values is None and defaults is not None:
            values = [defaults[axis.name]]
        if values is None:
            fail(f"{key}.{axis.name}", None, "a non-empty list")
        if not isinstance(values, (list, tuple)):
            values = [values]
        check_list(f"{key}.{axis.name}", list(values), axis.low, axis.high, lo_open=axis.low_open)
        out[axis.name] = [float(v) for v in values]
    return out


def _refuse_unknown_keys(node, default, prefix: str = "") -> None:
    """Refuses a key of ``node`` (a composed config) that the dataclass instance ``default``
    has no field for, at any depth (an ``Any`` field, e.g. ``env``, is the plant's: typed by
    :func:`typed_node`). Hydra's ``+key=...`` adds such keys without a word."""
    if not isinstance(node, (dict, DictConfig)):
        return
    allowed = sorted(f.name for f in fields(default))
    for k in node.keys():
        k = str(k)
        if k not in allowed:
            raise ConfigError(f"unknown config key {prefix}{k}"
                              f"{_did_you_mean(k, allowed, prefix.rstrip('.'))}: allowed "
                              f"{allowed}; keys are not added with '+' either "
                              "(see docs/configuration.md)")
        sub = getattr(default, k)
        if is_dataclass(sub):
            _refuse_unknown_keys(node[k] if isinstance(node, dict) else node.get(k), sub,
                                 f"{prefix}{k}.")


def to_settings(cfg: DictConfig, schema: type):
    """Composed Hydra config -> validated dataclass instance of ``schema``.

    ``env`` and ``inner_loop`` become instances of the plant's ``env_config`` and
    ``inner_loop_config``; ``grid`` (and ``gains`` / ``safety.gains``, where the schema has
    them) become checked gain grids; ``actor.output_bound`` must have one entry per entry of
    the plant's action.

    Raises:
        ConfigError: naming the key, the value and the allowed range.
    """
    _refuse_unknown_keys(cfg, schema())
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), cfg)
        obj = OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(f"invalid config: {str(err).splitlines()[0]}") from None
    env = obj.env if obj.env is not None else {}
    name = env.get("plant") if isinstance(env, dict) else None
    if not isinstance(name, str) or not name:
        fail("env.plant", name, "a plant: a built-in name or an import path (conf/env/*.yaml)")
    try:
        plant = get_plant(name)
    except ValueError as err:
        raise ConfigError(f"invalid config value env.plant={name!r}: {err}") from None
    _refuse_another_plants_group(name, plant, env)
    obj.env = typed_node("env", plant.env_config, env)
    obj.inner_loop = typed_node("inner_loop", plant.inner_loop_config, obj.inner_loop)
    obj.inner_loop.check("inner_loop", plant)
    if obj.grid is not None or schema is SweepConfig:
        obj.grid = gain_grid(plant, "grid", obj.grid)
    inner_gains = plant.gain_values(obj.inner_loop)
    if getattr(obj, "gains", None) is not None:
        obj.gains = gain_grid(plant, "gains", obj.gains, defaults=inner_gains)
    safety = getattr(obj, "safety", None)
    if safety is not None and safety.gains is not None:
        safety.gains = gain_grid(plant, "safety.gains", safety.gains, defaults=inner_gains)
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_dataclass(value) and f.name != "inner_loop":
            value.check(f.name)
    anchor = getattr(getattr(obj, "curriculum", None), "anchor", None)
    if anchor is not None and len(anchor) != plant.physics.outer_dim:  # before the env is built
        fail("curriculum.anchor", list(anchor), f"{plant.physics.outer_dim} finite numbers "
                                                f"(the outer state of {plant.name}) or null")
    actor = getattr(obj, "actor", None)
    if actor is not None:
        plant.policy_bounds(obj.env, actor.output_bound, actor.output_low,
                            plant_bound=actor.plant_bound)
    obj.check()
    _check_mismatch(plant, obj)
    if getattr(obj, "limits", None) is not None:  # what the run will cost (config/limits.py)
        from cascade_rl.evaluation.certification import certification_cost

        check_cost(obj, None if hasattr(obj, "algo") else certification_cost)
    return obj


def _check_mismatch(plant: CascadePlant, obj) -> None:
    """The mismatch distributions of ``obj`` (``mismatch``, ``domain_randomisation``, a
    ladder's ``levels``) against the plant's declared parameters and bounds
    (:func:`~cascade_rl.plants.mismatch.resolve_mismatch`); domain randomisation draws the
    reduced model's parameters only."""
    from cascade_rl.plants.mismatch import resolve_mismatch

    if getattr(obj, "mismatch", None) is not None:
        dist = resolve_mismatch(plant, obj.env, obj.mismatch, "mismatch")
        if isinstance(obj, CertifyConfig) and not dist.nominal:
            fail("mismatch", obj.mismatch.name,
                 "none for certify: its Theorem-1 terms and delta_R assume the nominal plant "
                 "and inner loop (the Monte-Carlo certificate under a mismatch: "
                 f"python -m cascade_rl.sweep mismatch={obj.mismatch.name})")
    for i, level in enumerate(getattr(obj, "levels", None) or ()):
        resolve_mismatch(plant, obj.env, level, f"levels[{i}]")
    dr = getattr(obj, "domain_randomisation", None)
    if dr is not None:
        resolve_mismatch(plant, obj.env, dr, "domain_randomisation")
        for key, zero in (("actuator_lag", 0.0), ("measurement_delay", 0),
                          ("measurement_noise", 0.0)):
            if getattr(dr, key) not in (zero, [zero, zero]):
                fail(f"domain_randomisation.{key}", getattr(dr, key),
                     f"{zero} (the reduced model the policy trains on has no inner loop; "
                     "domain randomisation draws its params only)")


def _conf_dir() -> Path:
    """The Hydra config folder: the repository's top-level ``conf/`` in a checkout (or an
    editable install), else the copy an installed wheel ships as ``cascade_rl/conf``
    (``setup.py``)."""
    package = Path(__file__).resolve().parents[1]
    shipped = package / "conf"
    return shipped if shipped.is_dir() else package.parent / "conf"


#: The Hydra config folder (``conf/``; :func:`_conf_dir`).
CONF_DIR = _conf_dir()
#: Each command's config (``conf/<name>.yaml``) -> its schema.
COMMANDS = {"train": TrainConfig, "transfer": TransferConfig, "sweep": SweepConfig,
            "certify": CertifyConfig, "ladder": LadderConfig}


def compose(name: str, overrides: Sequence[str] = (), *, hydra_config: bool = False) -> DictConfig:
    """``conf/<name>.yaml`` composed with Hydra ``overrides``, outside a Hydra app (with
    ``hydra_config``, also its ``hydra`` node: run dir, sweep dir...).

    Raises:
        ConfigError: Hydra refuses an override (unknown key, bad syntax, missing option).
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_configs()
    overrides = list(overrides)
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        try:
            return hydra_compose(name, overrides=overrides, return_hydra_config=hydra_config)
        except Exception as err:  # every failure here is a bad override
            # (besides its own errors Hydra raises ValueError or TypeError on some bad group
            # overrides, e.g. ``env=0``, ``env=[0]``)
            causes = [str(err)] + ([str(err.__cause__)] if err.__cause__ is not None else [])
            text = " ".join(" ".join(causes).split())
            unknown = re.search(r"Could not override '([^']+)'.*Key '([^']+)' is not in struct",
                                text)
            if unknown:  # suggest the nearest valid key of the composed config
                full = unknown.group(1)
                try:
                    known = _leaf_keys(hydra_compose(name, overrides=[
                        o for o in overrides if not o.lstrip("+~").startswith(full + "=")]))
                except Exception:  # other overrides are bad too
                    known = _leaf_keys(hydra_compose(name))
                hint = _did_you_mean(full, known)
                raise ConfigError(f"unknown config key {full}{hint}; keys are not added with "
                                  "'+' either (see docs/configuration.md)") from None
            why = "; ".join(c.strip().splitlines()[0] for c in causes if c.strip())
            if not any(o and o in why for o in overrides):  # name the override Hydra does not
                culprit = _failing_override(lambda o: hydra_compose(name, overrides=[o]),
                                            overrides)
                if culprit is not None:
                    group = culprit.split("=", 1)[0].lstrip("+~")
                    options = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
                    why = (f"invalid override {culprit} for {name}: {why}"
                           + (f"; {group} is a config group: allowed one of {options}"
                              if options and "No match in the defaults" not in why else ""))
                    raise ConfigError(why) from None
            raise ConfigError(f"invalid override for {name}: {why}") from None


def _failing_override(try_one, overrides: list[str]) -> str | None:
    """The first override that fails alone (``try_one(override)`` raises), or ``None``."""
    for o in overrides:
        try:
            try_one(o)
        except Exception:  # this one is bad
            return o
    return None


def compose_settings(name: str, overrides: Sequence[str] = ()):
    """Validated settings of ``conf/<name>.yaml`` with ``overrides`` (:func:`to_settings`).

    Examples:
        >>> compose_settings("train", ["seed=3"]).env.plant
        'quadrotor'
    """
    return to_settings(compose(name, overrides), COMMANDS[name])
