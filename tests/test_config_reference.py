"""``docs/configuration.md`` shows what each command composes, and each value lives once: in the
schemas, with the YAML files choosing groups and setting only what an option changes."""

import re
from dataclasses import asdict, fields
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from cascade_rl.config.checks import help_of
from cascade_rl.config.reference import PLANT_NODES, render
from cascade_rl.config.settings import COMMANDS, CONF_DIR, compose_settings
from cascade_rl.plants import BUILTIN, get_plant

PAGE = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and k != "gains":  # a gain mapping is one value
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _page_sections(text: str) -> dict[str, dict[str, list[str]]]:
    """heading -> {key: its value cells} of every table row under it."""
    sections, heading = {}, None
    for line in text.splitlines():
        if line.startswith("#"):
            heading = line
        m = re.match(r"\| `([^`]+)` \| ((?:`[^`]*` \| )+)", line)
        if m:
            sections.setdefault(heading, {})[m.group(1)] = re.findall(r"`([^`]*)`", m.group(2))
    return sections


def test_committed_reference_is_current():
    assert PAGE.read_text() == render(), (
        "docs/configuration.md is stale: run `python -m cascade_rl.config.reference > "
        "docs/configuration.md`"
    )


@pytest.mark.parametrize("plant", list(BUILTIN))
@pytest.mark.parametrize("name", list(COMMANDS))
def test_page_values_are_what_the_command_composes(name, plant):
    """Every key the command composes is on the page with the value it runs (read back from
    the page as YAML), read independently of the generator."""
    default = compose_settings(name)
    on_default = default.env.plant == plant
    composed = _flat(asdict(default if on_default else compose_settings(name, [f"env={plant}"])))
    sections = _page_sections(PAGE.read_text())
    column = list(COMMANDS).index(name)
    page = {k: v[column] for k, v in
            next(v for h, v in sections.items() if h.startswith(f"### `{plant}`")).items()}
    if on_default:  # the command's own table holds the other keys
        page.update({k: v[0] for k, v in
                     next(v for h, v in sections.items() if h.startswith(f"## `{name}`")).items()})
    else:
        composed = {k: v for k, v in composed.items() if k.split(".")[0] in PLANT_NODES}
    missing = sorted(set(composed) - set(page))
    assert not missing, f"composed keys not on docs/configuration.md: {missing}"
    extra = sorted(set(page) - set(composed))
    assert not extra, f"keys on docs/configuration.md that {name} does not compose: {extra}"
    wrong = {k: (page[k], composed[k]) for k in composed if yaml.safe_load(page[k]) != composed[k]}
    assert not wrong, f"documented vs composed ({name}, {plant}): {wrong}"


@pytest.mark.parametrize("name", list(BUILTIN))
def test_every_plant_key_has_help(name):
    plant = get_plant(name)
    for schema in (plant.env_config, plant.inner_loop_config):
        for f in fields(schema):
            assert help_of(schema, f.name)


def _option_files():
    for path in sorted(CONF_DIR.glob("*/*.yaml")):
        if path.parent.name != "experiment":  # presets of whole runs, named as such
            yield path


def _package(path: Path) -> str:
    m = re.match(r"# @package (\S+)", path.read_text())
    if m:
        return "" if m.group(1) == "_global_" else m.group(1) + "."
    return path.parent.name + "."


def _groups(command: str) -> set[str]:
    """The config groups conf/<command>.yaml's defaults list chooses."""
    entries = OmegaConf.to_container(OmegaConf.load(CONF_DIR / f"{command}.yaml"))["defaults"]
    return {k.split()[-1] for e in entries if isinstance(e, dict) for k in e}


def _baselines(path: Path) -> list[dict]:
    """What the keys of option ``path`` would be without it: the schema defaults of every command
    choosing its group, or the plant's schema values / the sibling option it builds on."""
    parents = [p for p in (OmegaConf.load(path).get("defaults") or []) if p != "_self_"]
    if parents and parents[0].startswith("/plant_defaults/"):
        plant = get_plant(parents[0].rsplit("/", 1)[1])
        return [_flat({"env": asdict(plant.env_config()),
                       "inner_loop": asdict(plant.inner_loop_config())})]
    if parents:
        return [_flat(asdict(compose_settings("train", [f"{path.parent.name}={parents[0]}"])))]
    if path.parent.name.endswith("_plant"):  # `${group}_${env}`: it builds on option `group`
        group = path.parent.name[:-len("_plant")]
        for env in BUILTIN:
            if path.stem.endswith(f"_{env}"):
                option = path.stem[:-len(env) - 1]
                return [_flat(asdict(compose_settings("train", [f"{group}={option}"])))]
    return [_flat(asdict(schema())) for name, schema in COMMANDS.items()
            if path.parent.name in _groups(name)]


@pytest.mark.parametrize("path", list(_option_files()), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_option_files_set_only_what_they_change(path):
    """Each value lives once: a group option sets a key only to a value that differs from what
    the commands choosing the group have without it."""
    node = OmegaConf.to_container(OmegaConf.load(path)) or {}
    node.pop("defaults", None)
    values = _flat(node, _package(path))
    baselines = _baselines(path)
    assert baselines, f"{path} is chosen by no command"
    restated = sorted(k for k, v in values.items()
                      if not k.startswith("grid.") and all(b.get(k) == v for b in baselines))
    assert not restated, (f"conf/{path.parent.name}/{path.name} restates {restated}: the schema "
                          "(or the option it builds on) already has these values; drop them")
