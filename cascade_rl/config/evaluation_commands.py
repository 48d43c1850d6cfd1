"""The schemas of the evaluation commands: what ``transfer``, ``sweep`` and ``certify`` share
(:class:`EvaluationCommandConfig`, with the Monte-Carlo certificate :class:`ConfidenceConfig`)
and each command's own (:class:`TransferConfig`, :class:`SweepConfig`, :class:`CertifyConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cascade_rl.config.checks import ConfigError, check_fields, check_range, setting
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import (
    COMPILE_HELP,
    TANH_KERNELS,
    EvalConfig,
    LoggerConfig,
    check_device,
)
from cascade_rl.config.limits import LimitsConfig
from cascade_rl.config.memory import check_grid_memory
from cascade_rl.config.mismatch import DEFAULT_LADDER, MismatchConfig

__all__ = ["ConfidenceConfig", "ShardConfig", "EvaluationCommandConfig", "TransferConfig",
           "SweepConfig", "CertifyConfig", "LadderConfig"]


@dataclass
class ConfidenceConfig:
    """The Monte-Carlo certificate of the gain pairs (``docs/certify.md``, ``docs/spec.md`` §8):
    an exact (Clopper–Pearson) upper bound on each pair's failure probability from its episodes;
    the adaptive design's rounds: :func:`~cascade_rl.safety.sequential.plan_rounds`."""

    level: float = setting(
        0.95, "Monte-Carlo certificate: the stated confidence (family-wise over the pairs with "
        "region=joint) of the exact (Clopper-Pearson) one-sided upper bounds on the failure "
        "probability", low=0, high=1, lo_open=True, hi_open=True)
    target_failure: float = setting(
        0.01, "a pair is certified when its upper bound is <= this (with 0 failures: N >= "
        "ln(m / (1 - level)) / target_failure jointly, 756 for 99 pairs; ln(1 / (1 - level)) / "
        "target_failure per pair, 299)", low=0, high=1, lo_open=True, hi_open=True)
    region: str = setting(
        "joint", "`joint`: the certified set holds simultaneously over the pairs at `level` "
        "(Bonferroni, each pair at 1 - (1 - level)/m); `per_pair`: each pair on its own",
        choices=("joint", "per_pair"))
    design: str = setting(
        "fixed", "`fixed`: certify from the eval.num_initial_states episodes; `adaptive`: rounds "
        "of fresh initial conditions, a pair stops once certified or refuted (error spending, "
        "docs/certify.md)", choices=("fixed", "adaptive"))
    rounds: int = setting(6, "adaptive design: planned rounds R (looks per pair)")
    first_round: int = setting(100, "adaptive design: episodes per pair in the first round (the "
                               "rounds grow geometrically to the N that certifies with 0 "
                               "failures at the last look)")
    final_share: float = setting(0.9, "adaptive design: share of each pair's error spent at the "
                                 "last look (the rest split evenly over the earlier looks)")

    def check(self, p: str) -> None:
        check_fields(self, p)
        _int_range(f"{p}.rounds", self.rounds, 1, 100)
        _int_range(f"{p}.first_round", self.first_round, 1, 10**7)
        check_range(f"{p}.final_share", self.final_share, 0, 1, lo_open=True)
        if self.rounds > 1 and self.final_share == 1:
            _fail(f"{p}.final_share", self.final_share,
                  f"< 1 with {p}.rounds={self.rounds} (the earlier looks need some error)")


@dataclass
class ShardConfig:
    """This job's share of the grid: shard ``index`` of ``count`` (contiguous, balanced pairs;
    :func:`~cascade_rl.evaluation.certification.shard_pairs`), certified under the plan made
    for the whole grid, so the jobs' ``sweep.json`` join into the whole sweep's
    (``python -m cascade_rl.report MULTIRUN_DIR``; ``docs/certify.md``, "Sharded")."""

    index: int = setting(0, "this job's shard of the grid's pairs (0-based), certified under "
                         "the whole grid's plan")
    count: int = setting(1, "shards the grid is split into (one job each, e.g. a Hydra multirun "
                         "`shard.index=0,1 shard.count=2`; `report` joins them)")

    def check(self, p: str) -> None:
        _int_range(f"{p}.count", self.count, 1, 10**6)
        _int_range(f"{p}.index", self.index, 0, self.count - 1)


