"""EWC in the learner: recent states per task, Fisher snapshots at task boundaries, the penalty term.

The learner keeps, per task, the most recent ``capacity`` observations it trained on (with their
legal-action masks). At a task boundary the controller asks for a snapshot of the finished task:
the true diagonal Fisher of the policy over ``fisher_samples`` of those states
(:func:`learner.algo.ewc.diagonal_fisher`, exact expectation over actions for a categorical head,
sampled for a Gaussian one) and theta* = the current parameters. While the regulariser is active
the loss gets ``lambda/2 * sum_tasks sum_i F_i (theta_i - theta*_i)^2`` (:func:`learner.algo.ewc.ewc_penalty`),
logged as ``loss/ewc``. With the default ``reduction: sum`` the other loss terms are sums over the
T x B samples of a batch, which sets the scale lambda acts against.

A recurrent policy (``model.core``) keeps windows instead of single observations: whole unroll columns
with their initial core state, and its Fisher is taken over every step of those windows, re-run from
the stored state (:mod:`learner.algo.fisher_seq`); ``fisher_samples`` then counts window steps.
"""
from __future__ import annotations

import logging
import time
from collections import deque
from typing import Any, Callable, Mapping, Optional

import torch
from torch import nn

from learner.transport.batching import Batch
from learner.algo.ewc import EWCState, diagonal_fisher, ewc_penalty

log = logging.getLogger(__name__)


