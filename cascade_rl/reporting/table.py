"""The report's table: a sweep's or a transfer multirun's results as one grid of rows.

The source is a batched sweep's output (holds ``sweep.json``), a Hydra multirun of
``cascade_rl.transfer`` (holds ``*/transfer.json`` at any depth), or one of those JSON files.
Both give the same :class:`Table` (rows keyed as the plant's
:func:`~cascade_rl.evaluation.grid_rows.grid_keys`), written as ``table.csv`` and
``table.json`` (``{"source", "settings", "reduced", "grid", "missing", "warnings"}``). Gain
pairs of a multirun without a result (a failed or deleted job) are listed under
``"missing"``. Everything comes from the result files (the gain names and the plant's labels
are in their ``"settings"``), so no plant code is needed.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from cascade_rl.evaluation.grid_rows import FIGURE_KEYS, REDUCED_KEYS
from cascade_rl.evaluation.jobs import reduced_block
from cascade_rl.io import atomic_write_json, atomic_write_text, read_json_file
from cascade_rl.safety.certificate_rows import certificate_problem, plan_problem
from cascade_rl.safety.certificate_rows import joint_rows as _joint
from cascade_rl.validation import result_number_problem

__all__ = ["ReportError", "Table", "collect", "write_table", "format_cell", "table_axes",
           "gains_of", "row_key", "sorted_rows"]

#: Settings that legitimately differ between the jobs of one multirun (besides the gains).
_PER_JOB = ("wall_time_s",)


class ReportError(ValueError):
    """Nothing to report: no such dir, or no sweep/transfer results in it."""


@dataclass
class Table:
    """The aggregated grid.

    Attributes:
        rows: one dict per gain pair (keys :attr:`keys`), sorted by the gains.
        missing: the gains of expected pairs without a result.
        settings: the run settings (a multirun's first job's, less its own gains and time).
        reduced: the reduced-model figures (``sweep.json``'s ``"reduced"`` block).
        source: ``"sweep"`` or ``"multirun"``.
        warnings: problems found while aggregating (duplicates, unreadable files, ...).
    The gain names (:attr:`gains`) and axis labels come from ``settings["gain_names"]`` and
    ``settings["labels"]`` (older files without them: the first two keys of a row).
    """

    rows: list[dict]
    missing: list[dict] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    reduced: dict = field(default_factory=dict)
    source: str = "sweep"
    warnings: list[str] = field(default_factory=list)

    @property
    def gains(self) -> tuple[str, str]:
        """The two gain names (x axis, y axis)."""
        names = self.settings.get("gain_names")
        return tuple(names) if names else gains_of(self.rows, self.missing)

    @property
    def labels(self) -> dict:
        """Axis labels and tracking-error title/unit (the plant's, from the settings)."""
        labels = dict(self.settings.get("labels") or {})
        labels.setdefault("gains", list(self.gains))
        labels.setdefault("tracking_title", "mean tracking error")
        labels.setdefault("tracking_unit", "")
        return labels

    @property
    def keys(self) -> tuple[str, ...]:
        """The columns of a row: the gain names, then the grid row's other keys."""
        return tuple(self.gains) + FIGURE_KEYS

    def to_json(self) -> dict:
        return {"source": self.source, "settings": self.settings, "reduced": self.reduced,
                "grid": self.rows, "missing": self.missing, "warnings": self.warnings}


def _key(g1, g2) -> tuple[float, float]:
    return (round(float(g1), 9), round(float(g2), 9))


def row_key(row: dict, gains: tuple[str, str]) -> tuple[float, float]:
    return _key(row[gains[0]], row[gains[1]])


def gains_of(rows, missing=()) -> tuple[str, str]:
    """The gain names of rows (their first two keys, as every grid row starts with them)."""
    for r in (*rows, *missing):
        if isinstance(r, dict) and len(r) >= 2:
            return tuple(list(r)[:2])
    raise ReportError("no rows with two gains: cannot tell the gain names")


def _row_problem(row, gains) -> str | None:
    """What is wrong with a grid row read from a file (``None``: nothing): not a mapping, a
    gain that is not a finite number, a value that is not a number, bool, null or (for the
    ``*_reason`` keys) a string."""
    if not isinstance(row, dict):
        return f"a {type(row).__name__}, not a mapping"
    for g in gains:
        v = row.get(g)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            return f"{g}={v!r}: a gain must be a finite number"
    for k in FIGURE_KEYS:
        v = row.get(k)
        if v is not None and not isinstance(v, (bool, int, float)) and not (
                isinstance(v, str) and k.endswith("_reason")):
            return f"{k}={v!r}: a number, a boolean or null is needed"
    return result_number_problem(row)


def sorted_rows(rows: list[dict], gains: tuple[str, str]) -> list[dict]:
    return sorted(rows, key=lambda r: row_key(r, gains))


# ----------------------------------------------------------------------------- aggregation
def collect(source: str | Path) -> Table:
    """Reads a sweep (``sweep.json``) or a transfer multirun (``*/transfer.json``) into a table.

    Args:
        source: a dir holding ``sweep.json``, a dir with ``transfer.json`` files at any depth
            (a ``sweep.json`` wins when both are there), or one such JSON file.

    Raises:
        ReportError: ``source`` does not exist or holds no results.
    """
    source = Path(source)
    if not source.exists():
        raise ReportError(f"no such file or directory: {source}")
    if not source.is_dir():
        doc = _read_json(source, strict=True)
        if doc is None or not ("grid" in doc or "result" in doc):
            raise ReportError(f"{source} is not a sweep.json or transfer.json")
        if "grid" in doc:
            return _from_sweep(doc, source)
        return _from_multirun(source.parent, [source])
    if (source / "sweep.json").exists() or (source / "sweep.json").is_symlink():
        doc = _read_json(source / "sweep.json", strict=True)
        if doc is None or "grid" not in doc:
            raise ReportError(f"{source / 'sweep.json'} is unreadable or has no 'grid'")
        return _from_sweep(doc, source / "sweep.json")
    files = sorted(source.rglob("transfer.json"))
    if not files:
        raise ReportError(f"{source} holds no sweep.json and no transfer.json (at any depth): "
                          "nothing to report")
    return _from_multirun(source, files)


def _read_json(path: Path, strict: bool = False) -> dict | None:
    """A JSON mapping read with bounds (:func:`cascade_rl.io.read_json_file`), or ``None``;
    ``strict``: a file that cannot be read raises :class:`ReportError` saying why."""
    try:
        doc = read_json_file(path)
    except (OSError, ValueError) as err:
        if strict:
            raise ReportError(str(err) if isinstance(err, ValueError) else
                              f"cannot read {path}: {err.strerror or err}") from None
        return None
    return doc if isinstance(doc, dict) else None


def _from_sweep(doc: dict, path: Path | str = "sweep.json") -> Table:
    settings, reduced = doc.get("settings"), doc.get("reduced")
    table = Table([], settings=settings if isinstance(settings, dict) else {},
                  reduced=reduced if isinstance(reduced, dict) else {}, source="sweep")
    grid = doc["grid"] if isinstance(doc["grid"], list) else []
    rows = [r for r in grid if isinstance(r, dict)]
    if not rows:
        raise ReportError(f"the 'grid' of {path} holds no rows")
    problem = result_number_problem(table.reduced)
    if problem:
        raise ReportError(f"{path}: the 'reduced' block is malformed ({problem})")
    names = table.settings.get("gain_names")
    if names and (not isinstance(names, list) or len(names) != 2
                  or not all(isinstance(n, str) for n in names)):
        raise ReportError(f"{path}: settings.gain_names={names!r}: two gain names are needed")
    if not names:
        table.settings = {**table.settings, "gain_names": list(gains_of(rows))}
    problem = plan_problem(table.settings)
    labels = table.settings.get("labels")
    if labels is not None and not isinstance(labels, dict):
        problem = f"settings.labels={labels!r}: a mapping of axis labels is needed"
    if problem:
        raise ReportError(f"{path}: {problem}")
    cache: dict = {}
    for i, row in enumerate(grid):
        problem = _row_problem(row, table.gains) or certificate_problem(row, table.settings,
                                                                        cache=cache)
        if problem:
            raise ReportError(f"{path}: grid row {i} is malformed ({problem})")
    cert = table.settings.get("certificate")
    if table.settings.get("design") == "adaptive" and cert.get("episodes") is not None:
        spent = sum(int(r.get("certificate_episodes") or 0) for r in rows)
        if spent != cert["episodes"] and not table.settings.get("shard"):
            raise ReportError(f"{path}: settings.certificate.episodes={cert['episodes']}: not "
                              f"the rows' certificate_episodes, {spent} in all")
    table.rows = sorted_rows([{k: r.get(k) for k in table.keys} for r in rows], table.gains)
    return table


def _from_multirun(root: Path, files: list[Path]) -> Table:
    warnings: list[str] = []
    found: dict[tuple, dict] = {}
    settings: dict | None = None
    reduced: dict | None = None
    g: tuple[str, str] | None = None
    for path in files:
        doc = _read_json(path)
        if doc is None or not isinstance(doc.get("result"), dict):
            warnings.append(f"unreadable transfer result skipped: {path}")
            continue
        res, job = doc["result"], doc.get("settings", {})
        job = job if isinstance(job, dict) else {}
        names = job.get("gain_names")
        if g is None and isinstance(names, list) and len(names) == 2:
            g = tuple(str(n) for n in names)
        g = g or gains_of([res])
        if any(k not in res for k in g):
            warnings.append(f"result of another plant (gains other than {list(g)}) skipped: "
                            f"{path}")
            continue
        problem = _row_problem(res, g) or plan_problem(job) or certificate_problem(res, job)
        if problem:
            warnings.append(f"malformed transfer result skipped ({problem}): {path}")
            continue
        key = row_key(res, g)
        if key in found:
            warnings.append(f"duplicate result for {g[0]}={res[g[0]]:g} "
                            f"{g[1]}={res[g[1]]:g} skipped: {path}")
            continue
        found[key] = {k: res.get(k) for k in (*g, *FIGURE_KEYS)}
        job = {k: v for k, v in job.items() if k not in (*_PER_JOB, *g)}
        red = {k: res.get(k) for k in REDUCED_KEYS}
        if settings is None:
            settings, reduced = job, red
        else:
            diff = sorted(k for k in set(settings) | set(job) if settings.get(k) != job.get(k))
            if diff:
                warnings.append(f"{path} has other settings than the first job: {diff}")
            if red != reduced:
                warnings.append(f"{path} has other reduced-model figures than the first job")
    for path in sorted(root.rglob("job_failed.json")):  # written by cascade_rl.cli
        failed = _read_json(path) or {}
        warnings.append(f"job {failed.get('job', path.parent.name)} failed "
                        f"({' '.join(failed.get('overrides', []))}): {failed.get('error')}")
    for cfg_path in sorted(root.rglob(".hydra/hydra.yaml")):  # a transfer job that started
        job = cfg_path.parent.parent
        if _job_name(cfg_path) == "transfer" and not (job / "transfer.json").exists() \
                and not (job / "job_failed.json").exists():
            warnings.append(f"job {job.relative_to(root)} is incomplete: it started (its "
                            ".hydra config is there) but wrote no transfer.json and no "
                            "job_failed.json (killed, or still running)")
    if not found:
        raise ReportError(f"no readable transfer.json under {root}")
    expected = _expected_pairs(root, found, warnings, g)
    missing = [{g[0]: w, g[1]: z} for (w, z) in sorted(expected - set(found))]
    settings = {**(settings or {}), "gain_names": list(g)}
    rows = _joint(list(found.values()), settings)
    return Table(sorted_rows(rows, g), missing, settings,
                 reduced_block(reduced, settings.get("delta", math.nan)), "multirun", warnings)


def _job_name(hydra_yaml: Path) -> str | None:
    """``hydra.job.name`` of a job's ``.hydra/hydra.yaml`` (``None``: unreadable)."""
    try:
        return str(OmegaConf.load(hydra_yaml).hydra.job.name)
    except Exception:  # a damaged or hand-written file: not judged here
        return None


def _expected_pairs(root: Path, found: dict, warnings: list[str],
                    gains: tuple[str, str]) -> set[tuple]:
    """The pairs a multirun was asked for: from its ``multirun.yaml`` sweep overrides (or, if
    none can be read, the product of the gains seen) and from every job's ``.hydra`` config."""
    expected: set[tuple] = set()
    grids = [_grid_of_multirun(p, warnings, gains) for p in root.rglob("multirun.yaml")]
    grids = [g for g in grids if g]
    for grid in grids:
        expected |= grid
    if not grids:
        ws = {k[0] for k in found}
        zs = {k[1] for k in found}
        expected |= {(w, z) for w in ws for z in zs}
    for cfg_path in root.rglob(".hydra/config.yaml"):
        try:
            il = OmegaConf.load(cfg_path).get("inner_loop", {})
            expected.add(row_key(il, gains))
        except Exception:  # not a transfer job's config
            continue
    return expected | set(found)


def _grid_of_multirun(path: Path, warnings: list[str], gains: tuple[str, str]) -> set[tuple]:
    """The product of the two ``gains`` of a Hydra ``multirun.yaml`` (the task overrides +
    defaults)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        cfg = OmegaConf.load(path)
        overrides = OverridesParser.create().parse_overrides(list(cfg.hydra.overrides.task))
        values = {k: [cfg.inner_loop[k]] for k in gains}
        for o in overrides:
            name = o.key_or_group.removeprefix("inner_loop.")
            if o.key_or_group in tuple(f"inner_loop.{k}" for k in gains):
                values[name] = list(o.sweep_iterator()) if o.is_sweep_override() else [o.value()]
        return {_key(w, z) for w in values[gains[0]] for z in values[gains[1]]}
    except Exception as err:  # glob sweeps, hand-edited files, ...
        warnings.append(f"cannot read the grid of {path}: {err}")
        return set()


# ---------------------------------------------------------------------------------- output
def format_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def write_table(table: Table, out_dir: str | Path) -> tuple[Path, Path]:
    """Writes ``table.csv`` (columns :attr:`Table.keys`, empty cell = null) and ``table.json``."""
    out_dir = Path(out_dir)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(table.keys)
    for row in table.rows:
        writer.writerow([format_cell(row.get(k)) for k in table.keys])
    atomic_write_text(buf.getvalue(), out_dir / "table.csv")
    atomic_write_json(table.to_json(), out_dir / "table.json")
    return out_dir / "table.csv", out_dir / "table.json"


def table_axes(table: Table, gains=None) -> tuple[list[float], list[float]]:
    gains = gains or table.gains
    keys = [row_key(r, gains) for r in table.rows]
    keys += [row_key(m, gains) for m in table.missing]
    return sorted({k[0] for k in keys}), sorted({k[1] for k in keys})
