"""What every command shares: the Hydra app, the settings, and one error boundary.

:class:`Command` turns ``body(settings, run_dir) -> None`` into a ``main()`` for
``conf/<name>.yaml``: it registers the schemas (nothing registers at import), composes the
config with Hydra, validates it into typed settings (:func:`~cascade_rl.config.settings.
to_settings`) and runs the body. Every bad input — a config value, a policy or checkpoint
file — is reported by :func:`error_boundary` as one line ``error: ...`` naming it, with exit
code 2, before any work (the whole command line, every value of a multirun, is checked before
Hydra starts); a multirun job that still fails records why in its job dir and
:class:`FailedJobs` lists every failed job at the end (exit code 2).

A refused command writes nothing: the config, the inputs (the command's ``check``: policy and
checkpoint files, memory estimates), the outputs and whether another process holds the run
dir are all checked before Hydra creates the run dir. Hydra's own ``.hydra/`` record is
switched off (``hydra.output_subdir=null``) and written by the command once it holds the run
dir's lock (:class:`~cascade_rl.training.run_lock.RunLock`), so a refused second run never
rewrites the record of the live one. A file error during the work (a full disk, a read-only
folder) is one line naming the file; every output is written atomically, so the previous
outputs are intact. Hydra flags that load a pickle (``--experimental-rerun``) are refused:
nothing is ever unpickled or imported from a file (``docs/bad_input.md``).
"""

from __future__ import annotations

import contextlib
import errno
import functools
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
from cascade_rl.io import atomic_write_json, atomic_write_text, links_below
from cascade_rl.plants import get_plant
from cascade_rl.training.run_lock import RunLock, check_run_dir_free

__all__ = ["BadInput", "Command", "FailedJobs", "error_boundary", "gains_dirname",
           "check_writable", "check_outputs", "check_no_links", "check_policy_input",
           "os_error_line", "refuse_empty_grids", "config_dir_flags", "watch_multirun",
           "refuse_pickle_flags", "EXIT_BAD_INPUT", "REPORT_FILES", "TRAIN_FILES",
           "FAILED_JOB_FILE", "PICKLE_FLAGS"]

#: Exit code of a bad input.
EXIT_BAD_INPUT = 2
#: What a failed multirun job leaves in its job dir (read by :class:`FailedJobs` and the report).
FAILED_JOB_FILE = "job_failed.json"
#: Hydra flags refused by every command: each loads a pickle (which runs code when loaded).
PICKLE_FLAGS = ("--experimental-rerun",)
#: Where each run's Hydra record goes (written by the command, see :meth:`Command.main`).
RECORD_DIR = ".hydra"


class BadInput(Exception):
    """Raised by :func:`error_boundary` (then turned into exit code 2 by the command)."""


@contextlib.contextmanager
def error_boundary() -> Iterator[None]:
    """Turns a bad input into one printed line ``error: ...`` and :class:`BadInput`.

    Bad inputs are :class:`~cascade_rl.config.ConfigError` (any config value),
    ``ValueError`` raised while reading the inputs (a corrupt policy or checkpoint file, a busy
    run dir) and ``OSError`` (a missing input, a full disk, a read-only folder, an output that
    is a folder: :func:`os_error_line` names the file).
    """
    try:
        yield
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        raise BadInput(str(err)) from None
    except OSError as err:
        line = os_error_line(err)
        print(f"error: {line}", file=sys.stderr)
        raise BadInput(line) from None


def os_error_line(err: OSError) -> str:
    """One line for a file error: the file, the reason and its errno name (a project error
    with its own message, e.g. a missing policy file, is its message).

    Examples:
        >>> os_error_line(OSError(errno.ENOSPC, "No space left on device", "out/sweep.json"))
        'cannot write or read out/sweep.json: No space left on device (ENOSPC); outputs are \
written atomically, the previous ones are intact'
    """
    if not err.strerror:
        return str(err)
    name = errno.errorcode.get(err.errno, "")
    where = f" {err.filename}" if err.filename else ""
    return (f"cannot write or read{where}: {err.strerror}{f' ({name})' if name else ''}; "
            "outputs are written atomically, the previous ones are intact")


