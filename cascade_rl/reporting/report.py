"""The report of a sweep or of a transfer multirun: table, heatmaps, tracking.

The source is a batched sweep's output (holds ``sweep.json``), a Hydra multirun of
``cascade_rl.transfer`` (holds ``*/transfer.json`` at any depth), or one of those JSON files.
Both give the same table (rows keyed as the plant's
:func:`~cascade_rl.evaluation.gain_grid.grid_keys`), written as ``table.csv`` and
``table.json`` (``{"source", "settings", "reduced", "grid", "missing", "warnings"}``), and three
heatmaps (the first gain on x, the second on y, cells annotated):
``failure_heatmap.png`` (paper Fig. 1), ``tracking_error_heatmap.png`` (Fig. 2) and
``bound_heatmap.png`` (Theorem 1's bound, analytic and fitted, against the measured
``1 - p_fail``; vacuous cells hatched grey). Gain pairs of a multirun without a result (a failed
or deleted job) are listed under ``"missing"``, printed and drawn as "missing" cells.

The report reads everything it needs from the result files (the gain names and the plant's
labels are in their ``"settings"``), so it needs no plant code. With a logger it also logs the
table, the images and summary scalars through :func:`cascade_rl.tracking.make_logger` (the
report of a multirun joins its jobs' wandb group).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

from cascade_rl.config.schema import LoggerConfig
from cascade_rl.evaluation.gain_grid import FIGURE_KEYS, REDUCED_KEYS
from cascade_rl.evaluation.jobs import reduced_block
from cascade_rl.io import atomic_write, atomic_write_json, atomic_write_text, read_json_file
from cascade_rl.validation import result_number_problem

__all__ = [
    "ReportError", "Table", "collect", "write_table", "format_grid", "plot_heatmap",
    "plot_bound_heatmap", "log_report", "build_report",
]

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
        return tuple(names) if names else _gains_of(self.rows, self.missing)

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


def _row_key(row: dict, gains: tuple[str, str]) -> tuple[float, float]:
    return _key(row[gains[0]], row[gains[1]])


def _gains_of(rows, missing=()) -> tuple[str, str]:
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


def _sorted(rows: list[dict], gains: tuple[str, str]) -> list[dict]:
    return sorted(rows, key=lambda r: _row_key(r, gains))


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
        table.settings = {**table.settings, "gain_names": list(_gains_of(rows))}
    for i, row in enumerate(grid):
        problem = _row_problem(row, table.gains)
        if problem:
            raise ReportError(f"{path}: grid row {i} is malformed ({problem})")
    table.rows = _sorted([{k: r.get(k) for k in table.keys} for r in rows], table.gains)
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
        g = g or _gains_of([res])
        if any(k not in res for k in g):
            warnings.append(f"result of another plant (gains other than {list(g)}) skipped: "
                            f"{path}")
            continue
        problem = _row_problem(res, g)
        if problem:
            warnings.append(f"malformed transfer result skipped ({problem}): {path}")
            continue
        key = _row_key(res, g)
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
    if not found:
        raise ReportError(f"no readable transfer.json under {root}")
    expected = _expected_pairs(root, found, warnings, g)
    missing = [{g[0]: w, g[1]: z} for (w, z) in sorted(expected - set(found))]
    settings = {**(settings or {}), "gain_names": list(g)}
    return Table(_sorted(list(found.values()), g), missing, settings,
                 reduced_block(reduced, settings.get("delta", math.nan)), "multirun", warnings)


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
            expected.add(_row_key(il, gains))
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
def _cell(value) -> str:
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
        writer.writerow([_cell(row.get(k)) for k in table.keys])
    atomic_write_text(buf.getvalue(), out_dir / "table.csv")
    atomic_write_json(table.to_json(), out_dir / "table.json")
    return out_dir / "table.csv", out_dir / "table.json"


def _axes(table: Table, gains=None) -> tuple[list[float], list[float]]:
    gains = gains or table.gains
    keys = [_row_key(r, gains) for r in table.rows]
    keys += [_row_key(m, gains) for m in table.missing]
    return sorted({k[0] for k in keys}), sorted({k[1] for k in keys})


def format_grid(rows: list[dict], key: str, title: str, missing: list[dict] = ()) -> str:
    """A text matrix of ``key`` for the console: the second gain's values as rows (top =
    largest), the first gain's as columns (the gains are the rows' first two keys)."""
    gains = _gains_of(rows, missing)
    table = Table(_sorted(rows, gains), list(missing))
    ws, zs = _axes(table, gains)
    cells = {_row_key(r, gains): r for r in rows}
    corner = f"{gains[1]}\\{gains[0]}"
    lines = [f"{title} (rows {gains[1]}, columns {gains[0]}):",
             f"{corner:<7} " + " ".join(f"{w:>6g}" for w in ws)]
    for z in reversed(zs):
        out = []
        for w in ws:
            r = cells.get((w, z))
            v = None if r is None else r.get(key)
            out.append("  miss" if r is None else "  div." if r.get("diverged")
                       else "     -" if v is None else f"{v:6.3g}")
        lines.append(f"{z:>7g} " + " ".join(out))
    return "\n".join(lines)


#: The routes of the transfer bound: (name, grid key); docs/certify.md.
BOUND_ROUTES = (("analytic", "bound"), ("fitted", "bound_fit"), ("coupling-TV", "bound_tv"),
                ("coupling", "bound_coupling"))


def bound_summary(rows: list[dict]) -> str:
    """One console line: per route of the bound, the non-vacuous pairs and the best bound.

    Examples:
        >>> bound_summary([{"omega_n": 2.0, "zeta": 0.5, "bound_coupling": 0.61}])
        'P(safe) lower bounds, non-vacuous pairs (best): analytic 0/1; fitted 0/1; \
coupling-TV 0/1; coupling 1/1 (0.61 at 2, 0.5)'
    """
    parts = []
    for name, key in BOUND_ROUTES:
        ok = [r for r in rows if r.get(key) is not None]
        text = f"{name} {len(ok)}/{len(rows)}"
        if ok:
            best = max(ok, key=lambda r: r[key])
            g = list(best)[:2]
            text += f" ({best[key]:.3g} at {best[g[0]]:g}, {best[g[1]]:g})"
        parts.append(text)
    return "P(safe) lower bounds, non-vacuous pairs (best): " + "; ".join(parts)


def _grids(table: Table, key: str):
    import numpy as np

    ws, zs = _axes(table)
    value = np.full((len(zs), len(ws)), np.nan)
    status = np.full((len(zs), len(ws)), "missing", dtype=object)
    for r in table.rows:
        w, z = _row_key(r, table.gains)
        i, j = zs.index(z), ws.index(w)
        v = r.get(key)
        value[i, j] = np.nan if v is None else float(v)
        status[i, j] = "diverged" if r.get("diverged") else "ok"
    return ws, zs, value, status


def _frame(ax, ws, zs, title: str, labels) -> None:
    ax.set_xticks(range(len(ws)), [f"{w:g}" for w in ws])
    ax.set_yticks(range(len(zs)), [f"{z:g}" for z in zs])
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)


def _is_dark(rgba) -> bool:
    """Whether a cell colour needs white text (relative luminance below one half)."""
    r, g, b = rgba[:3]
    return 0.299 * r + 0.587 * g + 0.114 * b < 0.5


def _grey(ax, i: int, j: int, hatch: str | None = None) -> None:
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.85", edgecolor="0.55",
                           hatch=hatch, linewidth=0.5))


def plot_heatmap(table: Table, key: str, path: str | Path, *, title: str, label: str,
                 cmap: str = "Reds", vmin: float | None = None, vmax: float | None = None,
                 log: bool = False, outline: str | None = None) -> Path:
    """One annotated heatmap of ``key`` (first gain on x, second on y) saved as a PNG; cells
    whose boolean entry ``outline`` is true get a thick green frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize

    ws, zs, value, status = _grids(table, key)
    finite = value[np.isfinite(value)]
    positive = finite[finite > 0]
    if log and positive.size and positive.max() > 20 * positive.min():
        norm = LogNorm(positive.min(), positive.max())
    else:
        lo = vmin if vmin is not None else (finite.min() if finite.size else 0.0)
        hi = vmax if vmax is not None else (finite.max() if finite.size else 1.0)
        norm = Normalize(lo, hi if hi > lo else lo + 1.0)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 + 0.85 * len(ws)), max(3.2, 1.0 + 0.6 * len(zs))),
                           constrained_layout=True)
    image = ax.imshow(np.ma.masked_invalid(value), origin="lower", cmap=cmap, norm=norm,
                      aspect="auto")
    for i in range(len(zs)):
        for j in range(len(ws)):
            v = value[i, j]
            if status[i, j] == "missing" or not np.isfinite(v):
                _grey(ax, i, j)
                text = "missing" if status[i, j] == "missing" else (
                    "diverged" if status[i, j] == "diverged" else "n/a")
                ax.text(j, i, text, ha="center", va="center", fontsize=7, color="0.2")
                continue
            dark = _is_dark(image.cmap(norm(max(v, norm.vmin))))
            text = f"{v:.2f}" if key.endswith("probability") else f"{v:.2g}"
            if status[i, j] == "diverged":
                text = f"div.\n{text}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7,
                    color="white" if dark else "black")
    if outline is not None:
        from matplotlib.patches import Rectangle

        _, _, flag, _ = _grids(table, outline)
        for i, j in zip(*np.nonzero(flag == 1.0)):
            ax.add_patch(Rectangle((j - 0.46, i - 0.46), 0.92, 0.92, fill=False,
                                   edgecolor="tab:green", linewidth=2.5))
    _frame(ax, ws, zs, title, table.labels["gains"])
    fig.colorbar(image, ax=ax, label=label)
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return Path(path)


