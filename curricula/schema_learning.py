"""The learning settings of a run configuration: the learner process, the loss and the optimiser.

Part of :class:`curricula.schema.RunConfig` (its ``learner:``, ``loss:`` and ``optimizer:`` blocks),
validated at load like the rest of it. :class:`LossConfig` lives here, with the configuration, and is
what ``learner.algo.losses`` computes with (it imports it from here).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional

from curricula.limits import MAX_COUNT, MAX_LR, MAX_REWARD, MAX_THREADS, MAX_WEIGHT
from curricula.validate import setting as _f

_REDUCTIONS = ("sum", "mean")
_POLICY_LOSSES = ("vtrace", "ppo-clip")


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class LossConfig:
    """Settings of :func:`impala_loss`; validated on construction, immutable afterwards."""

    discount: float = field(default=0.99, metadata={"min": 0.0, "max": 1.0})
    """gamma in [0, 1]. Not read by :func:`impala_loss` (which takes ``discounts``); the learner builds
    ``discounts = discount * (1 - terminated)`` from it and folds truncation bootstraps into the rewards."""
    baseline_cost: float = field(default=0.5, metadata={"min": 0.0, "max": MAX_WEIGHT})
    """>= 0. Weight of the (unweighted) baseline loss in ``total``."""
    entropy_cost: float = field(default=0.01, metadata={"min": 0.0, "max": MAX_WEIGHT})
    """>= 0. Weight of the entropy loss in ``total`` (paper Table S1: 0.01)."""
    clip_rho_threshold: float | None = field(default=1.0, metadata={"min": 0.0, "max": MAX_WEIGHT})
    """> 0 or None. V-trace rho-bar for the value targets; None disables clipping."""
    clip_pg_rho_threshold: float | None = field(default=1.0, metadata={"min": 0.0, "max": MAX_WEIGHT})
    """> 0 or None. Clipping of rho in the policy-gradient advantages; None disables clipping."""
    lambda_: float = field(default=1.0, metadata={"min": 0.0, "max": 1.0})
    """In [0, 1]. V-trace trace-cutting factor ``c_s = lambda_ * min(1, rho_s)``; 1 is IMPALA."""
    reduction: str = "sum"
    """"sum" over T and B (IMPALA/torchbeast; sets the scale of an EWC lambda) or "mean"."""
    policy_loss: str = "vtrace"
    """"vtrace" (IMPALA's policy gradient) or "ppo-clip" (clipped surrogate on the V-trace advantages)."""
    ppo_clip: float = field(default=0.2, metadata={"min": 0.0, "max": 1.0})
    """In (0, 1). PPO's epsilon: the ratio is clipped to [1 - ppo_clip, 1 + ppo_clip]. Only for "ppo-clip"."""
    normalize_advantages: bool = False
    """Standardise the pg advantages over the batch (``(A - mean) / (std + 1e-8)``) before the policy loss,
    as PPO implementations do per minibatch (rsl_rl, CleanRL). Makes the policy step independent of the
    reward scale (legged_gym's rewards are ~0.01 per step); the value targets are unchanged."""

    def __post_init__(self) -> None:
        if not _is_real(self.discount) or not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"discount: expected a number in [0, 1], got {self.discount!r}")
        for name in ("baseline_cost", "entropy_cost"):
            value = getattr(self, name)
            if not _is_real(value) or value < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {value!r}")
        for name in ("clip_rho_threshold", "clip_pg_rho_threshold"):
            value = getattr(self, name)
            if value is not None and (not _is_real(value) or value <= 0):
                raise ValueError(f"{name}: expected a number > 0 or None, got {value!r}")
        if not _is_real(self.lambda_) or not 0.0 <= self.lambda_ <= 1.0:
            raise ValueError(f"lambda_: expected a number in [0, 1], got {self.lambda_!r}")
        if self.reduction not in _REDUCTIONS:
            raise ValueError(f"reduction: expected one of {list(_REDUCTIONS)}, got {self.reduction!r}")
        if self.policy_loss not in _POLICY_LOSSES:
            raise ValueError(f"policy_loss: expected one of {list(_POLICY_LOSSES)}, got {self.policy_loss!r}")
        if not _is_real(self.ppo_clip) or not 0.0 < self.ppo_clip < 1.0:
            raise ValueError(f"ppo_clip: expected a number in (0, 1), got {self.ppo_clip!r}")
        if not isinstance(self.normalize_advantages, bool):
            raise ValueError(f"normalize_advantages: expected true or false, got {self.normalize_advantages!r}")


