"""``check_plant``: what a :class:`~cascade_rl.plants.CascadePlant` promises, checked by running it.

The certificate rests on a plant's declarations; a wrong one gives plausible, wrong bounds. Three
checks, in order (``docs/new_plant.md``, "Conventions"):

1. ``env_specs``: :func:`torchrl.envs.utils.check_env_specs` on the reduced and on the closed-loop
   env.
2. ``cascade_identity``: from the same outer states and actions, the closed loop's full step gives
   *exactly* the reduced step's next outer state when the pre-step inner state's tracked entries
   equal the (clipped) reference (paper Assumption 2; the outer update reads the pre-step inner
   state). Noise off.
3. ``error_dynamics``: the declared ``xi_{t+1} = A xi_t + B (r_{t+1} - r_t)`` (the ``A``, ``B`` of
   :meth:`~cascade_rl.plants.CascadePlant.certificate`, ``xi_t`` of
   :meth:`~cascade_rl.plants.CascadePlant.initial_error_state` applied to step ``t``'s
   tensordict) reproduces the closed loop's measured ``xi_{t+1}`` on every step whose control
   input stays inside :meth:`~cascade_rl.plants.CascadePlant.control_bounds`: the largest
   residual ``|xi_{t+1} - A xi_t - B dr|_inf`` over the largest ``|xi|_inf`` of the rollout must
   be at most ``tol`` (1e-4 by default: the envs step in float32, the prediction is one step
   from the measured state, so a right model leaves about 1e-7). The reference is a smooth
   sinusoid inside the middle half of its bounds, the other action entries at their mid-range.

A failed check raises :class:`PlantCheckError` naming the check and by how much it failed.

Examples:
    >>> check_plant("motor_cart")["cascade_identity"]
    0.0
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from cascade_rl.envs.base import INNER_STATE, OUTER_STATE
from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.registry import get_plant
from cascade_rl.plants.schema import EnvConfig, InnerLoopConfig

__all__ = ["PlantCheckError", "check_plant"]


class PlantCheckError(ValueError):
    """A plant failed :func:`check_plant`'s ``check`` by ``amount`` (see the message)."""

    def __init__(self, plant: str, check: str, message: str, amount: float | None = None):
        self.plant, self.check, self.amount = plant, check, amount
        super().__init__(f"plant {plant!r} fails check {check!r}: {message}")


def _gains(plant: CascadePlant, inner_loop: InnerLoopConfig, shape) -> dict[str, torch.Tensor]:
    return {k: torch.full(shape, v) for k, v in plant.gain_values(inner_loop).items()}


def _specs(plant, env, inner_loop, n, seed) -> None:
    envs = {"reduced": plant.make_reduced_env(env, n, cost_margin=0.0, seed=seed),
            "closed-loop": plant.closed_loop_env(env, inner_loop, (n,),
                                                      _gains(plant, inner_loop, (n,)),
                                                      seed=seed)}
    for which, e in envs.items():
        try:
            check_env_specs(e, seed=seed)
        except Exception as err:  # noqa: BLE001 -- whatever TorchRL found, named with the env
            raise PlantCheckError(plant.name, "env_specs",
                                  f"check_env_specs on the {which} env: {err}") from err


def _actions(plant, env, n, gen) -> torch.Tensor:
    low, high = (torch.tensor(b) for b in plant.action_bounds(env))
    return low + (high - low) * torch.rand((n, low.numel()), generator=gen)


def _identity(plant, env, inner_loop, n, seed) -> float:
    gen = torch.Generator().manual_seed(seed)
    red = plant.make_reduced_env(env, n, cost_margin=0.0, seed=seed)
    cl = plant.closed_loop_env(env, inner_loop, (n,), _gains(plant, inner_loop, (n,)),
                                    seed=seed)
    outer = plant.physics.sample_outer((n,), gen)
    action = _actions(plant, env, n, gen)
    loop = cl.inner_loop
    ref_lo, ref_hi = (torch.tensor(b) for b in plant.action_bounds(env))
    ref = torch.clamp(action, ref_lo, ref_hi)[:, loop.reference_index]
    inner = torch.randn((n, cl.base_env.state_dims[INNER_STATE]), generator=gen)
    inner[:, loop.tracked_index] = ref
    want = red.step(red.reset(TensorDict({OUTER_STATE: outer}, [n])).set("action", action))
    td = cl.reset(TensorDict({OUTER_STATE: outer, INNER_STATE: inner}, [n]))
    got = cl.step(td.set("action", action))
    a, b = got.get(("next", OUTER_STATE)), want.get(("next", OUTER_STATE))
    gap = float((a - b).abs().max())
    if not torch.equal(a, b):
        raise PlantCheckError(
            plant.name, "cascade_identity",
            f"with the inner state equal to the reference, the full step's next outer state "
            f"differs from the reduced step's by up to {gap:.3g} (it must be exact: does the "
            "outer update read the pre-step inner state?)", gap)
    return gap


