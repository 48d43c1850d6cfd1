"""``docs/configuration.md`` documents every key of the command schemas and of each built-in
plant's ``env`` / ``inner_loop`` / ``grid``, and is what its generator writes."""

from pathlib import Path

import pytest

from cascade_rl.config.reference import (
    DESCRIPTIONS,
    SCHEMAS,
    _yaml_values,
    describe,
    leaf_keys,
    plant_keys,
    render,
)
from cascade_rl.plants import BUILTIN, get_plant

PAGE = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


@pytest.mark.parametrize("name", list(SCHEMAS))
def test_every_config_key_is_documented(name):
    missing = [k for k, _ in leaf_keys(SCHEMAS[name]) if k not in DESCRIPTIONS]
    assert not missing, f"undocumented config keys: {missing} (add them to DESCRIPTIONS)"


@pytest.mark.parametrize("name", list(BUILTIN))
def test_every_plant_key_is_documented(name):
    plant = get_plant(name)
    keys = [k for k, _, _ in plant_keys(plant)]
    assert {f"grid.{g}" for g in plant.gain_names} <= set(keys)
    assert {f"inner_loop.{g}" for g in plant.gain_names} <= set(keys)
    missing = []
    for key in keys:
        try:
            describe(key, plant)
        except KeyError:
            missing.append(key)
    assert not missing, (f"undocumented keys of {name}: {missing} (add them to "
                         "PLANT_DESCRIPTIONS or COMMON_PLANT_DESCRIPTIONS)")
    # and conf/env/<plant>.yaml sets nothing the page (the schemas) does not list
    assert set(_yaml_values(plant)) <= set(keys)


def test_committed_reference_is_current():
    assert PAGE.read_text() == render(), (
        "docs/configuration.md is stale: run `python -m cascade_rl.config.reference > "
        "docs/configuration.md`"
    )
