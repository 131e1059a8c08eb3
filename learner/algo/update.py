"""One learner update: forward the batch, build V-trace inputs, compute the IMPALA loss, step.

Conventions (IMPALA): time-major ``[T, B]``; ``discounts = gamma * (1 - terminated)``; rewards are
clipped to ``[-c, c]`` first; a step truncated by a time limit bootstraps from the episode's last
observation: ``gamma * V(trunc_obs)`` (current network, no gradient) is added to the clipped reward
and the discount there is zeroed -- exactly the V-trace target with a bootstrap at that step. A
recurrent model is re-run over each column from its initial core state (:func:`forward_batch`) and its
V(trunc_obs) uses the pre-reset state at that step (:func:`truncation_values`). Given a CPU-time ledger
(``cpu``, :mod:`protocol.cputime`), each gradient step charges its backward pass to ``backward`` and its
clipping and optimiser step to ``optimizer``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import re

from dataclasses import dataclass
from typing import Any, Callable, Optional

import torch
from torch import nn

from learner.transport.batching import Batch
from learner.models.distributions import (
    categorical_entropy,
    categorical_log_prob,
    gaussian_entropy,
    gaussian_log_prob,
)
from learner.algo.grad_share import gradient_share, term_gradients
from learner.algo.losses import LossConfig, LossTerms, impala_loss, vtrace_targets
from learner.algo.vtrace import VTraceReturns
from learner.models.base import ActorCritic, ModelOutput
from protocol.cputime import CpuLedger, clock

#: An extra loss term (EWC, ...): model -> (name, scalar tensor).
ExtraLoss = Callable[[nn.Module], tuple[str, torch.Tensor]]


@dataclass
class UpdateResult:
    """What one update reports (plain floats, for metrics)."""

    terms: dict[str, float]
    grad_norm: float
    output: Optional[ModelOutput] = None


def episode_starts(batch: Batch) -> torch.Tensor:
    """``[T+1, B]`` bool: where a new episode starts with obs[t] (an episode ended at step t-1); False at
    t = 0, whose state the unroll's initial core state already is (the actor zeroed it after an end)."""
    ended = batch.terminated | batch.truncated
    return torch.cat([torch.zeros_like(ended[:1]), ended], dim=0)


def forward_batch(model: ActorCritic, batch: Batch, record: bool = False) -> ModelOutput:
    """Run the model over the ``[T+1, B]`` observations: one pass over all of them for a feed-forward
    model; a recurrent one re-runs its core from each column's initial state (``batch.core_state``),
    zeroing it where an episode starts, exactly as the actor did (:mod:`learner.models.core`)."""
    if not model.recurrent:
        return model.forward_sequence(batch.obs, record=record)[0]
    if set(batch.core_state) != set(model.core_shapes()):
        raise ValueError(f"a recurrent model needs the batch's core state {sorted(model.core_shapes())}, "
                         f"got {sorted(batch.core_state)}")
    return model.forward_sequence(batch.obs, episode_starts(batch), batch.core_state, record=record)[0]


def truncation_values(model: ActorCritic, batch: Batch, out: ModelOutput) -> torch.Tensor:
    """V(trunc_obs) ``[K]`` of the truncated episodes' last observations (no gradient).

    A recurrent model reads it with the state its core had after step t of that column (``out.core``),
    i.e. just before the reset that starts the next episode: the state the episode would have continued
    with had the time limit not cut it.
    """
    with torch.no_grad():
        if not model.recurrent:
            return model(batch.trunc_obs).value.float()
        t, b = batch.trunc_index[:, 0].long(), batch.trunc_index[:, 1].long()
        state = {k: v[t, b].detach() for k, v in out.core.items()}
        return model.value_from_state(batch.trunc_obs, state).float()