def refuse_pickle_flags(argv: list[str]) -> None:
    """Refuses a Hydra flag that loads a pickle (:data:`PICKLE_FLAGS`).

    Raises:
        ConfigError: naming the flag.
    """
    for a in argv:
        flag = a.split("=", 1)[0]
        if flag in PICKLE_FLAGS:
            raise ConfigError(f"{flag} is refused: it unpickles its file, and a pickle runs "
                              "code when loaded; rerun with the overrides of the run's "
                              f"{RECORD_DIR}/overrides.yaml instead")


#: Hydra's flags that add a config folder (``--config-dir D``, ``-cd D``, ``--config-dir=D``).
CONFIG_DIR_FLAGS = ("--config-dir", "-cd")


def config_dir_flags(argv: list[str]) -> list[str]:
    """``argv`` with a config-folder flag (:data:`CONFIG_DIR_FLAGS`) turned into the override
    ``hydra.searchpath=[file://D]`` that composes the same config, so that the command line is
    checked before Hydra starts; a folder that is not there is refused.

    Raises:
        ConfigError: naming the flag and the folder.

    Examples:
        >>> config_dir_flags(["-m", "--config-dir", "/nope", "seed=1"])
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid value --config-dir=/nope: allowed an \
existing folder of config files (/nope is not a folder)
    """
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        flag, eq, value = a.partition("=")
        if flag in CONFIG_DIR_FLAGS:
            if not eq:
                if i + 1 >= len(argv):
                    raise ConfigError(f"invalid value {flag}: allowed a folder after it")
                value, i = argv[i + 1], i + 1
            folder = Path(value)
            if not folder.is_dir():
                raise ConfigError(f"invalid value {flag}={value}: allowed an existing folder "
                                  f"of config files ({value} is not a folder)")
            out.append(f"hydra.searchpath=[file://{folder.resolve()}]")
        else:
            out.append(a)
        i += 1
    return out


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
        if existing.is_symlink():  # exists() follows links: this one points nowhere
            fail(key, str(path), f"{allowed} ({existing} is a dangling symlink, to "
                                 f"{os.readlink(existing)})")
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


def check_policy_input(settings, run_dir: Path | None = None) -> None:
    """The default input check of a command: its ``policy`` file (where its settings have one)
    loads as plain data and fits ``env`` (:func:`~cascade_rl.training.checkpoint.
    load_eval_policy`; the plant it names is compared as a string, never imported)."""
    policy = getattr(settings, "policy", None)
    if policy:
        from cascade_rl.policy.file import load_eval_policy

        load_eval_policy(policy, "cpu", env=settings.env)


#: Gain-grid keys an override may not set to an empty mapping (Hydra would merge ``{}`` into the
#: default grid and run it without a word).
GRID_KEYS = ("grid", "gains", "safety.gains")


def _schema_nodes(schema: type | None) -> set[str]:
    """The dotted keys of ``schema``'s nested dataclass nodes (``confidence``, ``eval``,
    ``limits``, ``safety.gains``' parent ``safety``...) and of the config groups (``conf/*/``)."""
    from dataclasses import fields, is_dataclass

    out = {p.name for p in CONF_DIR.iterdir() if p.is_dir()}
    if schema is None:
        return out

    def walk(obj, prefix: str) -> None:
        for f in fields(obj):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                out.add(prefix + f.name)
                walk(value, f"{prefix}{f.name}.")
    walk(schema(), "")
    return out


