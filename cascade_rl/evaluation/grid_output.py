"""What the evaluation commands write besides the rows: the ``"settings"`` block of
``transfer.json``/``sweep.json`` (:func:`run_settings`, with the policy file's SHA-256) and the
split of per-pair dicts into grid rows and the reduced figures kept once
(:func:`split_reduced`)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from cascade_rl.evaluation.grid_rows import FIGURE_KEYS, REDUCED_KEYS
from cascade_rl.plants import EnvConfig, InnerLoopConfig, get_plant

__all__ = ["split_reduced", "run_settings", "file_sha256"]


def split_reduced(pairs: list[dict]) -> tuple[list[dict], dict]:
    """Per-pair dicts -> (grid rows with the plant's
    :func:`~cascade_rl.evaluation.grid_rows.grid_keys`, and the reduced figures once)."""
    reduced = {k: pairs[0].get(k) for k in REDUCED_KEYS} if pairs else {}
    keys = [k for k in pairs[0] if k not in REDUCED_KEYS] if pairs else list(FIGURE_KEYS)
    return [{k: p.get(k) for k in keys} for p in pairs], reduced


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_settings(policy_path: str | Path, *, env: EnvConfig, inner_loop: InnerLoopConfig,
                 num_initial_states: int, seed: int, delta: float, lyapunov_margin: float,
                 device: str, threads: int) -> dict:
    """The ``"settings"`` block of ``transfer.json``/``sweep.json`` (everything but the gains).

    The plant's own entries (the quadrotor's ``dt``, ``dF_max``, ``theta_max``, ``F_max``,
    ``cost_margin``, ``time_constant``, ``reset_mode``, ``moment_max``) come from its
    :meth:`~cascade_rl.plants.CascadePlant.settings`; ``plant`` (``env.plant``, which the
    report resolves for its labels) and ``gain_names`` close the block.
    """
    plant = get_plant(env.plant)
    path = Path(policy_path).resolve()
    return {
        "policy": str(path), "policy_sha256": file_sha256(path),
        "num_initial_states": int(num_initial_states), "seed": int(seed), "delta": float(delta),
        "noise_std": float(env.noise_std), "horizon": int(env.max_steps),
        **plant.settings(env, inner_loop), "lyapunov_margin": float(lyapunov_margin),
        "device": str(device), "threads": int(threads),
        "plant": env.plant, "gain_names": list(plant.gain_names),
        "labels": {"gains": [axis.label for axis in plant.gains],
                   "tracking_title": plant.labels.tracking_title,
                   "tracking_unit": plant.labels.tracking_unit},
    }
