"""The text of ``certify.csv``, the certify command's table file (one row per gain pair)."""

from __future__ import annotations

import csv
import io

from cascade_rl.safety.certify import TABLE_COLUMNS

__all__ = ["format_certify_csv"]


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def format_certify_csv(pairs: list[dict], gain_names: tuple[str, ...]) -> str:
    """The CSV text of ``certify.csv``: the gain names, then
    :data:`~cascade_rl.safety.certify.TABLE_COLUMNS` (an empty cell is null)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = list(gain_names) + list(TABLE_COLUMNS)
    w.writerow(cols)
    for p in pairs:
        w.writerow([_cell(p.get(c)) for c in cols])
    return buf.getvalue()