def refuse_empty_grids(argv: list[str], schema: type | None = None) -> None:
    """Refuses an override that sets a gain grid (:data:`GRID_KEYS`) to ``{}`` or ``[]``, and
    one that deletes (``~confidence``) or empties (``confidence={}``, ``=null``) a config node
    of ``schema`` or a config group: Hydra would run its defaults without a word.

    Raises:
        ConfigError: naming the key.

    Examples:
        >>> refuse_empty_grids(["policy=p.pt", "grid={}"])
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid config value grid={}: allowed a mapping \
gain name -> non-empty list of values, e.g. 'grid.omega_n=[2,6]' (an empty grid would run the \
default one)
        >>> from cascade_rl.config import SweepConfig
        >>> refuse_empty_grids(["~confidence"], SweepConfig)
        Traceback (most recent call last):
        ...
        cascade_rl.config.checks.ConfigError: invalid override ~confidence: deleting the config \
node confidence would run its defaults; set its keys instead (e.g. confidence.level=0.99)
    """
    nodes = _schema_nodes(schema)
    for a in argv:
        key, sep, value = a.lstrip("+~").partition("=")
        empty = "".join(value.split()) in ("{}", "[]")
        if sep and key in GRID_KEYS and empty:
            raise ConfigError(f"invalid config value {key}={value}: allowed a mapping gain name "
                              f"-> non-empty list of values, e.g. '{key}.omega_n=[2,6]' (an "
                              "empty grid would run the default one)")
        if key not in nodes or key in GRID_KEYS:
            continue
        example = _node_example(schema, key)
        if a.startswith("~"):
            raise ConfigError(f"invalid override {a}: deleting the config node {key} would run "
                              f"its defaults; set its keys instead{example}")
        if sep and (empty or value.strip() in ("null", "~", "")):
            raise ConfigError(f"invalid config value {key}={value}: an emptied config node "
                              f"would run its defaults; set its keys instead{example}")


def _node_example(schema, key: str) -> str:
    """`` (e.g. confidence.level=0.99)``: one key of the node ``key`` of ``schema``."""
    from dataclasses import fields, is_dataclass

    node = schema() if schema is not None else None
    for part in key.split("."):
        node = getattr(node, part, None)
    if not is_dataclass(node):
        return f" (or pick an option of the group: {key}=<name>, conf/{key}/)"
    f = fields(node)[0]
    value = getattr(node, f.name)
    if isinstance(value, float) and 0 < value < 1:
        value = 0.99
    return f" (e.g. {key}.{f.name}={value})"


#: The files a report writes in its output folder (``report``, ``sweep report=true``).
REPORT_FILES = ("table.csv", "table.json", "failure_heatmap.png", "tracking_error_heatmap.png",
                "bound_heatmap.png", "certified_heatmap.png")
#: The files training writes in its run dir besides ``output``.
TRAIN_FILES = ("checkpoint.pt", "metrics.json")


def run_subdirs(settings) -> list[str]:
    """The folders a command writes inside its run dir: the ``.hydra`` record and, for training,
    its logger's (``csv``, ``tensorboard``, ``wandb``)."""
    out = [RECORD_DIR]
    backend = getattr(getattr(settings, "logger", None), "backend", "none")
    if hasattr(settings, "resume") and backend != "none":
        out.append(backend)
    return out


def check_no_links(run_dir: Path, paths: list[Path], key: str = "run dir") -> None:
    """Refuses a symlink planted on the way to an output inside ``run_dir`` (a folder such as
    ``.hydra`` or an output's folder: what is written there would land at its target; an
    output file that is a link is replaced when written, its target untouched).

    Raises:
        ConfigError: naming the link and its target.
    """
    for path in paths:
        for link in links_below(run_dir, path):
            if link == path and not path.is_dir():
                continue  # a file link: replaced by the atomic write
            why = (f"{link} is a symlink to {os.readlink(link)}: a command writes only inside "
                   "its run dir, never through a link out of it; remove the link")
            if key in ("run dir", "--results"):
                raise ConfigError(f"{key} {run_dir}: {why}")
            fail(key, str(path), f"a path inside the run dir without a symlink on the way ({why})")


