"""The report of a sweep or of a transfer multirun: table, heatmaps, tracking.

:func:`build_report` reads the results (:func:`~cascade_rl.reporting.table.collect`), writes
``table.csv`` and ``table.json`` (:mod:`cascade_rl.reporting.table`) and the heatmaps
(:mod:`cascade_rl.reporting.heatmaps`): ``certified_heatmap.png`` first (the main picture:
each pair's upper confidence bound on failure, the certified region framed in green, the
statement it makes in the title), ``failure_heatmap.png`` (paper Fig. 1),
``tracking_error_heatmap.png`` (Fig. 2) and, where some pair has a non-vacuous bound,
``bound_heatmap.png`` (the bounds on P(safe) against the measured ``1 - p_fail``; where
every pair's bound is vacuous, one line says why instead). Console text is in
:mod:`cascade_rl.reporting.console`. With a logger it also logs the table, the images and
summary scalars through :func:`cascade_rl.tracking.make_logger` (the report of a multirun joins
its jobs' wandb group).

The public names of the three modules stay importable from here.
"""

from __future__ import annotations

import math
from pathlib import Path

from omegaconf import OmegaConf

from cascade_rl.config import LoggerConfig
from cascade_rl.reporting.console import format_grid
from cascade_rl.reporting.heatmaps import (
    plot_bound_heatmap,
    plot_heatmap,
    vacuous_bound_note,
)
from cascade_rl.reporting.table import ReportError, Table, collect, format_cell, write_table

__all__ = ["log_report", "build_report"]


# --------------------------------------------------------------------------------- logging
def _summary(table: Table) -> dict:
    rows = table.rows
    p = [r["failure_probability"] for r in rows]
    te = [r["tracking_error"] for r in rows if r["tracking_error"] is not None]
    return {
        "report/num_pairs": len(rows), "report/num_missing": len(table.missing),
        "report/num_failing_pairs": sum(x > 0 for x in p),
        "report/num_certified_pairs": sum(bool(r.get("certified")) for r in rows),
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
        body = "".join("| " + " | ".join(format_cell(c) for c in row) + " |\n" for row in data)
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


def _certified_title(table: Table) -> str:
    """The certified heatmap's title: the count and the statement it makes."""
    s = table.settings
    level, target = s.get("confidence_level", 0.95), s.get("target_failure", 0.01)
    certified = sum(bool(r.get("certified")) for r in table.rows)
    joint = s.get("region") == "joint"
    how = (f"jointly over {len(table.rows)} pairs ({s.get('correction') or 'Bonferroni'})"
           if joint else "per pair")
    looks = len((s.get("certificate") or {}).get("sizes") or ())
    if s.get("design") == "adaptive" and looks:
        how += f", adaptive design ({looks} looks, error spending)"
    return (f"certified (green): {certified} of {len(table.rows)} pairs, failure <= {target:g} "
            f"at {level:.0%} {how}\nsimulated closed loop, initial conditions from the "
            "evaluation distribution" + _plant_line(s))


def _plant_line(settings: dict) -> str:
    """The title line naming a declared mismatch (``""`` for the nominal plant)."""
    m = settings.get("mismatch") or {}
    if not m or m.get("nominal", True):
        return ""
    import textwrap

    text = m["description"].split("; each episode")[0]
    return "\n" + textwrap.fill(f"plant drawn per episode: {text}", 90)


# ------------------------------------------------------------------------------------ main
def build_report(source: str | Path, out_dir: str | Path | None = None, *,
                 logger_cfg: LoggerConfig | None = None, config: dict | None = None,
                 echo: bool = True) -> dict:
    """Collects ``source``, writes the table and the heatmaps to ``out_dir`` and logs them.

    Args:
        source: see :func:`collect`.
        out_dir: where to write; defaults to ``source`` (its folder for a file).

    Keyword Args:
        logger_cfg (LoggerConfig, optional): tracking backend (``None`` or ``"none"``: no logging).
        config (dict, optional): the config attached to the tracked run (the sweep passes its
            full config; default: the table's settings and source).
        echo (bool): print the failure-probability grid and, without a bound heatmap, the
            line saying why (``False`` where the caller has printed them, as the sweep does).
            Defaults to ``True``.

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
    images = {}
    if any(r.get("failure_upper") is not None for r in table.rows):
        images["certified_heatmap"] = plot_heatmap(
            table, "failure_upper", out_dir / "certified_heatmap.png",
            title=_certified_title(table), label="upper confidence bound on failure",
            cmap="Reds", vmin=0.0, vmax=1.0, outline="certified")
    images["failure_heatmap"] = plot_heatmap(
        table, "failure_probability", out_dir / "failure_heatmap.png",
        title="failure probability (full-order closed loop)" + _plant_line(table.settings),
        label="failure probability",
        cmap="Reds", vmin=0.0, vmax=1.0)
    images["tracking_error_heatmap"] = plot_heatmap(
        table, "tracking_error", out_dir / "tracking_error_heatmap.png",
        title=table.labels["tracking_title"], label=table.labels["tracking_unit"],
        cmap="viridis", log=True)
    bounds = plot_bound_heatmap(table, out_dir / "bound_heatmap.png")
    if bounds is not None:
        images["bound_heatmap"] = bounds
    for w in table.warnings:
        print(f"warning: {w}")
    if table.missing:
        g = table.gains
        names = ", ".join(f"({g[0]}={m[g[0]]:g}, {g[1]}={m[g[1]]:g})" for m in table.missing)
        print(f"missing gain pairs ({len(table.missing)}): {names}")
    if echo:
        print(format_grid(table.rows, "failure_probability", "failure probability",
                          table.missing))
        if bounds is None:
            print(vacuous_bound_note(table.rows))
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
