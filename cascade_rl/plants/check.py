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

import inspect
import math
import traceback
from dataclasses import fields, replace
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from cascade_rl.envs.base import INNER_STATE, OUTER_STATE
from cascade_rl.plants.base import CascadePlant
from cascade_rl.plants.deployment import Deployment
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
            member = _member(plant, err.__traceback__)
            what = f"{type(err).__name__} in {member}: " if member else ""
            raise PlantCheckError(plant.name, "env_specs",
                                  f"check_env_specs on the {which} env: {what}{err}") from err


def _actions(plant, env, n, gen) -> torch.Tensor:
    low, high = (torch.tensor(b) for b in plant.action_bounds(env))
    return low + (high - low) * torch.rand((n, low.numel()), generator=gen)


def _random_loop_state(cl, td, gen, scale: float) -> None:
    """Sets every carried state of the closed loop's transforms (the controller's integrator,
    the reference filter's estimate and previous reference, a lag ...) to random values: float
    entries ``scale * U(-1, 1)``, bool entries (first-step flags) ``False``; the plant's own
    state entries are left alone."""
    own = set(cl.base_env.state_dims) | {"step_count"}
    for key in list(cl.full_state_spec.keys(True, True)):
        if key in own or key not in td.keys(True, True):
            continue
        value = td.get(key)
        if value.dtype == torch.bool:
            td.set(key, torch.zeros_like(value))
        elif value.is_floating_point():
            td.set(key, scale * (2 * torch.rand(value.shape, generator=gen) - 1))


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
    # from random controller and filter states (an integrator at 0 with a feed-forward law
    # commands u = feed-forward of r, which keeps x = r: a post-step read would pass)
    _random_loop_state(cl, td, gen, float((ref_hi - ref_lo).abs().max()) / 2)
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
    A, B = plant.safety.error_dynamics(_gains(plant, inner_loop, (1,)), env, inner_loop)
    A = _shaped(plant, "safety.error_dynamics (A)", A, None)
    k = A.shape[-1]
    if A.ndim != 3 or A.shape != (1, k, k):
        raise PlantCheckError(plant.name, "error_dynamics", f"safety.error_dynamics returns A of "
                              f"shape {tuple(A.shape)} for one gain pair; it must be [G, n, n] "
                              "= (1, n, n)")
    B = _shaped(plant, "safety.error_dynamics (B)", B, (1, k))
    A, B = A[0], B[0]
    low, high = (torch.tensor(b) for b in plant.action_bounds(env))
    mid, half = (low + high) / 2, (high - low) / 2
    i_ref = plant.physics.reference_index
    u_lo, u_hi = plant.control_bounds(inner_loop)
    phase = 2 * math.pi * torch.rand(n, generator=gen)
    td = cl.reset(TensorDict({OUTER_STATE: plant.physics.sample_outer((n,), gen)}, [n]))
    # from random inner-loop and controller states, not only the reset's zeros
    scale = float(half[i_ref]) / 4
    inner = td.get(INNER_STATE)
    start = mid[i_ref] + 0.5 * half[i_ref] * torch.sin(phase)
    td.set(INNER_STATE, start[:, None] + scale * (2 * torch.rand(inner.shape, generator=gen) - 1))
    _random_loop_state(cl, td, gen, scale / 4)
    xi, ref, ok = [], [], []
    for t in range(steps):
        action = mid.expand(n, -1).clone()
        action[:, i_ref] = mid[i_ref] + 0.5 * half[i_ref] * torch.sin(phase + 0.3 * t)
        td = cl.step(td.set("action", action))
        xi.append(_shaped(plant, "safety.error_state", plant.safety.error_state(td, cl, None),
                          (n, A.shape[-1])))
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


def _shaped(plant, member: str, value, shape) -> torch.Tensor:
    """``value`` if it is a tensor of ``shape`` (``None``: any), else ``PlantCheckError``."""
    if not isinstance(value, torch.Tensor):
        raise PlantCheckError(plant.name, "error_dynamics", f"{member} returns "
                              f"{type(value).__name__}, not a tensor")
    if shape is not None and tuple(value.shape) != tuple(shape):
        raise PlantCheckError(plant.name, "error_dynamics", f"{member} returns shape "
                              f"{tuple(value.shape)}, expected {tuple(shape)}")
    return value