def check_outputs(settings, run_dir: Path, prefix: str = "") -> None:
    """:func:`check_writable` on the run dir and each output file of ``settings``: ``output``,
    ``table``, training's :data:`TRAIN_FILES`, a sweep report's :data:`REPORT_FILES`."""
    check_writable("run dir", run_dir, is_dir=True)
    check_no_links(run_dir, [run_dir / d for d in run_subdirs(settings)])
    for key in ("output", "table"):
        value = getattr(settings, key, None)
        if isinstance(value, str):
            if not value or value.endswith(("/", os.sep)) or Path(value).name in ("", ".", ".."):
                name = type(settings)().__dict__.get(key) or "result.json"
                folder = value.rstrip("/" + os.sep)
                fail(prefix + key, value, "a file name (relative to the run dir) or a file path, "
                     f"not a folder (e.g. {folder + '/' if folder else ''}{name})")
            if (run_dir / value).resolve() == run_dir.resolve():
                fail(prefix + key, value, "a file name (relative to the run dir) or a file path, "
                     "not the run dir itself")
            check_writable(prefix + key, run_dir / value)
            check_no_links(run_dir, [run_dir / value], prefix + key)
    names = TRAIN_FILES if hasattr(settings, "resume") else ()
    if getattr(settings, "report", False):
        names = REPORT_FILES
        run_dir = (run_dir / settings.output).parent
    for name in names:
        check_writable("run dir", run_dir / name)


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


#: The environment variable that tells a launcher's worker process the multirun's pid.
PARENT_ENV = "CASCADE_RL_MULTIRUN_PID"
#: Exit code of a worker that stops because its multirun went away.
EXIT_ORPHANED = 143
_watchdog: list = []


