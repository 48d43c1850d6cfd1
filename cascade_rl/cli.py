"""What every command shares: the Hydra app, the settings, and one error boundary.

:class:`Command` turns ``body(settings, run_dir) -> None`` into a ``main()`` for
``conf/<name>.yaml``: it registers the schemas (nothing registers at import), composes the
config with Hydra, validates it into typed settings (:func:`~cascade_rl.config.settings.
to_settings`) and runs the body. Every bad input — a config value, a policy or checkpoint
file — is reported by :func:`error_boundary` as one line ``error: ...`` naming it, with exit
code 2, before any work (the whole command line, every value of a multirun, is checked before
Hydra starts); a multirun job that still fails records why in its job dir and
:class:`FailedJobs` lists every failed job at the end (exit code 2).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from cascade_rl.config.checks import ConfigError, fail
from cascade_rl.config.settings import COMMANDS, CONF_DIR, compose, register_configs, to_settings
from cascade_rl.io import atomic_write_json
from cascade_rl.plants import get_plant

__all__ = ["BadInput", "Command", "FailedJobs", "error_boundary", "gains_dirname",
           "check_writable", "EXIT_BAD_INPUT", "FAILED_JOB_FILE"]

#: Exit code of a bad input.
EXIT_BAD_INPUT = 2
#: What a failed multirun job leaves in its job dir (read by :class:`FailedJobs` and the report).
FAILED_JOB_FILE = "job_failed.json"


class BadInput(Exception):
    """Raised by :func:`error_boundary` (then turned into exit code 2 by the command)."""


@contextlib.contextmanager
def error_boundary() -> Iterator[None]:
    """Turns a bad input into one printed line ``error: ...`` and :class:`BadInput`.

    Bad inputs are :class:`~cascade_rl.config.ConfigError` (any config value),
    ``FileNotFoundError`` and ``ValueError`` raised while reading the inputs (a missing or
    corrupt policy or checkpoint file).
    """
    try:
        yield
    except (ConfigError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise BadInput(str(err)) from None


def check_writable(key: str, path: str | os.PathLike, *, is_dir: bool = False) -> None:
    """Refuses an output path that cannot be written, before any work: the nearest existing
    folder above ``path`` (``path`` itself with ``is_dir``) must be a folder in which a file can
    be created (a probe file, removed at once); nothing is created.

    Raises:
        ConfigError: naming ``key``, the path and why (e.g. a file on the way, a read-only
            folder).

    Examples:
        >>> check_writable("output", "/etc/hostname/policy.pt")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid config value output='/etc/hostname/...
    """
    path = Path(path)
    allowed = f"a writable {'folder' if is_dir else 'file path'}"
    if not is_dir and path.is_dir():
        fail(key, str(path), f"{allowed} ({path} is a folder)")
    folder = path if is_dir else path.parent
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        fail(key, str(path), f"{allowed} ({existing} is a file, not a folder)")
    try:
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".write_probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        fail(key, str(path), f"{allowed} (cannot create a file in {existing}: "
                             f"{err.strerror or type(err).__name__})")


def _check_outputs(settings, run_dir: Path) -> None:
    """:func:`check_writable` on the run dir and each output file of ``settings``."""
    check_writable("run dir", run_dir, is_dir=True)
    for key in ("output", "table"):
        value = getattr(settings, key, None)
        if isinstance(value, str):
            if (run_dir / value).resolve() == run_dir.resolve():
                fail(key, value, "a file name (relative to the run dir) or a file path, not the "
                                 "run dir itself")
            check_writable(key, run_dir / value)


def jobs_to_check(argv: list[str]) -> list[list[str]]:
    """Override lists that cover every value of a multirun: the first job (each sweep, ``a=1,2``
    or ``range(...)``, at its first value), then each further value of each sweep with the
    others at their first (values are checked one key at a time). Flags are dropped.

    Examples:
        >>> jobs_to_check(["-m", "inner_loop.omega_n=2,6", "+x.y=3", "seed=range(3,5)"])
        [['inner_loop.omega_n=2', '+x.y=3', 'seed=3'], ['inner_loop.omega_n=6', '+x.y=3', \
'seed=3'], ['inner_loop.omega_n=2', '+x.y=3', 'seed=4']]
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType

    prefix = {OverrideType.ADD: "+", OverrideType.FORCE_ADD: "++", OverrideType.DEL: "~"}
    lines = [a for a in argv if not a.startswith("-")]
    try:
        overrides = OverridesParser.create().parse_overrides(lines)
    except Exception:  # malformed: compose reports it
        return [lines]
    options = []
    for line, o in zip(lines, overrides):
        if o.is_sweep_override():
            head = f"{prefix.get(o.type, '')}{o.key_or_group}="
            options.append([head + v for v in o.sweep_string_iterator()])
        else:
            options.append([line])
    first = [opts[0] for opts in options]
    jobs = [first]
    for i, opts in enumerate(options):
        jobs += [first[:i] + [v] + first[i + 1:] for v in opts[1:]]
    return jobs


