"""A paper run's learner as it stands at a step of its curriculum, and synthetic batches shaped for it.

Used by ``benchmarks/gpu_learner.py``. :func:`phases` cuts a run config into stretches of one network (a
sequential curriculum is one; a staged one is cut where a stage grows the network), :func:`learner_at`
builds the learner's :class:`~learner.run.state.Run` from the YAML and moves it to a step of such a
stretch as the learner would have it there (the stage settings and growth of every stage started by then,
one EWC snapshot per task boundary crossed), and :func:`synthetic_batch` makes a :class:`Batch` of the
shape the learner's :class:`~learner.transport.batching.ColumnQueue` cuts: ``[T+1, B]`` observations from
the task set's real observation space, behaviour actions sampled from the network itself (with a little
noise on their log-probabilities, as from a policy one version old), episode ends and time-limit
truncations with their bootstrap observations, and the tasks' legal-action masks.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import gymnasium as gym
import numpy as np
import torch

from curricula.schedule import StageStart, TaskBoundary
from curricula.schema import RunConfig
from learner.models.distributions import categorical_log_prob, categorical_sample, gaussian_log_prob, gaussian_sample
from learner.run.state import Run
from learner.transport.batching import Batch

P_TERMINATED = 1 / 50  # per step: an episode ends (terminated) ...
P_TRUNCATED = 1 / 200  # ... or is cut by its time limit (bootstrapped from trunc_obs)
LAG_NOISE = 0.1  # std of the behaviour log-probability's offset from the learner's (policy lag)
FORWARD_CHUNK = 4096  # observations per no-grad forward when sampling the behaviour actions


@dataclass(frozen=True)
class Phase:
    """A stretch ``[start, end)`` of a run's schedule trained with one network (grown at ``start``)."""

    label: str
    start: int
    end: int

    @property
    def steps(self) -> int:
        """Environment steps of the stretch."""
        return self.end - self.start

    @property
    def midpoint(self) -> int:
        """The step at which the stretch is measured."""
        return self.start + self.steps // 2


def paper_steps(cfg: RunConfig) -> int:
    """The run's total environment steps as the YAML states them: the stage steps summed, or
    ``steps_per_task x tasks x cycles`` for a sequential curriculum."""
    cur = cfg.curriculum
    if cur.stages:
        return int(sum(int(s.steps) for s in cur.stages))
    return int(cur.steps_per_task) * len(cfg.tasks) * int(cur.cycles)


def phases(cfg: RunConfig) -> list[Phase]:
    """The run's stretches of one network: split at every stage that grows it (one for a sequential run)."""
    total = paper_steps(cfg)
    cur = cfg.curriculum
    if not cur.stages:
        return [Phase(f"{cfg.model.arch} ({len(cfg.tasks)} tasks x {cur.cycles} cycles)", 0, total)]
    cuts, at = [], 0
    for i, stage in enumerate(cur.stages):
        if i == 0 or stage.grow:
            cuts.append((at, []))
        cuts[-1][1].append(stage.name)
        at += int(stage.steps)
    out = []
    for k, (start, names) in enumerate(cuts):
        end = cuts[k + 1][0] if k + 1 < len(cuts) else total
        grown = "grown" if k else "initial"
        out.append(Phase(f"{grown} network, stages {'+'.join(names)}", start, end))
    return out


def learner_at(cfg: RunConfig, step: int, device: torch.device, max_snapshots: Optional[int] = None,
               seed: int = 0) -> Run:
    """The learner's run of ``cfg`` on ``device`` moved to ``step``, as the learner would hold it there.

    Every stage started by ``step`` is applied through :meth:`Run.handle_events` (its weight decay and lr,
    its growth into a DPNet), and every task boundary crossed that takes an EWC snapshot adds one
    (synthetic Fisher and theta*: the penalty's cost does not depend on their values; at most
    ``max_snapshots`` of them). The Fisher estimation itself, done once per boundary, is not part of the
    per-update cost and is skipped.
    """
    torch.manual_seed(seed)
    run = Run("gpu-learner-bench", cfg, None, device)
    events = run.controller.events(-1, step)
    run.handle_events([e for e in events if isinstance(e, StageStart)])
    boundaries = [e for e in events if isinstance(e, TaskBoundary) and e.snapshot]
    if run.continual is not None:
        for e in boundaries[:max_snapshots] if max_snapshots is not None else boundaries:
            params = {n: p.detach() for n, p in run.model.named_parameters()}
            fisher = {n: torch.rand_like(p) * 1e-3 for n, p in params.items()}
            theta = {n: p + 1e-3 * torch.randn_like(p) for n, p in params.items()}
            run.continual.ewc.add(fisher, theta, "+".join(e.finished), e.at_step)
    run.env_steps = step
    return run