class StateBuffer:
    """The most recent observations (and masks) per task, filled from training batches.

    A batch of a recurrent model (one with ``core_state``) is kept as windows instead: whole columns
    (their T observations, episode starts and initial core state), about ``per_batch`` states' worth per
    task and batch, at most ``capacity`` states' worth per task (:mod:`learner.algo.fisher_seq`).
    """

    def __init__(self, capacity: int, per_batch: int = 64, seed: int = 0) -> None:
        self.capacity, self.per_batch = capacity, per_batch
        self.obs: dict[str, deque] = {}
        self.masks: dict[str, deque] = {}
        self.windows: dict[str, deque] = {}
        self._g = torch.Generator().manual_seed(seed)

    def observe(self, batch: Batch) -> None:
        """Keep a random subset of the batch's states (obs[:-1]) per task (windows: recurrent models)."""
        if batch.core_state:
            self._observe_windows(batch)
            return
        T = batch.obs.shape[0] - 1
        by_task: dict[str, list[int]] = {}
        for b, task in enumerate(batch.tasks):
            by_task.setdefault(task, []).append(b)
        for task, cols in by_task.items():
            n = min(self.per_batch, T * len(cols))
            flat = torch.randint(0, T * len(cols), (n,), generator=self._g)
            t, c = flat // len(cols), torch.tensor(cols)[flat % len(cols)]
            obs = batch.obs[t, c].cpu()
            q = self.obs.setdefault(task, deque(maxlen=self.capacity))
            mq = self.masks.setdefault(task, deque(maxlen=self.capacity))
            for i in range(n):
                q.append(obs[i])
                mq.append(None if batch.mask is None else batch.mask[c[i]].cpu())

    def _observe_windows(self, batch: Batch) -> None:
        from learner.algo.update import episode_starts

        T = batch.obs.shape[0] - 1
        starts = episode_starts(batch)
        by_task: dict[str, list[int]] = {}
        for b, task in enumerate(batch.tasks):
            by_task.setdefault(task, []).append(b)
        for task, cols in by_task.items():
            k = min(len(cols), max(1, -(-self.per_batch // T)))
            q = self.windows.setdefault(task, deque(maxlen=max(1, self.capacity // T)))
            for i in torch.randperm(len(cols), generator=self._g)[:k].tolist():
                c = cols[i]
                q.append({"obs": batch.obs[:T, c].cpu(), "starts": starts[:T, c].cpu(),
                          "state": {n: v[c].cpu() for n, v in batch.core_state.items()},
                          "mask": None if batch.mask is None else batch.mask[c].cpu()})

    def recent_windows(self, task: str, n: int) -> Optional[dict[str, Any]]:
        """The most recent windows of ``task`` worth about ``n`` states (at least one window; each of T
        steps counts as T states), stacked for :func:`learner.algo.fisher_seq.sequence_fisher`."""
        q = self.windows.get(task)
        if not q:
            return None
        T = int(q[-1]["obs"].shape[0])
        wins = list(q)[-max(1, n // T):]
        out: dict[str, Any] = {"obs": torch.stack([w["obs"] for w in wins]),
                               "starts": torch.stack([w["starts"] for w in wins]),
                               "state": {k: torch.stack([w["state"][k] for w in wins]) for k in wins[0]["state"]}}
        if wins[0]["mask"] is not None:
            out["action_mask"] = torch.stack([w["mask"] for w in wins])
        return out

    def states(self, task: str, n: int) -> tuple[Optional[torch.Tensor], Optional[torch.Tensor]]:
        """Up to ``n`` most recent states of ``task`` and their masks (None if there are none)."""
        q = self.obs.get(task)
        if not q:
            return None, None
        obs = torch.stack(list(q)[-n:])
        masks = list(self.masks[task])[-n:]
        return obs, (None if masks[0] is None else torch.stack(masks))


class ContinualLearning:
    """EWC snapshots and penalty for one run (see the module docstring)."""

    def __init__(self, lam: float, fisher_samples: int, normalize: Optional[str] = None, online: bool = False,
                 online_decay: float = 1.0, estimator: str = "expected", capacity: Optional[int] = None,
                 seed: int = 0) -> None:
        self.lam, self.fisher_samples, self.normalize, self.online = lam, fisher_samples, normalize, online
        self.estimator = estimator
        self.ewc = EWCState(gamma=online_decay if online else 1.0, keep_snapshots=not online)
        self.buffer = StateBuffer(capacity or max(fisher_samples, 256), seed=seed)
        self.snapshots_taken: list[dict[str, Any]] = []

    @classmethod
    def from_config(cls, reg: Any, seed: int = 0) -> "ContinualLearning":
        """From a :class:`curricula.schema.RegularizerConfig`."""
        return cls(reg.lambda_, reg.fisher_samples, reg.normalize_method if reg.normalize_fisher else None,
                   reg.online, reg.online_decay, reg.fisher_estimator, seed=seed)

    def observe(self, batch: Batch) -> None:
        """Remember recent states of the batch's tasks."""
        self.buffer.observe(batch)

    def snapshot(self, model: nn.Module, tasks: tuple[str, ...], name: str, steps: int,
                 device: torch.device) -> bool:
        """Consolidate ``tasks`` (one, or a stage's) under ``name``: Fisher over their recent states, theta*.

        The ``fisher_samples`` states are split evenly over the tasks. False if none has data yet.
        """
        per = max(1, self.fisher_samples // max(1, len(tasks)))
        t0 = time.perf_counter()  # the snapshot's cost goes into its log line
        if getattr(model, "recurrent", False):
            return self._snapshot_recurrent(model, tasks, name, steps, device, per, t0)
        parts = [self.buffer.states(t, per) for t in tasks]
        parts = [p for p in parts if p[0] is not None]
        if not parts:
            log.warning("EWC: no states of %s were kept; no snapshot taken", ", ".join(tasks))
            return False
        obs = torch.cat([p[0] for p in parts])
        masks = None if any(p[1] is None for p in parts) else torch.cat([p[1] for p in parts])
        task = name
        params = {k: v.detach() for k, v in model.named_parameters()}
        head = getattr(model, "head", "categorical")

        def model_fn(p: Mapping[str, torch.Tensor], x: torch.Tensor) -> Any:
            out = torch.func.functional_call(model, p, (x,))
            return out.policy if head == "categorical" else (out.policy, out.log_std)

        batch: dict[str, Any] = {"obs": obs.to(device)}
        if masks is not None and head == "categorical":
            batch["action_mask"] = masks.to(device)
        estimator = self.estimator if head == "categorical" else "sampled"
        fisher = diagonal_fisher(model_fn, params, [batch], policy=head, estimator=estimator,
                                 num_states=obs.shape[0], normalise=self.normalize, chunk_size=16)
        self.ewc.add(fisher, params, task, steps)
        total = float(sum(f.sum() for f in fisher.values()))
        self.snapshots_taken.append({"task": task, "step": int(steps), "states": int(obs.shape[0]),
                                     "fisher_sum": total})
        log.info("EWC snapshot of %s at step %s: %d states, Fisher sum %.3g (%s, %.1f s)", task, f"{steps:,}",
                 obs.shape[0], total, estimator, time.perf_counter() - t0)
        return True

    def _snapshot_recurrent(self, model: nn.Module, tasks: tuple[str, ...], name: str, steps: int,
                            device: torch.device, per: int, t0: float) -> bool:
        """:meth:`snapshot` of a recurrent policy: the Fisher over stored windows, re-run from their
        initial core states (:mod:`learner.algo.fisher_seq`); every window step counts as one state."""
        from learner.algo.fisher_seq import sequence_fisher

        parts = [w for w in (self.buffer.recent_windows(t, per) for t in tasks) if w is not None]
        if not parts:
            log.warning("EWC: no windows of %s were kept; no snapshot taken", ", ".join(tasks))
            return False
        wins: dict[str, Any] = {"obs": torch.cat([p["obs"] for p in parts]).to(device),
                                "starts": torch.cat([p["starts"] for p in parts]).to(device),
                                "state": {k: torch.cat([p["state"][k] for p in parts]).to(device)
                                          for k in parts[0]["state"]}}
        head = getattr(model, "head", "categorical")
        if head == "categorical" and all("action_mask" in p for p in parts):
            wins["action_mask"] = torch.cat([p["action_mask"] for p in parts]).to(device)
        params = {k: v.detach() for k, v in model.named_parameters()}
        estimator = self.estimator if head == "categorical" else "sampled"
        fisher, count = sequence_fisher(model, params, wins, policy=head, estimator=estimator,
                                        normalise=self.normalize)
        self.ewc.add(fisher, params, name, steps)
        total = float(sum(f.sum() for f in fisher.values()))
        self.snapshots_taken.append({"task": name, "step": int(steps), "states": int(count),
                                     "windows": int(wins["obs"].shape[0]), "fisher_sum": total})
        log.info("EWC snapshot of %s at step %s: %d states in %d windows, Fisher sum %.3g (%s, %.1f s)", name,
                 f"{steps:,}", count, wins["obs"].shape[0], total, estimator, time.perf_counter() - t0)
        return True

    def penalty(self, model: nn.Module) -> torch.Tensor:
        """The EWC term for the current parameters."""
        return ewc_penalty(dict(model.named_parameters()), self.ewc, self.lam, online=self.online)

    def extra_loss(self) -> Callable[[nn.Module], tuple[str, torch.Tensor]]:
        """The penalty as an extra loss term for :func:`learner.algo.update.apply_update`."""
        return lambda model: ("ewc", self.penalty(model))

    def state_dict(self) -> dict[str, Any]:
        """Snapshots for checkpoints (the state buffer is not saved: it refills within a few batches)."""
        return {"ewc": self.ewc.state_dict(), "snapshots_taken": list(self.snapshots_taken)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.ewc.load_state_dict(state["ewc"])
        self.snapshots_taken = list(state.get("snapshots_taken", []))