def plot_bound_heatmap(table: Table, path: str | Path) -> Path:
    """Lower bounds on P(safe) vs the measured ``1 - p_fail``: Theorem 1 analytic and fitted,
    and the coupling bound (docs/certify.md)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ws, zs, safe, status = _grids(table, "safe_probability")
    size = (max(15.0, 3.7 + 2.55 * len(ws)), max(3.5, 1.2 + 0.65 * len(zs)))
    fig, axes = plt.subplots(1, 3, figsize=size,
                             constrained_layout=True, squeeze=False)
    for ax, key, name in zip(axes[0], ("bound", "bound_fit", "bound_coupling"),
                             ("analytic (Lyapunov) alpha, beta", "fitted alpha, beta",
                              "coupling (likelihood ratio, with sampling error)")):
        _, _, bound, _ = _grids(table, key)
        image = ax.imshow(np.ma.masked_invalid(bound), origin="lower", cmap="Greens",
                          vmin=0.0, vmax=1.0, aspect="auto")
        for i in range(len(zs)):
            for j in range(len(ws)):
                if status[i, j] == "missing":
                    _grey(ax, i, j)
                    ax.text(j, i, "missing", ha="center", va="center", fontsize=7)
                    continue
                s = f"1-p={safe[i, j]:.2f}"
                if not np.isfinite(bound[i, j]):
                    _grey(ax, i, j, hatch="///")
                    ax.text(j, i, f"vacuous\n{s}", ha="center", va="center", fontsize=6.5,
                            color="0.15", bbox={"facecolor": "0.85", "edgecolor": "none",
                                                "pad": 0.5})
                    continue
                above = bound[i, j] > safe[i, j]  # would contradict the theorem (or sampling)
                dark = _is_dark(image.cmap(image.norm(bound[i, j])))
                ax.text(j, i, f"B={bound[i, j]:.2f}\n{s}", ha="center", va="center",
                        fontsize=6.5, color="red" if above else ("white" if dark else "black"))
        _frame(ax, ws, zs, f"bound B, {name}", table.labels["gains"])
        fig.colorbar(image, ax=ax, label="lower bound on P(safe)")
    n = table.settings.get("num_initial_states", "N")
    fig.suptitle(f"P(safe) >= B (Theorem 1; coupling) vs the measured safe probability 1-p "
                 f"({n} episodes)")
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------------- logging
def _summary(table: Table) -> dict:
    rows = table.rows
    p = [r["failure_probability"] for r in rows]
    te = [r["tracking_error"] for r in rows if r["tracking_error"] is not None]
    return {
        "report/num_pairs": len(rows), "report/num_missing": len(table.missing),
        "report/num_failing_pairs": sum(x > 0 for x in p),
        "report/max_failure_probability": max(p) if p else math.nan,
        "report/mean_tracking_error": sum(te) / len(te) if te else math.nan,
        "report/num_diverged": sum(bool(r["diverged"]) for r in rows),
        "report/num_vacuous_bounds": sum(bool(r["bound_vacuous"]) for r in rows),
        "report/num_vacuous_fitted_bounds": sum(bool(r["bound_fit_vacuous"]) for r in rows),
    }


def log_report(logger, table: Table, images: dict[str, Path]) -> None:
    """Logs the table, the images and summary scalars to a TorchRL logger (``None``: nothing).

    wandb: a ``wandb.Table`` (``report/grid``) and ``wandb.Image`` s; TensorBoard: the images
    via ``add_image`` and the table as text; CSV: the summary scalars only.
    """
    if logger is None:
        return
    from torchrl.record.loggers import TensorboardLogger, WandbLogger

    from cascade_rl.tracking import log_metrics

    log_metrics(logger, _summary(table), step=0)
    keys = table.keys
    data = [[r.get(k) for k in keys] for r in table.rows]
    if isinstance(logger, WandbLogger):
        import wandb

        payload = {"report/grid": wandb.Table(columns=list(keys), data=data)}
        payload.update({f"report/{name}": wandb.Image(str(p)) for name, p in images.items()})
        logger.experiment.log(payload)
    elif isinstance(logger, TensorboardLogger):
        import matplotlib.image as mpimg

        for name, p in images.items():
            logger.experiment.add_image(f"report/{name}", mpimg.imread(str(p))[..., :3],
                                        global_step=0, dataformats="HWC")
        header = "| " + " | ".join(keys) + " |\n|" + "---|" * len(keys) + "\n"
        body = "".join("| " + " | ".join(_cell(c) for c in row) + " |\n" for row in data)
        logger.experiment.add_text("report/grid", header + body, global_step=0)


def _multirun_group(root: Path) -> str | None:
    """The wandb group the jobs of the multirun under ``root`` logged to (from its
    ``multirun.yaml``), ``None`` if it cannot be read."""
    from cascade_rl.tracking import sweep_group

    root = root if root.is_dir() else root.parent
    for path in sorted(root.rglob("multirun.yaml")):
        try:
            cfg = OmegaConf.load(path)
            return sweep_group(cfg.hydra.job.name, path.parent)
        except Exception:  # hand-edited or partial file
            continue
    return None


# ------------------------------------------------------------------------------------ main
def build_report(source: str | Path, out_dir: str | Path | None = None, *,
                 logger_cfg: LoggerConfig | None = None, config: dict | None = None) -> dict:
    """Collects ``source``, writes the table and the three heatmaps to ``out_dir`` and logs them.

    Args:
        source: see :func:`collect`.
        out_dir: where to write; defaults to ``source`` (its folder for a file).

    Keyword Args:
        logger_cfg (LoggerConfig, optional): tracking backend (``None`` or ``"none"``: no logging).
        config (dict, optional): the config attached to the tracked run (the sweep passes its
            full config; default: the table's settings and source).

    The report of a transfer multirun joins the wandb group of its jobs
    (:func:`cascade_rl.tracking.sweep_group`) unless ``logger_cfg.group`` is set.

    Returns:
        ``{"table": Table, "files": {name: Path}}``.

    Raises:
        ReportError: nothing to report in ``source``.
    """
    from cascade_rl.tracking import finish, make_logger

    table = collect(source)
    src = Path(source)
    out_dir = Path(out_dir) if out_dir is not None else (src if src.is_dir() else src.parent)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = write_table(table, out_dir)
    images = {
        "failure_heatmap": plot_heatmap(
            table, "failure_probability", out_dir / "failure_heatmap.png",
            title="failure probability (full-order closed loop)", label="failure probability",
            cmap="Reds", vmin=0.0, vmax=1.0),
        "tracking_error_heatmap": plot_heatmap(
            table, "tracking_error", out_dir / "tracking_error_heatmap.png",
            title=table.labels["tracking_title"], label=table.labels["tracking_unit"],
            cmap="viridis", log=True),
        "bound_heatmap": plot_bound_heatmap(table, out_dir / "bound_heatmap.png"),
    }
    if any(r.get("failure_upper") is not None for r in table.rows):
        level = table.settings.get("confidence_level", 0.95)
        target = table.settings.get("target_failure", 0.01)
        certified = sum(bool(r.get("certified")) for r in table.rows)
        images["certified_heatmap"] = plot_heatmap(
            table, "failure_upper", out_dir / "certified_heatmap.png",
            title=f"certified (green): {level:.0%} upper bound on failure <= {target:g}; "
                  f"{certified} of {len(table.rows)} pairs", label="upper confidence bound",
            cmap="Reds", vmin=0.0, vmax=1.0, outline="certified")
    for w in table.warnings:
        print(f"warning: {w}")
    if table.missing:
        g = table.gains
        names = ", ".join(f"({g[0]}={m[g[0]]:g}, {g[1]}={m[g[1]]:g})" for m in table.missing)
        print(f"missing gain pairs ({len(table.missing)}): {names}")
    print(format_grid(table.rows, "failure_probability", "failure probability", table.missing))
    print(f"wrote {csv_path}, {json_path} and {', '.join(p.name for p in images.values())} "
          f"in {out_dir}")
    if logger_cfg is not None and logger_cfg.backend != "none":
        try:
            if config is None:
                config = {"source": str(Path(source).resolve()), "settings": table.settings}
            logger = make_logger(logger_cfg, out_dir, "report", config,
                                 group=_multirun_group(src) if table.source == "multirun" else None)
        except ImportError as err:  # e.g. tensorboard not installed
            raise ReportError(f"cannot log to {logger_cfg.backend}: {err} (the table and the "
                              f"heatmaps are written in {out_dir})") from err
        try:
            log_report(logger, table, images)
        finally:
            finish(logger)
    return {"table": table, "files": {"table.csv": csv_path, "table.json": json_path,
                                      **{f"{k}.png": v for k, v in images.items()}}}