def ewc_terms(run: Run) -> int:
    """How many EWC penalty terms the run's learner computes per update: one per snapshot, or with online
    EWC (``regularizer.online``) the one running snapshot once any boundary has folded into it."""
    if run.continual is None:
        return 0
    ewc = run.continual.ewc
    return int(ewc.online is not None) if run.continual.online else len(ewc.snapshots)


def _observations(space: gym.spaces.Box, shape: tuple[int, ...], g: torch.Generator) -> torch.Tensor:
    """Random observations of ``space``'s dtype and bounds (normal where a bound is infinite)."""
    low, high = float(np.min(space.low)), float(np.max(space.high))
    if np.issubdtype(space.dtype, np.integer):
        dtype = getattr(torch, np.dtype(space.dtype).name)
        return torch.randint(int(low), int(high) + 1, shape, generator=g, dtype=dtype)
    if np.isfinite(low) and np.isfinite(high):
        return low + (high - low) * torch.rand(shape, generator=g)
    return torch.randn(shape, generator=g)


@torch.no_grad()
def _behaviour(run: Run, obs: torch.Tensor, mask: Optional[torch.Tensor],
               g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Actions ``[T, B]`` (or ``[T, B, A]``) sampled from the run's network and their log-probabilities."""
    model, device = run.model, run.device
    T, B = obs.shape[:2]
    flat = obs.reshape(T * B, *obs.shape[2:])
    policies, log_stds = [], []
    for part in flat.split(FORWARD_CHUNK):
        out = model(part.to(device))
        policies.append(out.policy.float().cpu())
        if out.log_std is not None:
            log_stds.append(out.log_std.float().cpu().expand_as(out.policy))
    policy = torch.cat(policies).reshape(T, B, -1)
    if model.head == "categorical":
        m = mask.unsqueeze(0) if mask is not None else None
        actions = categorical_sample(policy, m, generator=g)
        return actions, categorical_log_prob(policy, m, actions)
    log_std = torch.cat(log_stds).reshape(T, B, -1)
    actions = gaussian_sample(policy, log_std, generator=g).float()
    return actions, gaussian_log_prob(policy, log_std, actions)


def synthetic_batch(run: Run, columns: int, unroll: int, seed: int = 0) -> Batch:
    """A batch of ``columns`` trajectories of ``unroll`` steps for ``run``, on the CPU as the learner's
    queue hands it over (:meth:`Run.train` moves it to the device, so the copy is timed too).

    Columns are spread round-robin over the tasks trained at the run's step; a feed-forward network only.
    """
    if run.model.recurrent:
        raise ValueError("synthetic_batch: recurrent networks are not supported (no paper model is one)")
    g = torch.Generator().manual_seed(seed)
    space = run.info.obs_space
    T, B = int(unroll), int(columns)
    obs = _observations(space, (T + 1, B, *space.shape), g)
    u = torch.rand(T, B, generator=g)
    terminated = u < P_TERMINATED
    truncated = (u >= P_TERMINATED) & (u < P_TERMINATED + P_TRUNCATED)
    trunc_index = truncated.nonzero().to(torch.int64)
    trunc_obs = _observations(space, (trunc_index.shape[0], *space.shape), g)
    labels = sorted(run.active_tasks()) or [run.tasks[0].label]
    tasks = [labels[b % len(labels)] for b in range(B)]
    mask = None
    if run.model.head == "categorical":
        mask = torch.stack([torch.as_tensor(np.asarray(run.info.masks[t], dtype=bool)) for t in tasks])
    actions, logp = _behaviour(run, obs[:-1], mask, g)
    behaviour_logp = (logp + LAG_NOISE * torch.randn(T, B, generator=g)).float()
    rewards = 0.1 * torch.randn(T, B, generator=g)
    rewards[terminated] = torch.randint(0, 2, (int(terminated.sum()),), generator=g).float()
    versions = torch.full((B,), max(0, run.version - 1), dtype=torch.int64)
    return Batch(obs, actions, behaviour_logp, rewards.float(), terminated, truncated, trunc_obs, trunc_index, mask,
                 tasks, versions, run_id=run.run_id)
