"""Property test of the config layer: whatever a command line holds, the
config layer returns valid settings or raises ``ConfigError`` (which every entry point turns into
one ``error:`` line and exit code 2), never another exception (a traceback).

Drives what ``Command.precheck`` runs — :func:`~cascade_rl.cli.jobs_to_check`, then
``compose`` + ``to_settings`` per job — in process, with random keys (known keys, near-miss
typos, unknown keys, group choices; with or without ``+``/``++``/``~``), random values and types
(ints, floats incl. NaN/inf/huge/negative, strings, bools, lists, null, mappings) and raw
override text, for ``train``, ``transfer``, ``sweep`` and ``certify``.
"""

from __future__ import annotations

import math
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cascade_rl.cli import jobs_to_check
from cascade_rl.config import ConfigError
from cascade_rl.config.settings import COMMANDS, CONF_DIR, _leaf_keys, compose, to_settings

NAMES = tuple(COMMANDS)
#: Each command's composed keys (dotted, nodes and leaves), computed once.
KEYS = {name: _leaf_keys(compose(name)) for name in NAMES}
#: Config groups and their options (``env=motor_cart``...).
GROUPS = {d.name: sorted(p.stem for p in d.glob("*.yaml"))
          for d in CONF_DIR.iterdir() if d.is_dir()}

ident = st.text(string.ascii_lowercase + "_", min_size=1, max_size=10)
numbers = st.one_of(
    st.integers(-10, 10), st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.5, 1e-300, 1e20, 1e308, -1e308, 2**63, 2**64, 1_000_000]),
)
scalars = st.one_of(
    numbers, st.booleans(), st.none(),
    st.sampled_from(["cpu", "cuda", "mps", "quadrotor", "motor_cart", "tanh", "lagrangian",
                     "csv", "none", "6", "1e3", "nan", "inf", "", "null", "true", "x.y:Z",
                     "/nope/policy.pt"]),
    st.text(max_size=8),
)
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=4),
    st.lists(numbers, min_size=1, max_size=4),
    st.dictionaries(ident, st.one_of(numbers, st.lists(numbers, max_size=3)), max_size=2),
)


