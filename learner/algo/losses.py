"""The IMPALA actor-critic loss on V-trace targets (Espeholt et al. 2018, Sec. 4.2).

``total = pg + baseline_cost * baseline + entropy_cost * entropy`` where, over the ``[T, B]`` unroll batch,

* ``pg = -sum(target_log_probs * pg_advantages)`` (``policy_loss="vtrace"``), or the PPO clipped surrogate
  on the same V-trace advantages (``policy_loss="ppo-clip"``);
* ``baseline = 0.5 * sum((vs - values)^2)``;
* ``entropy = -sum(entropy)`` (minimising it maximises the policy's entropy).

With ``reduction="sum"`` (IMPALA and torchbeast) every ``sum`` runs over T and B, so the loss and its
gradient grow with the batch; with ``"mean"`` they are averages. This choice sets the scale against which any
added regulariser is weighed: an EWC lambda tuned for summed losses (as in torchbeast-based code) is
about ``T * B`` times too strong for mean losses (``20 * 25 = 500`` with the paper's Table S1 settings).
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from curricula.schema_learning import LossConfig  # the loss settings are configuration (curricula owns them)
from learner.algo.vtrace import VTraceReturns, vtrace_from_importance_weights

class LossTerms(NamedTuple):
    """The loss and its parts (0-dim tensors).

    ``total`` is what to ``backward()``; ``pg``, ``baseline`` and ``entropy`` are the *unweighted* terms
    (``total = pg + baseline_cost * baseline + entropy_cost * entropy``) and keep their graph; ``entropy`` is
    the entropy *loss*, i.e. minus the reduced policy entropy. The rest are
    detached diagnostics: ``rho_mean`` (mean importance weight), ``rho_clip_fraction`` (fraction of rhos
    above ``clip_rho_threshold``, 0 when it is None), ``vs_mean`` and ``advantage_mean`` (of the V-trace pg
    advantages), ``approx_kl`` (an unbiased estimate of KL(behaviour || learner) over the batch from the
    sampled actions, ``mean((rho - 1) - log rho)``, Schulman's "k3"; it is >= 0 per sample).
    """

    total: torch.Tensor
    pg: torch.Tensor
    baseline: torch.Tensor
    entropy: torch.Tensor
    rho_mean: torch.Tensor
    rho_clip_fraction: torch.Tensor
    vs_mean: torch.Tensor
    advantage_mean: torch.Tensor
    approx_kl: torch.Tensor


def _reduce(x: torch.Tensor, reduction: str) -> torch.Tensor:
    return x.sum() if reduction == "sum" else x.mean()


def vtrace_targets(log_rhos: torch.Tensor, discounts: torch.Tensor, rewards: torch.Tensor, values: torch.Tensor,
                   bootstrap_value: torch.Tensor, cfg: LossConfig) -> VTraceReturns:
    """V-trace value targets and pg advantages with the clipping thresholds and lambda of ``cfg``."""
    return vtrace_from_importance_weights(log_rhos, discounts, rewards, values, bootstrap_value,
                                          clip_rho_threshold=cfg.clip_rho_threshold,
                                          clip_pg_rho_threshold=cfg.clip_pg_rho_threshold, lambda_=cfg.lambda_)


def impala_loss(
    target_log_probs: torch.Tensor,
    behaviour_log_probs: torch.Tensor,
    entropy: torch.Tensor,
    values: torch.Tensor,
    bootstrap_value: torch.Tensor,
    rewards: torch.Tensor,
    discounts: torch.Tensor,
    cfg: LossConfig,
    targets: VTraceReturns | None = None,
) -> LossTerms:
    """IMPALA's loss on one ``[T, B]`` batch of unrolls, with V-trace targets from the learner's values.

    Args:
        target_log_probs: ``[T, B]`` log pi(a_t|x_t) under the learner's policy (with gradient).
        behaviour_log_probs: ``[T, B]`` log mu(a_t|x_t) recorded by the actor (treated as constants).
        entropy: ``[T, B]`` entropy of the learner's policy at x_t (with gradient; masked for categorical heads).
        values: ``[T, B]`` V(x_t) from the learner (with gradient).
        bootstrap_value: ``[B]`` V(x_T) from the learner (used as a constant).
        rewards: ``[T, B]`` rewards, truncation bootstraps folded in (see :mod:`learner.algo.vtrace`).
        discounts: ``[T, B]`` ``gamma * (1 - terminated)``, zero at truncated steps.
        cfg: loss settings.
        targets: V-trace targets computed earlier (PPO epochs reuse the batch's targets from before the
            first gradient step); None computes them here from ``values`` and the importance weights.

    ``policy_loss="ppo-clip"`` uses ``-min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A)`` with
    ``ratio = exp(target_log_probs - behaviour_log_probs)`` and ``A`` the V-trace pg advantages, which already
    carry ``min(clip_pg_rho_threshold, rho)``; this is Sample Factory's APPO recipe (off-policy samples are
    weighted by both factors). ``normalize_advantages`` standardises ``A`` over the batch first.
    """
    shape = target_log_probs.shape
    for name, tensor in (
        ("behaviour_log_probs", behaviour_log_probs),
        ("entropy", entropy),
        ("values", values),
        ("rewards", rewards),
        ("discounts", discounts),
    ):
        if tensor.shape != shape:
            raise ValueError(
                f"{name}: expected shape {tuple(shape)} (that of target_log_probs), got {tuple(tensor.shape)}"
            )

    behaviour_log_probs = behaviour_log_probs.detach()
    log_rhos = target_log_probs.detach() - behaviour_log_probs
    vtrace = targets if targets is not None else vtrace_targets(
        log_rhos, discounts, rewards, values.detach(), bootstrap_value.detach(), cfg)
    advantages = vtrace.pg_advantages
    if cfg.normalize_advantages:
        # population std (correction=0): defined for a batch of one step too
        advantages = (advantages - advantages.mean()) / (advantages.std(correction=0) + 1e-8)

    if cfg.policy_loss == "vtrace":
        pg_per_step = -target_log_probs * advantages
    else:
        ratio = torch.exp(target_log_probs - behaviour_log_probs)
        clipped_ratio = torch.clamp(ratio, 1.0 - cfg.ppo_clip, 1.0 + cfg.ppo_clip)
        pg_per_step = -torch.minimum(ratio * advantages, clipped_ratio * advantages)

    pg = _reduce(pg_per_step, cfg.reduction)
    baseline = 0.5 * _reduce((vtrace.vs - values).pow(2), cfg.reduction)
    entropy_loss = -_reduce(entropy, cfg.reduction)
    total = pg + cfg.baseline_cost * baseline + cfg.entropy_cost * entropy_loss

    with torch.no_grad():
        rhos = torch.exp(log_rhos)
        if cfg.clip_rho_threshold is None:
            clip_fraction = torch.zeros((), dtype=rhos.dtype, device=rhos.device)
        else:
            clip_fraction = (rhos > cfg.clip_rho_threshold).to(rhos.dtype).mean()
        return LossTerms(
            total=total,
            pg=pg,
            baseline=baseline,
            entropy=entropy_loss,
            rho_mean=rhos.mean(),
            rho_clip_fraction=clip_fraction,
            vs_mean=vtrace.vs.mean(),
            advantage_mean=vtrace.pg_advantages.mean(),
            approx_kl=(torch.expm1(log_rhos) - log_rhos).mean(),
        )


__all__ = ["LossConfig", "LossTerms", "impala_loss", "vtrace_targets"]