def _int_range(key: str, value, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(key, value, f"an integer in [{lo}, {hi}]")
    check_range(key, value, lo, hi)


@dataclass
class EvaluationCommandConfig:
    """What ``transfer``, ``sweep`` and ``certify`` share: the policy file, the plant's nodes
    (``env``, ``inner_loop``, ``grid``), the evaluation set, tracking, the theorem's ``delta``
    and Lyapunov ``margin`` (see ``safety.lyapunov_certificate``), the output and the device."""

    policy: str = setting("results/policy.pt", "path of a policy file written by `train`")
    env: Any = None
    inner_loop: Any = None
    grid: Any = None
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    delta: float = setting(0.025, "delta used in the bound (the larger of it and the measured "
                           "reduced-model failure)", low=0, high=1, lo_open=True, hi_open=True)
    lyapunov_margin: float = setting(0.2, "margin of the analytic Lyapunov certificate (see "
                                     "`safety.lyapunov_certificate`)", low=0, high=1,
                                     lo_open=True)
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    #: what one run may cost (episodes, env-steps), checked before any work
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    mismatch: MismatchConfig = setting(
        MismatchConfig(), "the deployed plant's distribution (`conf/mismatch/`; default: the "
        "nominal plant): each episode runs on its own plant drawn with its initial condition "
        "(docs/mismatch.md)")
    output: str = setting("result.json", "file written in the run dir")
    device: str = setting("cpu", "`cpu`, `cuda`, `cuda:N` or `mps`")
    threads: int = setting(1, "torch threads", low=1, high=1024)
    workers: int = setting(0, "worker processes of the rollouts, one torch thread each (0: one "
                           "per core); the results do not depend on it")
    block_envs: int = setting(16384, "envs per block of the certificate's episodes (blocks cut "
                              "across pairs; the counts do not depend on it)")
    resume: bool = setting(False, "continue the certificate after the run dir's last finished "
                           "round (`certificate_state.json`; a changed plan is refused)")
    shard: ShardConfig = field(default_factory=ShardConfig)
    compile: bool = setting(False, COMPILE_HELP)
    tanh: str = setting("sigmoid", "the policy's hidden tanh in the rollouts: `sigmoid` "
                        "(2 sigmoid(2x) - 1 folded into the weights: 1.8x the env-steps per "
                        "CPU-second on the 2-core AVX2 VM, its error against float64 at most "
                        "4x torch.tanh's) or `torch` (torch.tanh, the module's values bit for "
                        "bit); docs/performance.md", choices=TANH_KERNELS)

    def check(self, p: str = "") -> None:
        if not isinstance(self.policy, str) or not self.policy.strip():
            _fail("policy", self.policy, "a policy file, e.g. policy=results/policy.pt")
        check_fields(self, "")
        _int_range("workers", self.workers, 0, 1024)
        _int_range("block_envs", self.block_envs, 1, 2**24)
        check_device(self.device)
        try:  # refused before any work, not after the initial states and the reduced rollout
            check_grid_memory(self.eval.num_initial_states, self.env.max_steps)
        except ValueError as err:
            raise ConfigError(f"invalid config value eval.num_initial_states="
                              f"{self.eval.num_initial_states}: {err}") from None


@dataclass
class TransferConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.transfer``: one gain pair (``inner_loop``'s) on the closed loop."""

    output: str = setting("transfer.json", "file written in the run dir")

    def check(self, p: str = "") -> None:
        _one_shard(self)
        super().check(p)


@dataclass
class SweepConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.sweep``: the gain grid ``grid`` (gain name -> values, the plant's
    default from ``conf/env/<plant>.yaml``, e.g. ``grid.omega_n=[2,3,4]``) as one batch."""

    output: str = setting("sweep.json", "file written in the run dir (schema in docs/sweep.md)")
    eval: EvalConfig = field(default_factory=lambda: EvalConfig(num_initial_states=1000))
    report: bool = setting(False, "also write the report (tables and heatmaps) beside the sweep "
                           "and log it with `logger`")


@dataclass
class CertifyConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.certify``: the Theorem-1 terms of a policy at one gain pair (or
    the grid ``gains``: gain name -> values, their product; null: ``inner_loop``'s pair), its
    bound, and the reduced-order ``delta_R`` that certifies ``target_delta``
    (``docs/certify.md``)."""

    gains: Any = setting(None, "the gain pairs to certify: a mapping gain name -> list of values, "
                         "their product; a gain left out takes inner_loop's value (null: "
                         "inner_loop's pair), e.g. `'gains={omega_n: [2, 6], zeta: [0.2, "
                         "0.7]}'`")
    target_delta: float = setting(0.05, "target full-order failure probability the certified "
                                  "delta_R is computed for", low=0, high=1, lo_open=True,
                                  hi_open=True)
    output: str = setting("certify.json", "file written in the run dir")
    table: str = setting("certify.csv", "CSV table written in the run dir")

    def check(self, p: str = "") -> None:
        _one_shard(self)
        super().check(p)


def _one_shard(cfg) -> None:
    if cfg.shard.count != 1:
        _fail("shard.count", cfg.shard.count, "1 for this command (the sweep shards its grid: "
              "python -m cascade_rl.sweep shard.count=...)")


@dataclass
class LadderConfig(SweepConfig):
    """``python -m cascade_rl.ladder``: the sweep's certificate at each of ``levels``."""

    levels: list[MismatchConfig] = setting(
        list(DEFAULT_LADDER), "the mismatch levels, in order (each as `mismatch=`; their names "
        "label the picture); the default: cascade_rl.config.mismatch.DEFAULT_LADDER")
    output: str = setting("ladder.json", "file written in the run dir (besides ladder.md, "
                          "ladder.png and levels/)")

    def check(self, p: str = "") -> None:
        super().check(p)
        _one_shard(self)
        if not self.levels:
            _fail("levels", self.levels, "a non-empty list of mismatch distributions")
        names = [m.name for m in self.levels]
        if len(set(names)) != len(names):
            _fail("levels", names, "levels with distinct names")