def _error_dynamics(plant, env, inner_loop, n, steps, seed, tol) -> dict:
    cl = plant.closed_loop_env(env, inner_loop, (n,), _gains(plant, inner_loop, (n,)),
                                    seed=seed)
    gen = torch.Generator().manual_seed(seed + 1)
    cert = plant.certificate(_gains(plant, inner_loop, (1,)), env=env, inner_loop=inner_loop,
                             margin=0.2)
    A, B = cert.A[0], cert.B[0]
    low, high = (torch.tensor(b) for b in plant.action_bounds(env))
    mid, half = (low + high) / 2, (high - low) / 2
    i_ref = plant.physics.reference_index
    u_lo, u_hi = plant.control_bounds(inner_loop)
    phase = 2 * math.pi * torch.rand(n, generator=gen)
    td = cl.reset(TensorDict({OUTER_STATE: plant.physics.sample_outer((n,), gen)}, [n]))
    xi, ref, ok = [], [], []
    for t in range(steps):
        action = mid.expand(n, -1).clone()
        action[:, i_ref] = mid[i_ref] + 0.5 * half[i_ref] * torch.sin(phase + 0.3 * t)
        td = cl.step(td.set("action", action))
        xi.append(plant.safety.error_state(td, cl, None))
        ref.append(action[:, i_ref].double())
        u = td.get(("next", "plant_action"))[:, plant.physics.control_index]
        ok.append((u >= u_lo) & (u <= u_hi))
        td = td.get("next")
    xi, ref, ok = torch.stack(xi, 1), torch.stack(ref, 1), torch.stack(ok, 1)  # [n, T, ...]
    pred = xi[:, :-1] @ A.T + (ref[:, 1:] - ref[:, :-1])[..., None] * B
    use = ok[:, :-1]
    if not bool(use.any()):
        raise PlantCheckError(plant.name, "error_dynamics",
                              "the control input saturates on every step: nothing to check "
                              "(widen the control bounds or lower the gains)")
    scale = float(xi.abs().max())
    residual = float((xi[:, 1:] - pred).abs().amax(-1)[use].max()) / max(scale, 1e-12)
    if not residual <= tol:
        raise PlantCheckError(
            plant.name, "error_dynamics",
            f"the declared A, B predict the closed loop's next error state with a residual of "
            f"{residual:.3g} of its scale {scale:.3g} (allowed {tol:g}) on {int(use.sum())} "
            "unsaturated steps: A, B, the error state or its conventions are wrong", residual)
    return {"error_dynamics": residual, "error_scale": scale, "checked_steps": int(use.sum())}


def check_plant(plant: CascadePlant | str, env: EnvConfig | None = None,
                inner_loop: InnerLoopConfig | None = None, *, num_envs: int = 8,
                steps: int = 40, seed: int = 0, tol: float = 1e-4) -> dict:
    """Runs the three checks of this module on ``plant`` (an instance or an ``env.plant`` name).

    Args:
        plant: the plant, or its built-in short name / import path.
        env (EnvConfig, optional): its env config (default: the schema's defaults).
        inner_loop (InnerLoopConfig, optional): its inner-loop config, whose gains are checked.

    Keyword Args:
        num_envs (int): envs per check. Defaults to 8.
        steps (int): steps of the error-dynamics rollout. Defaults to 40.
        seed (int): seed of the states, actions and envs. Defaults to 0.
        tol (float): allowed relative residual of the error dynamics. Defaults to 1e-4.

    Returns:
        ``{"cascade_identity": largest gap (0.0), "error_dynamics": relative residual,
        "error_scale": largest |xi|, "checked_steps": unsaturated steps checked}``.

    Raises:
        PlantCheckError: the first check that fails, with its name and amount.
    """
    plant = get_plant(plant) if isinstance(plant, str) else plant
    env = plant.env_config() if env is None else env
    inner_loop = plant.inner_loop_config() if inner_loop is None else inner_loop
    env = replace(env, noise_std=0.0)  # the checks are exact statements of the noiseless model
    _specs(plant, env, inner_loop, num_envs, seed)
    gap = _identity(plant, env, inner_loop, num_envs, seed)
    return {"cascade_identity": gap,
            **_error_dynamics(plant, env, inner_loop, num_envs, steps, seed, tol)}


def main(argv: list[str] | None = None) -> int:
    """``python -m cascade_rl.plants.check PLANT``: the checks on a plant's default config;
    prints the figures, or the failed check (exit status 1)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m cascade_rl.plants.check PLANT (a built-in name or an import "
              "path package.module.ClassName)", file=sys.stderr)
        return 2
    try:
        figures = check_plant(args[0])
    except ValueError as err:  # PlantCheckError, or a plant that does not import
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"plant {args[0]} passes: " + ", ".join(f"{k} {v:.3g}" for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