def _log_prob_entropy(head: str, policy: torch.Tensor, log_std: Optional[torch.Tensor],
                      mask: Optional[torch.Tensor], actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """log pi(actions) and the policy entropy per step, for a categorical (masked logits) or Gaussian head."""
    if head == "categorical":
        return categorical_log_prob(policy, mask, actions), categorical_entropy(policy, mask)
    return gaussian_log_prob(policy, log_std, actions), gaussian_entropy(log_std, policy.shape)


def _loss_inputs(model: ActorCritic, batch: Batch, cfg: LossConfig, reward_clip: Optional[float],
                 out: ModelOutput, bootstrap: bool = True) -> tuple[torch.Tensor, ...]:
    """``(target_logp, entropy, values [T+1, B], rewards, discounts)`` of ``batch`` under ``out``; the
    rewards are clipped and carry the truncation bootstraps (skipped with ``bootstrap=False``)."""
    T1, B = batch.obs.shape[:2]
    values_all = out.value.reshape(T1, B)
    policy = out.policy.reshape(T1, B, -1)[:-1]
    log_std = out.log_std
    if log_std is not None and log_std.dim() > 1:
        log_std = log_std.reshape(T1, B, -1)[:-1]
    mask = batch.mask.unsqueeze(0) if batch.mask is not None else None
    target_logp, entropy = _log_prob_entropy(model.head, policy, log_std, mask, batch.actions)
    rewards = batch.rewards.float()
    if reward_clip is not None:
        rewards = rewards.clamp(-reward_clip, reward_clip)
    discounts = cfg.discount * (~batch.terminated).float()
    if bootstrap and batch.trunc_index.shape[0]:
        t, b = batch.trunc_index[:, 0], batch.trunc_index[:, 1]
        v_final = truncation_values(model, batch, out)
        rewards = rewards.clone()
        discounts = discounts.clone()
        rewards[t, b] += cfg.discount * v_final
        discounts[t, b] = 0.0
    return target_logp, entropy, values_all, rewards, discounts


def compute_loss(model: ActorCritic, batch: Batch, cfg: LossConfig, reward_clip: Optional[float],
                 out: Optional[ModelOutput] = None,
                 targets: Optional[VTraceReturns] = None) -> tuple[LossTerms, ModelOutput]:
    """The IMPALA loss of ``batch`` under ``model`` (see the module docstring for conventions); with
    ``targets`` (from :func:`batch_targets`) the V-trace targets are those instead of being recomputed."""
    out = out if out is not None else forward_batch(model, batch)
    target_logp, entropy, values_all, rewards, discounts = _loss_inputs(model, batch, cfg, reward_clip, out,
                                                                        bootstrap=targets is None)
    terms = impala_loss(target_logp, batch.behaviour_logp, entropy, values_all[:-1], values_all[-1], rewards,
                        discounts, cfg, targets=targets)
    return terms, out


@torch.no_grad()
def batch_targets(model: ActorCritic, batch: Batch, cfg: LossConfig, reward_clip: Optional[float]) -> VTraceReturns:
    """V-trace targets and pg advantages of the whole ``batch`` under the current network (no gradient)."""
    out = forward_batch(model, batch)
    target_logp, _e, values_all, rewards, discounts = _loss_inputs(model, batch, cfg, reward_clip, out)
    return vtrace_targets(target_logp - batch.behaviour_logp, discounts, rewards, values_all[:-1], values_all[-1],
                          cfg)


def apply_update(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: Batch, cfg: LossConfig,
                 reward_clip: Optional[float], grad_clip: Optional[float],
                 extra_losses: tuple[ExtraLoss, ...] = (), record: bool = False, epochs: int = 1,
                 minibatches: int = 1, after_step: Optional[Callable[[dict[str, float]], None]] = None,
                 generator: Optional[torch.Generator] = None, minibatch_unit: str = "steps",
                 cpu: Optional[CpuLedger] = None, normalize_once: bool = True, pull: bool = False) -> UpdateResult:
    """Update on ``batch``: ``epochs`` passes, each over ``minibatches`` shuffled subsets of its steps
    (``minibatch_unit="steps"``, as PPO samples them) or of its columns (``"columns"``: whole
    trajectories) -- PPO-style; 1 x 1 is IMPALA's single step. With more than one gradient step the
    V-trace targets and advantages are computed once, with the network as it is before the first step,
    and reused by every step (as
    PPO computes its advantages once per batch: recomputed with a critic already fitted to the batch they
    would shrink to noise). Each step adds the extra terms, clips the gradient norm and steps;
    ``after_step(terms)`` runs after each (the adaptive-KL schedule). The observation normaliser, if any,
    folds the batch in once, after the steps: the actors acted with the statistics before this batch, so
    the loss uses those too (folded in first, they shifted every mean before the first step: KL up to
    0.05 between the acting and the learning policy in the first updates of a locomotion run).

    With more than one forward of the batch and an observation normaliser, the batch is standardised once
    and every forward takes it as it is (``normalize_once``; the same result to the bit: the statistics are
    fixed during the update and the operation is elementwise).

    With ``pull`` the first gradient step also measures how hard each extra term pulls
    (:mod:`learner.algo.grad_share`: ``<name>_grad_norm``, ``_share``, ``_dominant``; about as much CPU as the
    term itself, so the caller samples it).

    Returns the terms averaged over the gradient steps (``gradient_steps`` = their number, when > 1,
    and ``approx_kl_start``, the first step's KL; the pull is the first step's) and the mean gradient norm.
    """
    T, B = batch.rewards.shape
    by_steps = minibatch_unit == "steps"
    if minibatch_unit not in ("steps", "columns"):
        raise ValueError(f"minibatch_unit: expected 'steps' or 'columns', got {minibatch_unit!r}")
    parts = max(1, min(int(minibatches), T * B if by_steps else B))
    if by_steps and parts > 1 and model.recurrent:
        raise ValueError("minibatch_unit: steps minibatches cut the sequences a recurrent core re-runs; "
                         "use minibatch_unit: columns")
    epochs = max(1, int(epochs))
    raw_obs = batch.obs
    once = normalize_once and epochs * parts > 1 and hasattr(model, "given_normalized")
    if once:
        batch = dataclasses.replace(batch, obs=model.normalize(batch.obs), trunc_obs=model.normalize(batch.trunc_obs))
    with model.given_normalized() if once else contextlib.nullcontext():
        results, recorded = _epochs(model, optimizer, batch, cfg, reward_clip, grad_clip, extra_losses, record,
                                    epochs, parts, by_steps, after_step, generator, cpu, pull)
    if hasattr(model, "update_normalizer"):  # after the steps: the loss saw the statistics the actors used
        model.update_normalizer(raw_obs.reshape(-1, *raw_obs.shape[2:]))
    if len(results) == 1:
        return results[0]
    terms = {k: sum(r.terms[k] for r in results) / len(results) for k in results[-1].terms}
    terms.update({k: v for k, v in results[0].terms.items() if k not in terms})  # the pull: first step only
    terms["gradient_steps"] = float(len(results))
    terms["approx_kl_start"] = results[0].terms["approx_kl"]  # behaviour vs learner before any step
    return UpdateResult(terms=terms, grad_norm=sum(r.grad_norm for r in results) / len(results),
                        output=recorded)


def _epochs(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: Batch, cfg: LossConfig,
            reward_clip: Optional[float], grad_clip: Optional[float], extra_losses: tuple[ExtraLoss, ...],
            record: bool, epochs: int, parts: int, by_steps: bool,
            after_step: Optional[Callable[[dict[str, float]], None]], generator: Optional[torch.Generator],
            cpu: Optional[CpuLedger], pull: bool = False) -> tuple[list[UpdateResult], Optional[ModelOutput]]:
    """The gradient steps of :func:`apply_update`: its results and the analysis record (or None)."""
    T, B = batch.rewards.shape
    targets = batch_targets(model, batch, cfg, reward_clip) if epochs * parts > 1 else None
    recorded = None
    if record and epochs * parts > 1:
        # the analysis record (EDD) must cover the whole [T+1, B] batch, column by column: a minibatch's
        # forward covers a subset (random steps or columns), so record a no-grad forward of the batch
        with torch.no_grad():
            recorded = forward_batch(model, batch, record=True)
        record = False
    results: list[UpdateResult] = []
    for _ in range(epochs):
        if parts == 1:
            steps = [lambda: _gradient_step(model, optimizer, batch, cfg, reward_clip, grad_clip, extra_losses,
                                            record and not results, targets, cpu, pull and not results)]
        elif by_steps:
            order = torch.randperm(T * B, generator=generator).to(batch.rewards.device)
            steps = [lambda idx=idx: _sample_gradient_step(model, optimizer, batch, idx, targets, cfg, grad_clip,
                                                           extra_losses, record and not results, cpu,
                                                           pull and not results)
                     for idx in torch.tensor_split(order, parts)]
        else:
            order = torch.randperm(B, generator=generator)
            steps = [lambda c=c: _gradient_step(model, optimizer, batch.columns(c), cfg, reward_clip, grad_clip,
                                                extra_losses, record and not results,
                                                VTraceReturns(targets.vs[:, c], targets.pg_advantages[:, c]), cpu,
                                                pull and not results)
                     for c in torch.tensor_split(order, parts)]
        for step in steps:
            res = step()
            if after_step is not None:
                after_step(res.terms)
            results.append(res)
    return results, recorded


def _gradient_step(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: Batch, cfg: LossConfig,
                   reward_clip: Optional[float], grad_clip: Optional[float],
                   extra_losses: tuple[ExtraLoss, ...], record: bool,
                   targets: Optional[VTraceReturns] = None, cpu: Optional[CpuLedger] = None,
                   pull: bool = False) -> UpdateResult:
    """One loss evaluation, backward pass and optimiser step on ``batch``."""
    out = forward_batch(model, batch, record=record)
    terms, out = compute_loss(model, batch, cfg, reward_clip, out, targets)
    return _step(model, optimizer, terms, out, grad_clip, extra_losses, record, cpu, pull)


def _sample_gradient_step(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: Batch, idx: torch.Tensor,
                          targets: VTraceReturns, cfg: LossConfig, grad_clip: Optional[float],
                          extra_losses: tuple[ExtraLoss, ...], record: bool,
                          cpu: Optional[CpuLedger] = None, pull: bool = False) -> UpdateResult:
    """One gradient step on the steps ``idx`` (flat ``t * B + b`` positions) of ``batch`` with fixed targets."""
    T, B = batch.rewards.shape
    t, b = idx // B, idx % B
    obs = batch.obs[t, b]
    out = model(obs, record=record)
    mask = batch.mask[b] if batch.mask is not None else None
    target_logp, entropy = _log_prob_entropy(model.head, out.policy, out.log_std, mask, batch.actions[t, b])
    row = lambda x: x.reshape(1, -1)  # noqa: E731 -- impala_loss takes [T, B]; here one row of N steps
    zeros = torch.zeros(1, idx.numel(), device=obs.device)
    terms = impala_loss(row(target_logp), row(batch.behaviour_logp[t, b]), row(entropy), row(out.value),
                        zeros[0], zeros, zeros, cfg,
                        targets=VTraceReturns(row(targets.vs[t, b]), row(targets.pg_advantages[t, b])))
    return _step(model, optimizer, terms, out, grad_clip, extra_losses, record, cpu, pull)


def _step(model: ActorCritic, optimizer: torch.optim.Optimizer, terms: LossTerms, out: ModelOutput,
          grad_clip: Optional[float], extra_losses: tuple[ExtraLoss, ...], record: bool,
          cpu: Optional[CpuLedger] = None, pull: bool = False) -> UpdateResult:
    """Add the extra terms to the loss, back-propagate, clip the gradient norm, step; report plain floats
    (``cpu``: charge the backward pass and the optimiser's part to the ledger)."""
    total = terms.total
    report = {"pg": terms.pg.item(), "baseline": terms.baseline.item(), "entropy": terms.entropy.item(),
              "rho_mean": terms.rho_mean.item(), "rho_clip_fraction": terms.rho_clip_fraction.item(),
              "vs_mean": terms.vs_mean.item(), "advantage_mean": terms.advantage_mean.item(),
              "approx_kl": terms.approx_kl.item()}
    if out.log_std is not None:  # Gaussian head: how far the means and the noise have moved
        with torch.no_grad():
            report["policy_mean_abs"] = out.policy.abs().mean().item()
            report["policy_std"] = out.log_std.exp().mean().item()
    trainable = [p for p in model.parameters() if p.requires_grad] if pull and extra_losses else []
    pulls = []  # each extra term's own gradient, for how hard it pulls (learner.algo.grad_share)
    for fn in extra_losses:
        name, value = fn(model)
        total = total + value
        report[name] = float(value.detach())
        if pull:
            pulls.append((name, term_gradients(value, trainable)))
    c = clock()
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    for name, grads in pulls:
        report.update(gradient_share(name, grads, trainable))
    if cpu is not None:
        c = cpu.lap("backward", c)
    params = [p for p in model.parameters() if p.grad is not None]
    if grad_clip is not None:
        norm = torch.nn.utils.clip_grad_norm_(params, grad_clip)
    else:
        norm = torch.linalg.vector_norm(torch.stack([p.grad.detach().norm() for p in params])) if params else torch.zeros(())
    optimizer.step()
    if cpu is not None:
        cpu.lap("optimizer", c)
    report["total"] = float(total.detach())
    return UpdateResult(terms=report, grad_norm=float(norm), output=out if record else None)


def adapt_lr_to_kl(optimizer: torch.optim.Optimizer, kl: float, desired_kl: float,
                   bounds: tuple[float, float] = (1e-5, 1e-2)) -> float:
    """rsl_rl's adaptive PPO schedule: lr / 1.5 when ``kl > 2 desired_kl``, lr x 1.5 when ``kl < desired_kl / 2``.

    Applied to every parameter group and kept within ``bounds``; returns the first group's new lr. A NaN
    ``kl`` leaves the lr unchanged.
    """
    for g in optimizer.param_groups:
        if kl > 2.0 * desired_kl:
            g["lr"] = max(g["lr"] / 1.5, bounds[0])
        elif kl < 0.5 * desired_kl:
            g["lr"] = min(g["lr"] * 1.5, bounds[1])
    return float(optimizer.param_groups[0]["lr"])


def is_critic_parameter(name: str) -> bool:
    """Whether a parameter (by ``named_parameters`` name) belongs to the critic only: a separate critic
    trunk or the value head. Shared trunks count as the actor's."""
    return "critic_trunk." in name or "critic_core." in name or "value_head." in name


def is_gate_parameter(name: str) -> bool:
    """Whether a parameter (by ``named_parameters`` name) belongs to one of DPNet's gate networks
    (``backbone_gates``, ``branch_gates``, ... in :mod:`learner.models.dpnet_stack`)."""
    return re.search(r"(^|\.)[a-z_]*gates\.", name) is not None


def set_base_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    """Set every group's lr to ``lr`` times its ``lr_scale`` (1 for the actor, ``critic_lr_scale`` for the
    critic, times ``gate_lr_scale`` for DPNet's gates)."""
    for g in optimizer.param_groups:
        g["lr"] = lr * g.get("lr_scale", 1.0)


def make_optimizer(model: nn.Module, name: str, lr: float, eps: float, alpha: float, momentum: float,
                   betas: tuple[float, ...], weight_decay: float,
                   critic_lr_scale: float = 1.0, gate_lr_scale: float = 1.0,
                   gate_eps: Optional[float] = None) -> torch.optim.Optimizer:
    """The optimiser the config names. With ``critic_lr_scale != 1`` the critic's parameters form a group
    whose lr is ``lr * critic_lr_scale``; with ``gate_lr_scale != 1`` or ``gate_eps`` set, DPNet's gate
    parameters form groups of their own with ``lr x gate_lr_scale`` (times the critic's scale for the
    critic's gates) and ``gate_eps``. Schedules keep the ratios (``lr_scale`` per group). With every
    scale 1 and no ``gate_eps`` there is one group, as before."""
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    split_gates = gate_lr_scale != 1.0 or gate_eps is not None
    if critic_lr_scale == 1.0 and not split_gates:
        params: Any = [p for _, p in named]
    else:
        groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
        for n, p in named:
            groups.setdefault((is_critic_parameter(n), split_gates and is_gate_parameter(n)), []).append(p)
        params = []
        for (critic, gate), ps in sorted(groups.items()):
            scale = (critic_lr_scale if critic else 1.0) * (gate_lr_scale if gate else 1.0)
            group: dict[str, Any] = {"params": ps, "lr": lr * scale, "lr_scale": scale}
            if gate and gate_eps is not None and name != "sgd":
                group["eps"] = float(gate_eps)
            params.append(group)
    if name == "rmsprop":
        return torch.optim.RMSprop(params, lr=lr, alpha=alpha, eps=eps, momentum=momentum, weight_decay=weight_decay)
    if name == "adam":
        return torch.optim.Adam(params, lr=lr, eps=eps, betas=tuple(betas[:2]), weight_decay=weight_decay)
    if name == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum, weight_decay=weight_decay)
    raise ValueError(f"optimizer.name: unknown optimiser {name!r}")
