"""Joins the ``sweep.json`` of a sharded sweep's jobs into the whole sweep's.

A grid sharded over Hydra launcher jobs (``python -m cascade_rl.sweep -m shard.count=2
shard.index=0,1 hydra/launcher=joblib``; submitit or Ray by swapping the launcher) has each
job certify its pairs under the plan made for the whole grid (each pair spends ``a / m`` of the
family's error), so the union of the jobs' certified pairs carries the joint statement.
:func:`merge_sweeps` checks that the jobs are the shards of one sweep (the same settings but
the shard's own entries, every index once) and writes the whole grid's ``sweep.json``: the
rows in grid order, the adaptive rounds summed over the jobs. ``python -m cascade_rl.report
MULTIRUN_DIR`` calls it when the dir holds the shards' files and no ``sweep.json`` of its own.
"""

from __future__ import annotations

import json
from pathlib import Path

from cascade_rl.io import atomic_write_json

__all__ = ["find_shards", "merge_sweep_docs", "merge_sweeps"]

#: Settings entries that are a job's own (the rest must agree across the shards).
JOB_KEYS = ("shard", "wall_time_s", "num_pairs", "workers", "certificate")


class ShardError(ValueError):
    """The files are not the complete shards of one sweep (one line)."""


def find_shards(root: str | Path) -> list[Path]:
    """The ``sweep.json`` files under ``root`` (at any depth below it) written by a shard."""
    out = []
    for path in sorted(Path(root).rglob("sweep.json")):
        if path.parent == Path(root):
            continue
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and isinstance(doc.get("settings"), dict) and \
                "shard" in doc["settings"]:
            out.append(path)
    return out


def merge_sweep_docs(docs: list[dict], names: list[str] | None = None) -> dict:
    """One sweep document from its shards' documents (any order).

    Raises:
        ShardError: a shard missing or twice, shards of different sweeps (naming the setting).
    """
    names = names or [f"shard {i}" for i in range(len(docs))]
    if not docs:
        raise ShardError("no shard to merge")
    shards = [d["settings"].get("shard") or {} for d in docs]
    count = shards[0].get("count")
    indices = sorted(s.get("index") for s in shards)
    if any(s.get("count") != count for s in shards) or indices != list(range(count or 0)):
        raise ShardError(f"the shards are not indices 0..{(count or 1) - 1} of {count} once "
                         f"each: got {[(s.get('index'), s.get('count')) for s in shards]}")
    order = sorted(range(len(docs)), key=lambda i: shards[i]["index"])
    first = docs[order[0]]["settings"]
    for i in order[1:]:
        other = docs[i]["settings"]
        for key in sorted(set(first) | set(other)):
            if key not in JOB_KEYS and first.get(key) != other.get(key):
                raise ShardError(f"{names[i]} is not a shard of the same sweep as "
                                 f"{names[order[0]]}: settings.{key} differs")
        if docs[i]["reduced"] != docs[order[0]]["reduced"]:
            raise ShardError(f"{names[i]}: its reduced-model figures differ from "
                             f"{names[order[0]]}'s")
    settings = {k: v for k, v in first.items() if k not in JOB_KEYS}
    grid = [row for i in order for row in docs[i]["grid"]]
    settings["num_pairs"] = len(grid)
    settings["wall_time_s"] = max(docs[i]["settings"].get("wall_time_s", 0.0) for i in order)
    settings["shards"] = int(count)
    certs = [docs[i]["settings"].get("certificate") for i in order]
    if all(c is not None for c in certs):
        settings["certificate"] = _merge_certificates(certs)
    # the key order of a one-process sweep.json
    ordered = {k: settings[k] for k in first if k in settings}
    ordered.update({k: v for k, v in settings.items() if k not in ordered})
    return {"settings": ordered, "reduced": docs[order[0]]["reduced"], "grid": grid}


def _merge_certificates(certs: list[dict]) -> dict:
    rounds = []
    for r in range(max(len(c["rounds"]) for c in certs)):
        rows = [c["rounds"][r] for c in certs if len(c["rounds"]) > r]
        # a shard done before round r: no episodes, its decisions as after its last round
        last = [c["rounds"][min(r, len(c["rounds"]) - 1)] for c in certs if c["rounds"]]
        merged = {"round": r + 1, "episodes_per_pair": rows[0]["episodes_per_pair"],
                  "wall_time_s": max(x["wall_time_s"] for x in rows)}
        for key in ("pairs", "episodes"):
            merged[key] = sum(int(x[key]) for x in rows)
        for key in ("certified", "refuted", "undecided"):
            merged[key] = sum(int(x[key]) for x in last)
        rounds.append({k: merged[k] for k in rows[0]})
    out = dict(certs[0])
    out.update({"rounds": rounds, "episodes": sum(c["episodes"] for c in certs),
                "wall_time_s": max(c["wall_time_s"] for c in certs),
                "resumed_rounds": max(c.get("resumed_rounds", 0) for c in certs),
                "decided_round": [d for c in certs for d in c["decided_round"]]})
    return out


def merge_sweeps(root: str | Path, output: str | Path | None = None) -> Path:
    """Joins the shards under ``root`` (:func:`find_shards`) into ``output`` (default
    ``root/sweep.json``, written atomically) and returns its path.

    Raises:
        ShardError: no shard under ``root``, or :func:`merge_sweep_docs`' refusals.
    """
    paths = find_shards(root)
    if not paths:
        raise ShardError(f"{root} holds no shard's sweep.json (settings.shard)")
    docs = [json.loads(p.read_text()) for p in paths]
    doc = merge_sweep_docs(docs, [str(p) for p in paths])
    out = Path(output) if output is not None else Path(root) / "sweep.json"
    atomic_write_json(doc, out)
    return out
