"""The report's heatmaps: one annotated heatmap per grid key, and the bounds against the
measured safe probability (the first gain on x, the second on y, cells annotated)."""

from __future__ import annotations

from pathlib import Path

from cascade_rl.io import atomic_write
from cascade_rl.reporting.table import Table, row_key, table_axes

__all__ = ["plot_heatmap", "plot_bound_heatmap", "BOUND_PANELS", "vacuous_bound_note"]

def _grids(table: Table, key: str):
    import numpy as np

    ws, zs = table_axes(table)
    value = np.full((len(zs), len(ws)), np.nan)
    status = np.full((len(zs), len(ws)), "missing", dtype=object)
    for r in table.rows:
        w, z = row_key(r, table.gains)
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


#: The panels of :func:`plot_bound_heatmap`: (grid key, title).
BOUND_PANELS = (("bound", "analytic (Lyapunov) alpha, beta"), ("bound_fit", "fitted alpha, beta"),
                ("bound_coupling", "coupling (likelihood ratio, with sampling error)"))


def vacuous_bound_note(rows: list[dict]) -> str:
    """The one line that replaces the bound heatmap when every pair's bound is vacuous: the
    reasons, and where the bounds are not vacuous.

    Examples:
        >>> print(vacuous_bound_note([{"bound_reason": "no transition noise (L = inf)"}]))
        ... # doctest: +NORMALIZE_WHITESPACE
        bounds on P(safe): vacuous at every pair (no transition noise (L = inf)), so no
        bound_heatmap.png; they need process noise (env.noise_std > 0): docs/certify.md,
        "Where each route is non-vacuous", tabulates the pairs per noise level (e.g. the
        coupling bound at 59 of 99 pairs at noise_std = 2 for the noise-free policy)
    """
    reasons = sorted({str(r[f"{k}_reason"]).split(":")[0] for r in rows
                      for k, _ in BOUND_PANELS if r.get(f"{k}_reason")})
    why = "; ".join(reasons) or "no bound defined"
    return (f"bounds on P(safe): vacuous at every pair ({why}), so no bound_heatmap.png; they "
            'need process noise (env.noise_std > 0): docs/certify.md, "Where each route is '
            'non-vacuous", tabulates the pairs per noise level (e.g. the coupling bound at 59 '
            "of 99 pairs at noise_std = 2 for the noise-free policy)")


def plot_bound_heatmap(table: Table, path: str | Path) -> Path | None:
    """Lower bounds on P(safe) vs the measured ``1 - p_fail``, one panel per route of
    :data:`BOUND_PANELS` that is non-vacuous at some pair (Theorem 1 analytic and fitted, the
    coupling bound; docs/certify.md); ``None`` (no file) when every pair's bound is vacuous."""
    panels = [(k, name) for k, name in BOUND_PANELS
              if any(r.get(k) is not None for r in table.rows)]
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ws, zs, safe, status = _grids(table, "safe_probability")
    size = (len(panels) * max(5.0, 1.25 + 0.85 * len(ws)), max(3.5, 1.2 + 0.65 * len(zs)))
    fig, axes = plt.subplots(1, len(panels), figsize=size,
                             constrained_layout=True, squeeze=False)
    for ax, (key, name) in zip(axes[0], panels):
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