class FailedJobs(Callback):
    """Hydra callback (``hydra.callbacks`` of the ``conf/*.yaml``): at the end of a multirun,
    one ``error:`` line per failed job (its number, overrides and error) and exit code 2."""

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        root = Path(config.hydra.sweep.dir)
        failed = [json.loads(p.read_text()) for p in sorted(root.rglob(FAILED_JOB_FILE))]
        if not failed:
            return
        jobs = len(list(root.rglob(".hydra/config.yaml"))) or len(failed)
        print(f"error: {len(failed)} of {jobs} jobs failed:", file=sys.stderr)
        for f in sorted(failed, key=lambda f: f["job"]):
            print(f"error: job {f['job']} ({' '.join(f['overrides'])}): {f['error']}",
                  file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def gains_dirname(plant: str, inner_loop) -> str:
    """``omega_n=6.0_zeta=0.5``: a multirun job-dir name, the resolver
    ``${cascade_gains:${env.plant},${inner_loop}}`` of ``conf/transfer.yaml``.

    Examples:
        >>> gains_dirname("motor_cart", {"k_p": 1.0, "k_i": 8.0})
        'k_p=1.0_k_i=8.0'
    """
    return "_".join(f"{k}={inner_loop[k]}" for k in get_plant(plant).gain_names)


def _register() -> None:
    register_configs()
    if not OmegaConf.has_resolver("cascade_gains"):
        OmegaConf.register_new_resolver("cascade_gains", gains_dirname)


class Command:
    """A command on ``conf/<name>.yaml``: validate the composed config, then ``body``.

    Args:
        name (str): ``train``, ``transfer``, ``sweep`` or ``certify``.
        body (callable): ``body(settings, run_dir)``; it reads its other inputs (policy,
            checkpoint) first, inside :func:`error_boundary`.
    """

    def __init__(self, name: str, body: Callable[[object, Path], None]):
        self.name, self.body, self.schema = name, body, COMMANDS[name]

    def run_from_config(self, cfg: DictConfig, run_dir: str | Path) -> int:
        """Runs on an already composed config; returns the exit code (2 on a bad input, after
        one ``error: ...`` line, nothing written)."""
        self.last_error = None
        try:
            with error_boundary():
                settings = to_settings(cfg, self.schema)
                _check_outputs(settings, Path(run_dir))
            self.body(settings, Path(run_dir))
        except BadInput as err:
            self.last_error = str(err)
            return EXIT_BAD_INPUT
        return 0

    def precheck(self, argv: list[str]) -> None:
        """Composes and validates the command line's configs before Hydra starts (every value
        of a multirun, :func:`jobs_to_check`) and that Hydra's run dir (``hydra.sweep.dir`` of a
        multirun) can be written, so a bad override is one line and exit 2 before any work.
        Command lines with Hydra flags other than ``-m`` are left to Hydra.

        Raises:
            BadInput: after printing ``error: ...``.
        """
        if any(a.startswith("-") and a not in ("-m", "--multirun") for a in argv):
            return
        with error_boundary():
            jobs = jobs_to_check(argv)
            for overrides in jobs:
                to_settings(compose(self.name, overrides), self.schema)
            key = "hydra.sweep.dir" if {"-m", "--multirun"} & set(argv) else "hydra.run.dir"
            hydra_cfg = compose(self.name, jobs[0], hydra_config=True)
            check_writable(key, OmegaConf.select(hydra_cfg, key), is_dir=True)

    def main(self) -> None:
        """``python -m cascade_rl.<name> [overrides]`` through Hydra (also ``-m`` multiruns)."""
        import hydra
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        try:
            self.precheck(sys.argv[1:])
        except BadInput:
            sys.exit(EXIT_BAD_INPUT)

        def task(cfg: DictConfig) -> None:
            hc = HydraConfig.get()
            code = self.run_from_config(cfg, hc.runtime.output_dir)
            if code and hc.mode == RunMode.MULTIRUN:  # FailedJobs lists every failed job
                atomic_write_json({"job": hc.job.num, "overrides": list(hc.overrides.task),
                                   "error": self.last_error},
                                  Path(hc.runtime.output_dir) / FAILED_JOB_FILE)
            elif code:
                sys.exit(code)

        task.__name__ = task.__qualname__ = f"{self.name}_main"
        _register()
        hydra.main(config_path=str(CONF_DIR), config_name=self.name, version_base=None)(task)()
