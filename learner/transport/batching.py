"""Assemble accepted unrolls (:class:`~protocol.trajectory.Trajectory`) into time-major batches of B columns.

A batch takes B columns (single environments' trajectories) from one or more unrolls; columns from
one unroll stay contiguous so that a batch of whole unrolls is a plain concatenation. An unroll whose
columns span two batches belongs to the batch that took its *last* columns: that batch lists it in
:attr:`Batch.sources`, and its fate (trained, discarded, left over) is that batch's. A recurrent
model's unrolls carry their initial core state (``Trajectory.core_state``); a batch keeps it per column
(:attr:`Batch.core_state`), and a column minibatch (:meth:`Batch.columns`) keeps whole columns with it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import torch

from protocol.trajectory import Trajectory


@dataclass
class Batch:
    """B columns, time-major, as torch tensors (on CPU until :meth:`to`)."""

    obs: torch.Tensor
    actions: torch.Tensor
    behaviour_logp: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    trunc_obs: torch.Tensor
    trunc_index: torch.Tensor  # [K, 2] (t, b)
    mask: Optional[torch.Tensor]  # [B, A] or None
    tasks: list[str]  # task label per column
    versions: torch.Tensor  # [B] policy version that produced each column
    run_id: str = ""  # the run whose unrolls these are
    sources: tuple[tuple[str, int], ...] = ()  # (sender, incarnation) of each unroll whose last columns are here
    core_state: dict[str, torch.Tensor] = field(default_factory=dict)  # {name: [B, ...]} state before obs[0]

    @property
    def steps(self) -> int:
        """Environment steps in the batch (T * B)."""
        return int(self.rewards.numel())

    def columns(self, idx: torch.Tensor) -> "Batch":
        """The sub-batch of columns ``idx`` (a 1-d index tensor, in that order): a PPO minibatch.

        Truncation bootstraps follow their columns, re-indexed to the new column positions.
        """
        idx = idx.to(self.obs.device, torch.int64)
        where = torch.full((self.obs.shape[1],), -1, dtype=torch.int64, device=idx.device)
        where[idx] = torch.arange(idx.numel(), device=idx.device)
        if self.trunc_index.shape[0]:
            new_b = where[self.trunc_index[:, 1].long()]
            keep = new_b >= 0
            trunc_obs = self.trunc_obs[keep]
            trunc_index = torch.stack([self.trunc_index[keep, 0], new_b[keep].to(self.trunc_index.dtype)], dim=1)
        else:
            trunc_obs, trunc_index = self.trunc_obs, self.trunc_index
        return Batch(self.obs[:, idx], self.actions[:, idx], self.behaviour_logp[:, idx], self.rewards[:, idx],
                     self.terminated[:, idx], self.truncated[:, idx], trunc_obs, trunc_index,
                     None if self.mask is None else self.mask[idx], [self.tasks[i] for i in idx.tolist()],
                     self.versions[idx], self.run_id, self.sources,
                     {k: v[idx] for k, v in self.core_state.items()})

    def to(self, device: torch.device) -> "Batch":
        """Move every tensor to ``device``."""
        mv = lambda x: None if x is None else x.to(device, non_blocking=True)  # noqa: E731
        return Batch(mv(self.obs), mv(self.actions), mv(self.behaviour_logp), mv(self.rewards), mv(self.terminated),
                     mv(self.truncated), mv(self.trunc_obs), mv(self.trunc_index), mv(self.mask), self.tasks,
                     mv(self.versions), self.run_id, self.sources, {k: mv(v) for k, v in self.core_state.items()})


@dataclass
class _Segment:
    traj: Trajectory
    e0: int
    e1: int


@dataclass
class ColumnQueue:
    """Accumulates accepted unrolls and cuts batches of exactly ``batch_size`` columns."""

    batch_size: int
    segments: list[_Segment] = field(default_factory=list)
    columns: int = 0

    def add(self, traj: Trajectory) -> None:
        """Queue all columns of an accepted unroll."""
        self.segments.append(_Segment(traj, 0, traj.num_columns))
        self.columns += traj.num_columns

    def ready(self) -> bool:
        """Whether a full batch can be cut."""
        return self.columns >= self.batch_size

    def pop_batch(self) -> Batch:
        """Cut one batch of ``batch_size`` columns (call only when :meth:`ready`).

        The batch's ``sources`` are the unrolls whose last columns went into it (now fully used).
        """
        need, taken, done = self.batch_size, [], []
        while need:
            seg = self.segments[0]
            n = min(need, seg.e1 - seg.e0)
            taken.append(_Segment(seg.traj, seg.e0, seg.e0 + n))
            seg.e0 += n
            need -= n
            if seg.e0 == seg.e1:
                done.append(self.segments.pop(0).traj)
        self.columns -= self.batch_size
        return assemble(taken, tuple(t.source for t in done))

    def drain(self) -> list[Trajectory]:
        """Remove and return the unrolls still queued (their fate: left over)."""
        trajs = [s.traj for s in self.segments]
        self.segments, self.columns = [], 0
        return trajs


def assemble(segments: Sequence[_Segment], sources: tuple[tuple[str, int], ...] = ()) -> Batch:
    """Concatenate column ranges of several unrolls along the batch axis (``sources``: see :class:`Batch`)."""
    def cat(key: str) -> np.ndarray:
        parts = [getattr(s.traj, key)[:, s.e0:s.e1] for s in segments]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)

    trunc_obs, trunc_idx, tasks, versions, masks = [], [], [], [], []
    offset = 0
    for s in segments:
        ti = s.traj.trunc_index
        if ti.shape[0]:
            sel = (ti[:, 1] >= s.e0) & (ti[:, 1] < s.e1)
            if sel.any():
                idx = ti[sel].astype(np.int64)
                idx[:, 1] += offset - s.e0
                trunc_idx.append(idx)
                trunc_obs.append(s.traj.trunc_obs[sel])
        n = s.e1 - s.e0
        tasks += [s.traj.task] * n
        versions += [s.traj.policy_version] * n
        if s.traj.mask is not None:
            masks.append(np.broadcast_to(s.traj.mask, (n, s.traj.mask.shape[0])))
        offset += n
    obs_shape = segments[0].traj.obs.shape[2:]
    obs_dtype = segments[0].traj.obs.dtype
    core_names = sorted(segments[0].traj.core_state or {})
    if any(sorted(s.traj.core_state or {}) != core_names for s in segments):
        raise ValueError("assemble: the unrolls of one batch carry different core states")

    def core(name: str) -> np.ndarray:
        parts = [s.traj.core_state[name][s.e0:s.e1] for s in segments]  # type: ignore[index]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)

    def t(x: np.ndarray) -> torch.Tensor:
        # decoded frames are read-only views: copy those once, take freshly concatenated arrays as they are
        return torch.from_numpy(x if x.flags.writeable and x.flags.c_contiguous else np.array(x, order="C"))

    return Batch(
        obs=t(cat("obs")),
        actions=t(cat("actions")),
        behaviour_logp=t(cat("behaviour_logp")),
        rewards=t(cat("rewards")),
        terminated=t(cat("terminated")),
        truncated=t(cat("truncated")),
        trunc_obs=t(np.concatenate(trunc_obs) if trunc_obs else np.zeros((0, *obs_shape), obs_dtype)),
        trunc_index=t(np.concatenate(trunc_idx) if trunc_idx else np.zeros((0, 2), np.int64)),
        mask=t(np.concatenate(masks)) if masks else None,
        tasks=tasks,
        versions=torch.tensor(versions, dtype=torch.int64),
        run_id=segments[0].traj.run_id,
        sources=sources,
        core_state={name: t(core(name)) for name in core_names},
    )