def watch_multirun(poll_s: float = 0.2) -> None:
    """In a launcher's worker process (joblib's loky workers, submitit's local jobs): a daemon
    thread that ends this process within ``poll_s`` of the multirun's own process going away
    (SIGKILL, SIGTERM, a crash: the worker is re-parented, or the pid of :data:`PARENT_ENV` is
    gone), so a killed multirun leaves no worker training on. The job dir is left as it was:
    outputs are written atomically (whole or absent), and the run's ``.lock`` names the dead
    pid (a rerun takes it over and redoes the job). Nothing happens in the multirun's own
    process (the basic launcher) or outside a multirun."""
    import threading
    import time

    pid = int(os.environ.get(PARENT_ENV, "0") or 0)
    if not pid or pid == os.getpid() or _watchdog:
        return
    ppid = os.getppid()

    def gone() -> bool:
        if os.getppid() != ppid:
            return True
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if gone():
                print(f"error: multirun process {pid} is gone: worker {os.getpid()} stops",
                      file=sys.stderr, flush=True)
                os._exit(EXIT_ORPHANED)

    thread = threading.Thread(target=watch, name="cascade_rl-watch-multirun", daemon=True)
    thread.start()
    _watchdog.append(thread)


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
        check (callable, optional): ``check(settings, run_dir)`` (``run_dir`` ``None`` for
            the jobs of a multirun checked before Hydra starts): checks the inputs ``body``
            will read (raising ``ValueError``/``ConfigError``/``OSError``) without writing
            anything; run before Hydra creates the run dir and again before ``body``. Default:
            :func:`check_policy_input`.
    """

    def __init__(self, name: str, body: Callable[[object, Path], None],
                 check: Callable[[object, Path | None], None] | None = None):
        self.name, self.body, self.schema = name, body, COMMANDS[name]
        self.check = check or check_policy_input
        self._record: Callable[[Path], None] | None = None

    def run_from_config(self, cfg: DictConfig, run_dir: str | Path) -> int:
        """Runs on an already composed config; returns the exit code (2 on a bad input, after
        one ``error: ...`` line, nothing written). The run holds ``run_dir``'s lock."""
        self.last_error = None
        run_dir = Path(run_dir)
        try:
            with error_boundary():
                settings = to_settings(cfg, self.schema)
                check_outputs(settings, run_dir)
                check_run_dir_free(run_dir)
                self.check(settings, run_dir)
                lock = RunLock(run_dir)
                lock.acquire()
            try:
                with error_boundary():
                    if self._record is not None:
                        self._record(run_dir)
                    self.body(settings, run_dir)
            finally:
                lock.release()
        except BadInput as err:
            self.last_error = str(err)
            return EXIT_BAD_INPUT
        return 0

    def precheck(self, argv: list[str]) -> None:
        """Composes and validates the command line's configs before Hydra starts (every value
        of a multirun, :func:`jobs_to_check`), then that Hydra's run dir (``hydra.sweep.dir``
        of a multirun) can be written, then the inputs (``check``) and that no other process
        holds the run dir,
        so a bad input is one line and exit 2 before anything is written. Hydra flags that
        load a pickle are refused; command lines with other Hydra flags besides ``-m`` are
        left to Hydra (and checked by :meth:`run_from_config`).

        Raises:
            BadInput: after printing ``error: ...``.
        """
        with error_boundary():
            refuse_pickle_flags(argv)
            argv = config_dir_flags(argv)
        if any(a.startswith("-") and a not in ("-m", "--multirun") for a in argv):
            return
        with error_boundary():
            refuse_empty_grids(argv, self.schema)
            jobs = jobs_to_check(argv)
            multirun = bool({"-m", "--multirun"} & set(argv))
            key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
            hydra_cfg = compose(self.name, jobs[0], hydra_config=True)
            run_dir = Path(OmegaConf.select(hydra_cfg, key))
            every = [to_settings(compose(self.name, o), self.schema) for o in jobs]  # values
            check_writable(key, run_dir, is_dir=True)  # then the outputs, then the inputs
            for settings in every:
                self.check(settings, None if multirun else run_dir)
            if not multirun:
                check_outputs(settings, run_dir)
                check_run_dir_free(run_dir)

    def main(self) -> None:
        """``python -m cascade_rl.<name> [overrides]`` through Hydra (also ``-m`` multiruns).

        Hydra's ``.hydra/`` record (``config.yaml``, ``hydra.yaml``, ``overrides.yaml``) is
        written by the command instead of Hydra: in a run, once the checks pass and the run
        holds its dir; in a multirun job, first (its ``job_failed.json`` sits beside it).
        """
        import hydra
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        try:
            self.precheck(sys.argv[1:])
        except BadInput:
            sys.exit(EXIT_BAD_INPUT)
        user_subdir = any(a.lstrip("+").startswith("hydra.output_subdir=") for a in sys.argv)
        if not user_subdir:  # the command writes the record (below), after its checks
            sys.argv += ["hydra.output_subdir=null", "++hydra.job_logging.handlers.file.delay=true"]

        def record(run_dir: Path, cfg: DictConfig) -> None:
            hc = HydraConfig.get()
            hydra_node = OmegaConf.create({"hydra": OmegaConf.to_container(hc)})
            hydra_node.hydra.output_subdir = RECORD_DIR
            folder = Path(run_dir) / RECORD_DIR  # a real folder: a planted link is replaced
            for name, node in (("config.yaml", cfg), ("hydra.yaml", hydra_node),
                               ("overrides.yaml", hc.overrides.task)):
                atomic_write_text(OmegaConf.to_yaml(node), folder / name, root=run_dir)

        def task(cfg: DictConfig) -> None:
            # the job's config passed on, not kept in a closure cell: a launcher that pickles
            # this function (joblib, submitit) runs it in another process
            hc = HydraConfig.get()
            multirun = hc.mode == RunMode.MULTIRUN
            if multirun:
                watch_multirun()  # a worker process ends with its multirun
            self._record = (None if user_subdir or multirun
                            else functools.partial(record, cfg=cfg))
            if multirun and not user_subdir:
                with contextlib.suppress(OSError):  # a job dir that cannot be written fails
                    record(Path(hc.runtime.output_dir), cfg)  # below, with its reason
            code = self.run_from_config(cfg, hc.runtime.output_dir)
            if code and multirun:  # FailedJobs lists every failed job
                atomic_write_json({"job": hc.job.num, "overrides": list(hc.overrides.task),
                                   "error": self.last_error},
                                  Path(hc.runtime.output_dir) / FAILED_JOB_FILE)
            elif code:
                sys.exit(code)

        task.__name__ = task.__qualname__ = f"{self.name}_main"
        os.environ[PARENT_ENV] = str(os.getpid())  # inherited by a launcher's workers
        _register()
        hydra.main(config_path=str(CONF_DIR), config_name=self.name, version_base=None)(task)()
