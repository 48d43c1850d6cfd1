from pathlib import Path

import pytest

from cascade_rl.config_reference import DESCRIPTIONS, SCHEMAS, leaf_keys, render

PAGE = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


@pytest.mark.parametrize("name", list(SCHEMAS))
def test_every_config_key_is_documented(name):
    missing = [k for k, _ in leaf_keys(SCHEMAS[name]) if k not in DESCRIPTIONS]
    assert not missing, f"undocumented config keys: {missing} (add them to DESCRIPTIONS)"


def test_committed_reference_is_current():
    assert PAGE.read_text() == render(), (
        "docs/configuration.md is stale: run `python -m cascade_rl.config_reference > "
        "docs/configuration.md`"
    )