@dataclass(frozen=True)
class LearnerConfig:
    """The learner process."""

    batch_size: int = _f(32, "environment trajectories (columns) per update", min=1, max=MAX_COUNT)
    device: str = _f("auto", "torch device of the learner that `dpnet run` or `dpnet learner --config` starts "
                             "(--device overrides it): auto (a GPU when present, else CPU), cpu, cuda, cuda:N, mps")
    threads: int = _f(1, "torch intra-op threads of the learner", min=1, max=MAX_THREADS)
    publish_every: int = _f(1, "broadcast parameters every K updates", min=1, max=1_000_000)
    max_policy_lag: int = _f(50, "drop unrolls made by parameters more than this many versions old", min=0,
                             max=1_000_000)
    reward_clip: Optional[float] = _f(1.0, "clip rewards to [-c, c] (null: no clipping)", min=0.0,
                                        max=MAX_REWARD)
    checkpoint_every_s: float = _f(60.0, "seconds between periodic checkpoints; there is one at every task and "
                                         "stage boundary (after its EWC snapshot) and one at the end as well",
                                   min=1.0, max=1e7)
    log_every_s: float = _f(10.0, "seconds between progress lines", min=0.1, max=86400.0)
    epochs: int = _f(1, "passes over each batch (PPO epochs; 1 is IMPALA). With more than one gradient step "
                        "the V-trace targets are computed once per batch, before the first step", min=1,
                    max=1000)
    minibatches: int = _f(1, "gradient steps per pass: the batch is shuffled and split into this many "
                             "minibatches (of steps or columns, see minibatch_unit)", min=1,
                         max=MAX_COUNT)
    minibatch_unit: Literal["steps", "columns"] = _f(
        "steps", "what a minibatch is made of: random steps of the batch (PPO's sampling; the V-trace "
                 "targets are computed for the whole batch first) or whole columns (trajectories)")
    episode_window: int = _f(100, "episodes in the running mean return per task", min=1,
                             max=1_000_000)


@dataclass(frozen=True)
class OptimizerConfig:
    """The optimiser (IMPALA used RMSProp)."""

    name: Literal["rmsprop", "adam", "sgd"] = _f("rmsprop", "rmsprop, adam or sgd")
    lr: float = _f(6e-4, "learning rate", min=0.0, max=MAX_LR)
    eps: float = _f(0.01, "epsilon (RMSProp: 0.01 as in IMPALA/TorchBeast; Adam: 1e-8 is usual)", min=0.0, max=1.0)
    alpha: float = _f(0.99, "RMSProp smoothing constant", min=0.0, max=1.0)
    momentum: float = _f(0.0, "RMSProp/SGD momentum", min=0.0, max=1.0)
    betas: tuple[float, ...] = _f((0.9, 0.999), "Adam betas (each in [0, 1))", min=0.0, max=0.999999)
    weight_decay: float = _f(0.0, "weight decay", min=0.0, max=MAX_LR)
    grad_clip: Optional[float] = _f(40.0, "clip the global gradient norm (null: no clipping)", min=0.0,
                                    max=MAX_WEIGHT)
    lr_schedule: Literal["constant", "linear", "adaptive-kl"] = _f(
        "constant", "constant; linear decay to 0 over the budget; or adaptive-kl (rsl_rl's PPO schedule: after "
        "each gradient step the lr is divided by 1.5 when its approximate KL exceeds 2 x desired_kl and "
        "multiplied by 1.5 below desired_kl / 2, kept in [1e-5, 1e-2]; a stage start resets it to the stage lr)")
    desired_kl: float = _f(0.01, "adaptive-kl: the target KL(behaviour || learner) per gradient step", min=1e-6,
                         max=10.0)
    critic_lr_scale: float = _f(1.0, "the critic's lr (separate critic trunk and value head) is lr x this; "
                                     "> 1 lets the value function keep ahead of the policy", min=1e-6,
                              max=1e6)
    gate_lr_scale: float = _f(1.0, "DPNet's gate networks (backbone and branch gates) train at lr x this: a gate "
                                   "starts saturated (0.99 / 0.01), so its gradient is ~100x smaller than the "
                                   "rest of the network's", min=1e-6, max=1e6)
    gate_eps: Optional[float] = _f(None, "the optimiser's eps for DPNet's gate networks (null: eps); with RMSProp's "
                                         "eps 0.01 the gates' small gradients move them by lr x g / 0.01",
                                   min=0.0, max=1.0)
