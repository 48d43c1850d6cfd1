"""Who draws the deployed plant: a declared mismatch distribution, drawn per episode.

:func:`resolve_mismatch` turns a :class:`~cascade_rl.config.mismatch.MismatchConfig` into a
:class:`MismatchDistribution` for one plant: every range absolute (a relative half-width ``r``
of a parameter with nominal value ``x0`` is ``[x0 (1 - r), x0 (1 + r)]``), checked against the
plant's declarations (only parameters declared ``varies=True``; the whole range inside the
parameter's physical range). :func:`draw_deployment` draws ``shape`` deployed plants from it,
i.i.d.: a :class:`~cascade_rl.plants.deployment.Deployment` whose tensors are ``[*shape]``.

Independence and reproducibility: one number is drawn from the caller's generator and each
component (each parameter, the lag, the delay, the noise) gets its own generator seeded from it
and its name, so a component's draws do not depend on which other components vary: two
distributions with the same support for ``mass`` give the same masses (the ladder's levels
are then coupled, common random numbers), and a draw of ``n`` plants is a function of the
caller's generator state only. The evaluation pipeline draws once per round (the fixed design:
one round) from ``round_generator(seed, look, "deployment")``, the ``n`` plants paired with the
round's ``n`` initial conditions, so that blocks, workers, shards and resumes see the same plants
(``docs/certify.md``, "Under a declared mismatch").
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass, fields

import torch

from cascade_rl.config.checks import fail
from cascade_rl.config.mismatch import MismatchConfig, check_mismatch_shape, scalar_range

__all__ = ["MismatchDistribution", "ParamRange", "ParamSampler", "param_sampler",
           "resolve_mismatch", "draw_deployment", "take_deployment", "expand_deployment",
           "MISMATCH_BOUND_REASON",
           "mismatch_bound_reason", "refuse_bounds", "varying_params"]

#: The start of the reason the Theorem-1 routes are refused under a drawn plant.
MISMATCH_BOUND_REASON = "refused under a declared mismatch"


@dataclass(frozen=True)
class ParamRange:
    """One drawn parameter: uniform on ``[low, high]`` (absolute, ``unit``)."""

    name: str
    low: float
    high: float
    unit: str = ""
    nominal: float | None = None

    @property
    def fixed(self) -> bool:
        return self.low == self.high

    def describe(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        if self.fixed:
            return f"{self.name} = {self.low:g}{u}"
        rel = ""
        if self.nominal:
            r = (self.high - self.low) / 2 / self.nominal
            mid = (self.high + self.low) / 2
            if abs(mid - self.nominal) <= 1e-9 * abs(self.nominal):
                rel = f" (nominal ±{100 * r:.4g} %)"
        return f"{self.name} ~ U[{self.low:g}, {self.high:g}]{u}{rel}"


@dataclass(frozen=True)
class MismatchDistribution:
    """A mismatch distribution resolved for one plant: what :func:`draw_deployment` draws."""

    name: str = "none"
    params: tuple[ParamRange, ...] = ()
    actuator_lag: tuple[float, float] = (0.0, 0.0)
    measurement_delay: tuple[int, int] = (0, 0)
    measurement_noise: tuple[float, float] = (0.0, 0.0)

    @property
    def nominal(self) -> bool:
        """No mismatch at all: the deployed plant is the model (``deployment=None``)."""
        return (not self.params and self.actuator_lag == (0.0, 0.0)
                and self.measurement_delay == (0, 0) and self.measurement_noise == (0.0, 0.0))

    @property
    def changes_loop(self) -> bool:
        """A lag, a delay, measurement noise or a drawn parameter (the inner loop's law is
        designed from the nominal model and runs on a drawn plant)."""
        return not self.nominal

    def describe(self) -> str:
        """One line: each component's law, then how the draws relate to the episodes.

        Examples:
            >>> MismatchDistribution().describe()
            'mismatch=none: the nominal plant (no mismatch)'
        """
        if self.nominal:
            return f"mismatch={self.name}: the nominal plant (no mismatch)"
        parts = [p.describe() for p in self.params]

        def rng(label, lo_hi, unit, fmt="g"):
            lo, hi = lo_hi
            if lo == hi == 0:
                return None
            return (f"{label} {lo:{fmt}}{unit}" if lo == hi
                    else f"{label} ~ U[{lo:{fmt}}, {hi:{fmt}}]{unit}")

        parts += [x for x in (rng("actuator lag", self.actuator_lag, " s"),
                              rng("measurement delay", self.measurement_delay, " steps", "d"),
                              rng("measurement noise std", self.measurement_noise, ""))
                  if x is not None]
        return (f"mismatch={self.name}: " + ", ".join(parts)
                + "; each episode's plant drawn i.i.d., independently of its initial condition")

    def as_dict(self) -> dict:
        """JSON-ready (``sweep.json``'s ``settings.mismatch``)."""
        return {"name": self.name, "nominal": self.nominal, "description": self.describe(),
                "params": {p.name: {"low": p.low, "high": p.high, "unit": p.unit,
                                    "nominal": p.nominal} for p in self.params},
                "actuator_lag": list(self.actuator_lag),
                "measurement_delay": list(self.measurement_delay),
                "measurement_noise": list(self.measurement_noise)}


def _declarations(params_cls) -> dict:
    """The declared physics of each field of a plant's params class: ``name -> (unit, low,
    low_open, high, varies)`` (its :meth:`~cascade_rl.plants.params.PlantParams.declared`)."""
    return {n: (s.unit, s.low, s.low_open, s.high, bool(s.varies))
            for n, s in params_cls.declared().items()}


def varying_params(plant, env=None) -> tuple[str, ...]:
    """The parameters of ``plant`` that a mismatch distribution may draw (``varies=True``)."""
    nominal = plant.params(env if env is not None else plant.env_config())
    return tuple(n for n, d in _declarations(type(nominal)).items() if d[4])


def _check_within(key: str, spec, low: float, high: float, name: str, decl) -> None:
    """The range ``[low, high]`` must lie inside the parameter's declared physical range."""
    unit, lo, lo_open, hi, _ = decl
    for v in (low, high):
        below = lo is not None and (v <= lo if lo_open else v < lo)
        if below or (hi is not None and v > hi):
            u = f" {unit}" if unit else ""
            left = "-inf" if lo is None else f"{lo:g}"
            right = "inf" if hi is None else f"{hi:g}"
            fail(key, spec, f"a range inside {name}'s physical range "
                            f"{'(' if lo_open or lo is None else '['}{left}, {right}"
                            f"{')' if hi is None else ']'}{u} "
                            f"(this one reaches {v:g}{u})")


def resolve_mismatch(plant, env, cfg: MismatchConfig | None, key: str = "mismatch"
                     ) -> MismatchDistribution:
    """``cfg`` for ``plant`` (nominal values from ``plant.params(env)``), checked.

    Raises:
        ConfigError: one line naming the key, the value and what is allowed: an unknown or
            non-varying parameter, a range crossing the parameter's physical bound, a negative
            lag, a delay that is not a whole number of steps, a negative noise std.
    """
    if cfg is None:
        return MismatchDistribution()
    check_mismatch_shape(cfg, key)
    nominal = plant.params(env)
    decl = _declarations(type(nominal)) if cfg.params else {}
    items = dict(cfg.params or {})
    varying = [n for n, d in decl.items() if d[4]]
    params = []
    if "*" in items:  # every varying parameter with a non-zero nominal value not named
        spec = items.pop("*")
        if isinstance(spec, dict):
            fail(f"{key}.params.*", spec, "a relative half-width r in [0, 1) (every "
                                          "parameter declared to vary, nominal*[1-r, 1+r])")
        for name in varying:
            x = torch.as_tensor(getattr(nominal, name)).reshape(-1)[0]
            if name not in items and float(x) != 0:
                items[name] = spec
        items = {n: items[n] for n in varying if n in items} | {
            n: v for n, v in items.items() if n not in varying}
    for name, spec in items.items():
        pkey = f"{key}.params.{name}"
        if name not in decl or not decl[name][4]:
            what = (f"not a parameter of {plant.name}" if name not in decl
                    else "declared fixed")
            fail(pkey, spec, f"a parameter of {plant.name} declared to vary: {varying} "
                             f"({name!r} is {what})")
        unit = decl[name][0]
        x0 = float(torch.as_tensor(getattr(nominal, name)).reshape(-1)[0])
        if isinstance(spec, dict):
            low, high = float(spec["low"]), float(spec["high"])
        else:
            low, high = x0 * (1 - float(spec)), x0 * (1 + float(spec))
        _check_within(pkey, spec, low, high, name, decl[name])
        params.append(ParamRange(name, low, high, unit, x0))
    return MismatchDistribution(
        name=cfg.name, params=tuple(params),
        actuator_lag=scalar_range(f"{key}.actuator_lag", cfg.actuator_lag, unit="s"),
        measurement_delay=scalar_range(f"{key}.measurement_delay", cfg.measurement_delay,
                                       integer=True),
        measurement_noise=scalar_range(f"{key}.measurement_noise", cfg.measurement_noise))


def _component_generator(base: int, name: str) -> torch.Generator:
    return torch.Generator().manual_seed((base * 1_000_003 + zlib.crc32(name.encode()))
                                         % (2**63 - 1))


def _uniform(lo: float, hi: float, shape, base: int, name: str) -> torch.Tensor:
    if lo == hi:
        return torch.full(tuple(shape), float(lo))
    u = torch.rand(tuple(shape), generator=_component_generator(base, name),
                   dtype=torch.float64)
    return (lo + (hi - lo) * u).to(torch.get_default_dtype())


def draw_values(dist: MismatchDistribution, shape, generator: torch.Generator) -> dict:
    """The raw draws of ``shape`` plants: ``{"params": {name: [*shape]}, "actuator_lag",
    "measurement_delay", "measurement_noise"}`` (a component that is 0 throughout is a Python
    0; the others ``[*shape]`` tensors; the delay int64).

    Examples:
        >>> d = MismatchDistribution(params=(ParamRange("mass", 0.8, 1.2),),
        ...                          measurement_delay=(0, 1))
        >>> v = draw_values(d, (1000,), torch.Generator().manual_seed(0))
        >>> bool(((v["params"]["mass"] >= 0.8) & (v["params"]["mass"] <= 1.2)).all())
        True
        >>> sorted(v["measurement_delay"].unique().tolist()), v["actuator_lag"]
        ([0, 1], 0.0)
    """
    shape = tuple(shape)
    base = int(torch.randint(0, 2**62, (1,), generator=generator))
    out = {"params": {p.name: _uniform(p.low, p.high, shape, base, f"params.{p.name}")
                      for p in dist.params}}
    for name in ("actuator_lag", "measurement_noise"):
        lo, hi = getattr(dist, name)
        out[name] = 0.0 if lo == hi == 0 else _uniform(lo, hi, shape, base, name)
    lo, hi = dist.measurement_delay
    if lo == hi == 0:
        out["measurement_delay"] = 0
    elif lo == hi:
        out["measurement_delay"] = torch.full(shape, int(lo), dtype=torch.int64)
    else:
        out["measurement_delay"] = torch.randint(
            int(lo), int(hi) + 1, shape, generator=_component_generator(base, "delay"))
    return out


def draw_deployment(plant, cfg, shape, generator: torch.Generator, *, env=None):
    """``shape`` deployed plants drawn i.i.d. from the mismatch ``cfg`` (a
    :class:`~cascade_rl.config.mismatch.MismatchConfig` or a resolved
    :class:`MismatchDistribution`), nominal values from ``plant.params(env)``.

    Returns:
        A :class:`~cascade_rl.plants.deployment.Deployment`: ``params`` the nominal params with
        each drawn field a ``[*shape]`` tensor (``None`` when no parameter is drawn), the lag,
        delay and noise ``[*shape]`` tensors (or 0 when they are 0 throughout).
    """
    from cascade_rl.plants.deployment import Deployment

    env = env if env is not None else plant.env_config()
    dist = cfg if isinstance(cfg, MismatchDistribution) else resolve_mismatch(plant, env, cfg)
    values = draw_values(dist, shape, generator)
    params = None
    if values["params"]:
        params = dataclasses.replace(plant.params(env), **values["params"])
    return Deployment(params=params, actuator_lag=values["actuator_lag"],
                      measurement_delay=values["measurement_delay"],
                      measurement_noise=values["measurement_noise"])


class ParamSampler:
    """The reduced env's ``param_sampler`` of domain randomisation: ``(shape, generator) ->
    params``, the plant's nominal params (``plant.params(env)``) with each parameter of
    ``dist`` drawn ``[*shape]`` i.i.d. (:func:`draw_values`; a picklable object, not a
    closure: a launcher may pickle the training job)."""

    def __init__(self, plant_name: str, dist: MismatchDistribution, env):
        self.plant_name, self.dist, self.env = plant_name, dist, env

    def __call__(self, shape, generator: torch.Generator):
        from cascade_rl.plants import get_plant

        drawn = draw_values(self.dist, shape, generator)["params"]
        return get_plant(self.plant_name).params(self.env).replace(**drawn)


def param_sampler(plant, env, cfg, key: str = "domain_randomisation") -> ParamSampler | None:
    """The :class:`ParamSampler` of the distribution ``cfg`` (its ``params`` only), or
    ``None`` when it draws no parameter (the nominal model, bit for bit)."""
    dist = resolve_mismatch(plant, env, cfg, key)
    if not dist.params:
        return None
    return ParamSampler(plant.name, MismatchDistribution(name=dist.name, params=dist.params),
                        env)


def _take(value, index):
    if isinstance(value, torch.Tensor) and value.ndim >= 1:
        return value[index]
    return value


def _map_deployment(deployment, fn):
    """``deployment`` with ``fn`` applied to each of its values (the params' fields, lag, delay,
    noise); ``None`` stays ``None``."""
    if deployment is None:
        return None
    params = deployment.params
    if params is not None:
        params = dataclasses.replace(params, **{f.name: fn(getattr(params, f.name))
                                                for f in fields(params)})
    return dataclasses.replace(
        deployment, params=params, actuator_lag=fn(deployment.actuator_lag),
        measurement_delay=fn(deployment.measurement_delay),
        measurement_noise=fn(deployment.measurement_noise))


def take_deployment(deployment, index: torch.Tensor):
    """The plants ``index`` of a drawn ``deployment`` (every tensor with a leading episode
    dimension indexed on it; scalars kept): a block's rows of a round's draw."""
    return _map_deployment(deployment, lambda v: _take(v, index))


def _expand(value, g: int):
    if isinstance(value, torch.Tensor) and value.ndim >= 1:
        return value.unsqueeze(0).expand(g, *value.shape)
    return value


def expand_deployment(deployment, g: int):
    """A drawn ``deployment`` of ``N`` episodes (leading dimension ``[N]``) for a ``[g, N]``
    batch: every pair runs episode ``j`` on plant ``j`` (scalars kept)."""
    return _map_deployment(deployment, lambda v: _expand(v, g))


def mismatch_bound_reason(dist: MismatchDistribution) -> str:
    """Why the analytic (Theorem-1), fitted and coupling bounds are refused under ``dist``.

    Theorem 1 needs the reduced model's outer transition to be the plant's at equal pitch
    (Assumption 2) and the nominal inner loop (its error dynamics, ``alpha``, ``beta``); a
    drawn parameter breaks the first (mass) or the second (inertia: the PD gains are designed
    from the nominal one), a lag, delay or measurement noise the second."""
    what = [p.name for p in dist.params]
    what += [n.replace("_", " ") for n in ("actuator_lag", "measurement_delay",
                                            "measurement_noise")
             if getattr(dist, n) != ((0, 0) if n == "measurement_delay" else (0.0, 0.0))]
    return (f"{MISMATCH_BOUND_REASON} (mismatch={dist.name}: {', '.join(what)} drawn): "
            "Theorem 1 assumes the nominal plant and inner loop")


#: The bound columns of a grid row and their ``*_vacuous``/``*_reason`` keys.
_ROUTES = ("bound", "bound_fit", "bound_coupling", "bound_tv")


#: The terms of a row computed from the nominal model (its error dynamics, its Lipschitz
#: constant), refused with the bounds under a drawn plant.
_NOMINAL_TERMS = ("rho", "alpha", "beta", "c_e", "L", "L_P", "e0_P", "bound_tv_point")


def refuse_bounds(rows: list[dict], dist: MismatchDistribution) -> list[dict]:
    """``rows`` with every bound route refused (``None``, vacuous, :func:`mismatch_bound_reason`)
    and the nominal model's terms (``alpha``, ``beta``, ``c_e``, ``rho``, ``L``, ``L_P``,
    ``e0_P``) ``None`` under a non-nominal ``dist``; unchanged under the nominal one (the
    measured columns, ``e0``, ``D``, the fitted ``alpha_fit``/``beta_fit``, stay)."""
    if dist.nominal:
        return rows
    reason = mismatch_bound_reason(dist)
    out = []
    for row in rows:
        row = dict(row)
        for r in _ROUTES:
            if r in row:
                row[r] = None
                row[f"{r}_vacuous"] = True
                row[f"{r}_reason"] = reason
        for k in _NOMINAL_TERMS:  # the nominal model's terms: not this plant's
            if k in row:
                row[k] = None
        out.append(row)
    return out
