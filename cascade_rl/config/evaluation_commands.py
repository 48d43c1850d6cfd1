"""The schemas of the evaluation commands: what ``transfer``, ``sweep`` and ``certify`` share
(:class:`EvaluationCommandConfig`, with the Monte-Carlo certificate :class:`ConfidenceConfig`)
and each command's own (:class:`TransferConfig`, :class:`SweepConfig`, :class:`CertifyConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cascade_rl.config.checks import ConfigError, check_choice, check_range
from cascade_rl.config.checks import fail as _fail
from cascade_rl.config.common import EvalConfig, LoggerConfig, check_device
from cascade_rl.config.limits import LimitsConfig
from cascade_rl.config.memory import check_grid_memory

__all__ = ["ConfidenceConfig", "ShardConfig", "EvaluationCommandConfig", "TransferConfig",
           "SweepConfig", "CertifyConfig"]

_range, _choice = check_range, check_choice


@dataclass
class ConfidenceConfig:
    """The Monte-Carlo certificate of the gain pairs (``docs/certify.md``, ``docs/spec.md`` §8).

    An exact (Clopper–Pearson) one-sided upper bound on each pair's failure probability from
    its episodes; a pair is certified when the bound is at most ``target_failure``.
    ``region``: ``joint`` makes the certified set hold simultaneously over the ``m`` pairs at
    ``level`` (Bonferroni: each pair at ``1 - (1 - level) / m``; with 0 failures that needs
    ``N >= ln(m / (1 - level)) / target_failure``, 756 for the paper's 99 pairs), ``per_pair``
    each pair on its own at ``level`` (``N >= 299``). ``design``: ``fixed`` certifies from the
    sweep's ``eval.num_initial_states`` episodes; ``adaptive`` samples the pairs in ``rounds``
    rounds of fresh initial conditions (the first with ``first_round`` episodes per pair),
    stops a pair once certified or refuted, and spends ``final_share`` of each pair's error at
    the last look and the rest evenly over the earlier ones
    (:func:`~cascade_rl.safety.sequential.plan_rounds`)."""

    level: float = 0.95
    target_failure: float = 0.01
    region: str = "joint"
    design: str = "fixed"
    rounds: int = 6
    first_round: int = 100
    final_share: float = 0.9

    def check(self, p: str) -> None:
        _range(f"{p}.level", self.level, 0, 1, lo_open=True, hi_open=True)
        _range(f"{p}.target_failure", self.target_failure, 0, 1, lo_open=True, hi_open=True)
        _choice(f"{p}.region", self.region, ("joint", "per_pair"))
        _choice(f"{p}.design", self.design, ("fixed", "adaptive"))
        _int_range(f"{p}.rounds", self.rounds, 1, 100)
        _int_range(f"{p}.first_round", self.first_round, 1, 10**7)
        _range(f"{p}.final_share", self.final_share, 0, 1, lo_open=True)
        if self.rounds > 1 and self.final_share == 1:
            _fail(f"{p}.final_share", self.final_share,
                  f"< 1 with {p}.rounds={self.rounds} (the earlier looks need some error)")


@dataclass
class ShardConfig:
    """This job's share of the grid: shard ``index`` of ``count`` (contiguous, balanced pairs;
    :func:`~cascade_rl.evaluation.certification.shard_pairs`), certified under the plan made
    for the whole grid, so the jobs' ``sweep.json`` join into the whole sweep's
    (``python -m cascade_rl.report MULTIRUN_DIR``; ``docs/certify.md``, "Sharded")."""

    index: int = 0
    count: int = 1

    def check(self, p: str) -> None:
        _int_range(f"{p}.count", self.count, 1, 10**6)
        _int_range(f"{p}.index", self.index, 0, self.count - 1)


def _int_range(key: str, value, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(key, value, f"an integer in [{lo}, {hi}]")
    _range(key, value, lo, hi)


@dataclass
class EvaluationCommandConfig:
    """What ``transfer``, ``sweep`` and ``certify`` share: the policy file, the plant's nodes
    (``env``, ``inner_loop``, ``grid``), the evaluation set, tracking, the theorem's ``delta``
    and Lyapunov ``margin`` (see ``safety.lyapunov_certificate``), the output and the device."""

    policy: str = "results/policy.pt"
    env: Any = None
    inner_loop: Any = None
    grid: Any = None
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(backend="none"))
    delta: float = 0.025
    lyapunov_margin: float = 0.2
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    #: what one run may cost (episodes, env-steps), checked before any work
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    output: str = "result.json"
    device: str = "cpu"
    threads: int = 1
    #: worker processes of the rollouts (0: one per core); the results do not depend on it
    workers: int = 0
    #: envs per block of the certificate's episodes
    block_envs: int = 4096
    #: continue the certificate from the run dir's finished rounds (same plan only)
    resume: bool = False
    shard: ShardConfig = field(default_factory=ShardConfig)
    #: compile the env step with ``torch.compile(fullgraph=True)`` (every rollout); results
    #: equal to eager within float32 rounding, not bit for bit (docs/performance.md)
    compile: bool = False

    def check(self, p: str = "") -> None:
        if not isinstance(self.policy, str) or not self.policy.strip():
            _fail("policy", self.policy, "a policy file, e.g. policy=results/policy.pt")
        _range("delta", self.delta, 0, 1, lo_open=True, hi_open=True)
        _range("lyapunov_margin", self.lyapunov_margin, 0, 1, lo_open=True)
        _range("threads", self.threads, 1, 1024)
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

    output: str = "transfer.json"

    def check(self, p: str = "") -> None:
        _one_shard(self)
        super().check(p)


@dataclass
class SweepConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.sweep``: the gain grid ``grid`` (gain name -> values, the plant's
    default from ``conf/env/<plant>.yaml``, e.g. ``grid.omega_n=[2,3,4]``) as one batch."""

    output: str = "sweep.json"
    #: also write the report (table + heatmaps) next to ``output`` and log it with ``logger``.
    report: bool = False


@dataclass
class CertifyConfig(EvaluationCommandConfig):
    """``python -m cascade_rl.certify``: the Theorem-1 terms of a policy at one gain pair (or
    the grid ``gains``: gain name -> values, their product; null: ``inner_loop``'s pair), its
    bound, and the reduced-order ``delta_R`` that certifies ``target_delta``
    (``docs/certify.md``)."""

    gains: Any = None
    target_delta: float = 0.05
    output: str = "certify.json"
    table: str = "certify.csv"

    def check(self, p: str = "") -> None:
        _range("target_delta", self.target_delta, 0, 1, lo_open=True, hi_open=True)
        _one_shard(self)
        super().check(p)


def _one_shard(cfg) -> None:
    if cfg.shard.count != 1:
        _fail("shard.count", cfg.shard.count, "1 for this command (the sweep shards its grid: "
              "python -m cascade_rl.sweep shard.count=...)")