def render(value) -> str:
    """A Python value as the right-hand side of an override (floats as Hydra spells them)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ",".join(render(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{render(v)}" for k, v in value.items()) + "}"
    text = str(value)
    if text and all(c.isalnum() or c in "._/-" for c in text):
        return text
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def typo(key: str, data) -> str:
    """A near miss of ``key``: one character dropped, swapped, doubled or replaced."""
    i = data.draw(st.integers(0, len(key) - 1))
    kind = data.draw(st.sampled_from(["drop", "swap", "double", "replace"]))
    if kind == "drop" and len(key) > 1:
        return key[:i] + key[i + 1:]
    if kind == "swap" and i + 1 < len(key):
        return key[:i] + key[i + 1] + key[i] + key[i + 2:]
    if kind == "double":
        return key[:i] + key[i] + key[i:]
    return key[:i] + data.draw(st.sampled_from("abcxyz_")) + key[i + 1:]


@st.composite
def override(draw, name: str) -> str:
    kind = draw(st.sampled_from(["known", "known", "known", "typo", "unknown", "group", "raw",
                                 "sweep"]))
    if kind == "raw":
        return draw(st.text(max_size=20))
    if kind == "group":
        group = draw(st.sampled_from(sorted(GROUPS)))
        option = draw(st.one_of(st.sampled_from(GROUPS[group] or ["none"]), ident))
        return f"{group}={option}"
    if kind == "known":
        key = draw(st.sampled_from(KEYS[name]))
    elif kind == "typo":
        key = typo(draw(st.sampled_from(KEYS[name])), draw(st.data()))
    elif kind == "unknown":
        key = ".".join(draw(st.lists(ident, min_size=1, max_size=3)))
    else:  # a multirun sweep of one known key: every value is checked
        key = draw(st.sampled_from(KEYS[name]))
        vals = draw(st.lists(st.one_of(numbers, st.sampled_from(["a", "cpu"])), min_size=2,
                             max_size=3))
        return f"{key}=" + ",".join(render(v) for v in vals)
    prefix = draw(st.sampled_from(["", "", "", "+", "++", "~"]))
    if prefix == "~":
        return prefix + key
    return f"{prefix}{key}={render(draw(values))}"


@st.composite
def command_line(draw):
    name = draw(st.sampled_from(NAMES))
    return name, draw(st.lists(override(name), min_size=1, max_size=3))


def check_command_line(name: str, overrides: list[str]) -> str:
    """What ``Command.precheck`` does; returns ``"ok"`` or ``"ConfigError"``; any other
    exception propagates (and fails the test)."""
    schema = COMMANDS[name]
    try:
        for job in jobs_to_check(["-m", *overrides]):
            obj = to_settings(compose(name, job), schema)
            assert isinstance(obj, schema)
    except ConfigError as err:
        message = str(err).strip()
        assert message, "a message"
        if not any("\n" in o or "\r" in o for o in overrides):  # one line on a terminal
            assert "\n" not in message and "\r" not in message, f"one line: {message!r}"
        return "ConfigError"
    return "ok"


@pytest.mark.slow
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(command_line())
def test_any_command_line_is_settings_or_a_config_error(case):
    name, overrides = case
    assert check_command_line(name, overrides) in ("ok", "ConfigError")


@pytest.mark.parametrize("name, overrides, expected", [
    ("train", ["seed=-1"], "ConfigError"),
    ("train", ["seed=nan"], "ConfigError"),
    ("train", ["seed=1e3"], "ConfigError"),
    ("train", ["seed=true"], "ConfigError"),
    ("train", ["device=cuda:x"], "ConfigError"),
    ("train", ["device=cpu:0"], "ConfigError"),
    ("train", ["actor.hidden=[64,-1]"], "ConfigError"),
    ("train", ["actor.hidden=3"], "ConfigError"),
    ("train", ["actor.hidden=[]"], "ConfigError"),
    ("train", ["env.num_envs='4'"], "ok"),  # OmegaConf converts a numeric string
    ("train", ["env.num_envs=abc"], "ConfigError"),
    ("train", ["curriculum.anchor=[nan,0,0,0]"], "ConfigError"),
    ("train", ["curriculum.anchor=7"], "ConfigError"),
    ("train", ["algo.lr=inf"], "ConfigError"),
    ("train", ["env=nope"], "ConfigError"),
    ("train", ["env.plant=null"], "ConfigError"),
    ("train", ["env.plant=os.system"], "ConfigError"),
    ("train", ["env.plant=[1]"], "ConfigError"),
    ("train", ["env={}"], "ok"),  # merges nothing
    ("train", ["~env"], "ConfigError"),
    ("train", ["inner_loop=3"], "ConfigError"),
    ("train", ["grid.omega_n=[]"], "ConfigError"),
    ("train", ["safety.gains={omega_n:[nan]}"], "ConfigError"),
    ("train", ["actor.output_bound=[1]"], "ConfigError"),
    ("train", ["actor.output_bound=[]"], "ConfigError"),
    ("train", ["actor.output_bound=x"], "ConfigError"),
    ("train", ["lagrangian.lambda_max=-1"], "ConfigError"),
    ("transfer", ["eval.seed=-5"], "ConfigError"),
    ("transfer", ["inner_loop.omega_n='6'"], "ok"),
    ("transfer", ["inner_loop.omega_n=1e20"], "ConfigError"),
    ("transfer", ["grid=5"], "ConfigError"),
    ("transfer", ["grid.omega_n=[2,2]"], "ConfigError"),
    ("transfer", ["grid.kp=[1]"], "ConfigError"),
    ("sweep", ["grid=null"], "ConfigError"),
    ("sweep", ["grid.omega_n=x"], "ConfigError"),
    ("sweep", ["grid.omega_n={a:1}"], "ConfigError"),
    ("sweep", ["eval.num_initial_states=1000000"], "ConfigError"),  # the memory estimate
    ("sweep", ["env.max_steps=100000", "eval.num_initial_states=1000"], "ConfigError"),
    ("certify", ["gains=3"], "ConfigError"),
    ("certify", ["gains={omega_n:3}"], "ok"),
    ("certify", ["gains={omega_n:[1e9]}"], "ConfigError"),
    ("certify", ["gains={zeta:[inf]}"], "ConfigError"),
    ("certify", ["gains=[1,2]"], "ConfigError"),
    ("certify", ["target_delta=1"], "ConfigError"),
    ("certify", ["env=motor_cart", "gains={k_p:[0.5,1]}"], "ok"),
    ("certify", ["env=motor_cart", "gains={omega_n:[1]}"], "ConfigError"),
    ("certify", ["+x=1"], "ConfigError"),
    ("certify", ["'"], "ConfigError"),
])
def test_edge_cases(name, overrides, expected):
    """Cases the fuzzer found leaking another exception (or that are worth pinning)."""
    assert check_command_line(name, overrides) == expected