def _deployment(plant, env, inner_loop, n, seed) -> list[str]:
    """Each parameter the plant declares ``varies=True`` (but ``noise_std``, which scales the
    process noise, off here), drawn 25 % above its nominal value in a
    :class:`~cascade_rl.plants.deployment.Deployment`, reaches the physics as the equations say:
    one closed-loop step equals ``physics.full_step`` with the drawn parameters on the applied
    plant input (clipped to the drawn plant's bounds), and differs from the nominal step."""
    nominal = plant.params(env)
    gains = _gains(plant, inner_loop, (n,))
    gen = torch.Generator().manual_seed(seed + 2)
    outer = plant.physics.sample_outer((n,), gen)
    inner = 0.1 * torch.randn((n, plant.physics.inner_dim), generator=gen)
    action = _actions(plant, env, n, gen)
    start = TensorDict({OUTER_STATE: outer, INNER_STATE: inner}, [n])

    def step(deployment):
        cl = plant.closed_loop_env(env, inner_loop, (n,), gains, seed=seed,
                                   deployment=deployment)
        return cl.step(cl.reset(start.clone()).set("action", action.clone()))

    base = step(None)
    checked = []
    for name, spec in type(nominal).declared().items():
        if not spec.varies or name == "noise_std":
            continue
        value = getattr(nominal, name) * 1.25
        if not bool(spec.contains(value).all()):
            value = getattr(nominal, name) * 0.8
        drawn = nominal.replace(**{name: value})
        got = step(Deployment(params=drawn))
        low, high = plant.plant_input_bounds(env, inner_loop, drawn)
        u = torch.clamp(got.get(("next", "plant_action")), low, high)
        want_outer, want_inner = plant.physics.full_step(outer, inner, u, drawn, None)
        nxt = got.get("next")
        if not (torch.equal(nxt.get(OUTER_STATE), want_outer)
                and torch.equal(nxt.get(INNER_STATE), want_inner)):
            raise PlantCheckError(plant.name, "deployment", f"a drawn {name} = {float(value):g} "
                                  "does not reach the physics as physics.full_step says (the "
                                  "closed loop's step differs from full_step with the drawn "
                                  "parameters)")
        same = (torch.equal(nxt.get(OUTER_STATE), base.get(("next", OUTER_STATE)))
                and torch.equal(nxt.get(INNER_STATE), base.get(("next", INNER_STATE))))
        if same:
            raise PlantCheckError(plant.name, "deployment", f"a drawn {name} = {float(value):g} "
                                  "changes nothing in a step: it is declared varies=True but "
                                  "the physics does not read it")
        checked.append(name)
    return checked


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
        "error_scale": largest |xi|, "checked_steps": unsaturated steps checked,
        "deployment": the varying parameters shown to reach the physics}``.

    Raises:
        PlantCheckError: the first check that fails, with its name and amount.
    """
    plant = get_plant(plant) if isinstance(plant, str) else plant
    env = plant.env_config() if env is None else env
    inner_loop = plant.inner_loop_config() if inner_loop is None else inner_loop
    env = replace(env, noise_std=0.0)  # the checks are exact statements of the noiseless model
    with _check("gains", plant):
        values = plant.gain_values(inner_loop)
        if not isinstance(values, dict) or sorted(values) != sorted(plant.gain_names) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in values.values()):
            raise PlantCheckError(plant.name, "gains", f"gain_values returns {values!r}: it "
                                  f"must be a dict of numbers with the keys "
                                  f"{list(plant.gain_names)}")
    with _check("env_specs", plant):
        _specs(plant, env, inner_loop, num_envs, seed)
    with _check("cascade_identity", plant):
        gap = _identity(plant, env, inner_loop, num_envs, seed)
    with _check("error_dynamics", plant):
        figures = _error_dynamics(plant, env, inner_loop, num_envs, steps, seed, tol)
    with _check("deployment", plant):
        drawn = _deployment(plant, env, inner_loop, num_envs, seed)
    return {"cascade_identity": gap, **figures, "deployment": drawn}


class _check:
    """Turns any exception a check meets in the plant's code into one
    :class:`PlantCheckError` naming the check, the plant's member it was in (found on the
    traceback) and the exception."""

    def __init__(self, name: str, plant: CascadePlant):
        self.name, self.plant = name, plant

    def __enter__(self):
        return self

    def __exit__(self, kind, err, tb):
        if err is None or isinstance(err, PlantCheckError) or not isinstance(err, Exception):
            return False
        member = _member(self.plant, tb)
        where = f" in {member}" if member else ""
        raise PlantCheckError(self.plant.name, self.name,
                              f"{type(err).__name__}{where}: {err}") from err


def _members(plant: CascadePlant) -> dict:
    """The code objects of what a plant declares, code -> its member's name."""
    out = {}
    groups = {"physics": plant.physics, "safety": plant.safety, "task": plant.task}
    for group, obj in groups.items():
        for f in fields(obj):
            fn = getattr(obj, f.name)
            code = getattr(fn, "__code__", None)
            if code is not None:
                out[code] = f"{group}.{f.name}"
    for name, fn in vars(type(plant)).items():
        fn = fn.__func__ if isinstance(fn, (staticmethod, classmethod)) else fn
        code = getattr(fn, "__code__", None)
        if code is not None:
            out.setdefault(code, f"{name}()")
    for klass in type(plant).__mro__:  # methods inherited from the plant's own bases
        if klass is CascadePlant or klass is object:
            break
        for name, fn in vars(klass).items():
            code = getattr(fn, "__code__", None)
            if code is not None:
                out.setdefault(code, f"{name}()")
    return out


def _member(plant: CascadePlant, tb) -> str | None:
    """The innermost frame of ``tb`` in a member the plant declares (``"physics.full_step"``,
    ``"controller()"``), else the innermost frame in the plant's module (``"f (file:line)"``)."""
    members = _members(plant)
    module_file = getattr(inspect.getmodule(type(plant)), "__file__", None)
    frames = list(traceback.walk_tb(tb))
    for frame, _ in reversed(frames):
        if frame.f_code in members:
            return members[frame.f_code]
    for frame, line in reversed(frames):
        if module_file and frame.f_code.co_filename == module_file:
            return f"{frame.f_code.co_name} ({Path(module_file).name}:{line})"
    return None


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
    except Exception as err:  # noqa: BLE001 -- the plant's own code, outside any check
        print(f"error: plant {args[0]!r}: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    print(f"plant {args[0]} passes: " + ", ".join(
        f"{k} {', '.join(v) or 'none'}" if isinstance(v, list) else f"{k} {v:.3g}"
        for k, v in figures.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
