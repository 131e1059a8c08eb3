"""Check incoming unrolls and assemble them into time-major batches of B environment columns.

An unroll from an actor stepping E environments for T steps carries (time-major)::

    obs            [T+1, E, *obs_shape]   obs[0] repeats the previous unroll's last observation
    actions        [T, E] int64           (categorical)  or [T, E, A] float32 (Gaussian)
    behaviour_logp [T, E] float32         log-probability of the action under the acting policy
    rewards        [T, E] float32         environment reward (+ weighted smoothness reward)
    terminated     [T, E] bool            the episode ended at step t (no bootstrap)
    truncated      [T, E] bool            the episode was cut at step t by a time limit (bootstrap)
    trunc_obs      [K, *obs_shape]        the last observation of each truncated episode
    trunc_index    [K, 2] int32           its (t, e) position
    mask           [A] bool               legal actions of the unroll's task (categorical only)

A batch takes B columns (single environments' trajectories) from one or more unrolls; columns from
one message stay contiguous so that a batch of whole unrolls is a plain concatenation.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import torch

from protocol.messages import Message

REQUIRED = ("obs", "actions", "behaviour_logp", "rewards", "terminated", "truncated", "trunc_obs", "trunc_index")


class UnrollError(ValueError):
    """An unroll decoded fine but does not fit this run (wrong keys, shapes, dtypes or values)."""


@dataclass(frozen=True)
class UnrollSpec:
    """What this run's unrolls must look like."""

    unroll_length: int
    obs_shape: tuple[int, ...]
    obs_dtype: np.dtype
    head: str  # "categorical" | "gaussian"
    num_actions: int


def check_unroll(msg: Message, spec: UnrollSpec) -> int:
    """Validate the arrays of a TRAJECTORY message against ``spec``; return E (its column count).

    Raises:
        UnrollError: naming the first array that does not fit.
    """
    a = msg.arrays
    missing = [k for k in REQUIRED if k not in a]
    if missing:
        raise UnrollError(f"unroll is missing arrays {missing}")
    T = spec.unroll_length
    obs = a["obs"]
    if obs.ndim < 2 or obs.shape[0] != T + 1 or tuple(obs.shape[2:]) != spec.obs_shape:
        raise UnrollError(f"obs: expected shape [{T + 1}, E, {', '.join(map(str, spec.obs_shape))}], got {list(obs.shape)}")
    if obs.dtype != spec.obs_dtype:
        raise UnrollError(f"obs: expected dtype {spec.obs_dtype}, got {obs.dtype}")
    E = obs.shape[1]
    if E == 0:
        raise UnrollError("obs: an unroll needs at least one environment column")
    want_actions = (T, E) if spec.head == "categorical" else (T, E, spec.num_actions)
    _expect(a, "actions", want_actions, (np.int64,) if spec.head == "categorical" else (np.float32,))
    for key in ("behaviour_logp", "rewards"):
        _expect(a, key, (T, E), (np.float32,))
        if not np.isfinite(a[key]).all():
            raise UnrollError(f"{key}: contains NaN or infinity")
    for key in ("terminated", "truncated"):
        _expect(a, key, (T, E), (np.bool_,))
    if np.any(a["terminated"] & a["truncated"]):
        raise UnrollError("terminated and truncated are both set at the same step")
    if spec.head == "categorical":
        acts = a["actions"]
        if acts.size and (acts.min() < 0 or acts.max() >= spec.num_actions):
            raise UnrollError(f"actions: values must be in [0, {spec.num_actions}), got [{acts.min()}, {acts.max()}]")
        if "mask" not in a:
            raise UnrollError("mask: a categorical unroll needs its task's legal-action mask")
        _expect(a, "mask", (spec.num_actions,), (np.bool_,))
        if not a["mask"].any():
            raise UnrollError("mask: no legal action")
        legal = a["mask"][acts]
        if not legal.all():
            raise UnrollError("actions: an action outside the task's legal set was taken")
    ti, to = a["trunc_index"], a["trunc_obs"]
    if ti.ndim != 2 or ti.shape[1] != 2 or ti.dtype != np.int32:
        raise UnrollError(f"trunc_index: expected int32 [K, 2], got {ti.dtype} {list(ti.shape)}")
    if tuple(to.shape) != (ti.shape[0], *spec.obs_shape) or to.dtype != spec.obs_dtype:
        raise UnrollError(f"trunc_obs: expected {spec.obs_dtype} [{ti.shape[0]}, {', '.join(map(str, spec.obs_shape))}]")
    if int(a["truncated"].sum()) != ti.shape[0]:
        raise UnrollError("trunc_index: must list exactly the truncated steps")
    if ti.shape[0]:
        t, e = ti[:, 0], ti[:, 1]
        if t.min() < 0 or t.max() >= T or e.min() < 0 or e.max() >= E:
            raise UnrollError("trunc_index: position outside the unroll")
        if not a["truncated"][t, e].all() or len({(int(x), int(y)) for x, y in ti}) != ti.shape[0]:
            raise UnrollError("trunc_index: must list exactly the truncated steps")
    return E


def _expect(a: dict, key: str, shape: tuple, dtypes: tuple) -> None:
    arr = a[key]
    if tuple(arr.shape) != tuple(shape):
        raise UnrollError(f"{key}: expected shape {list(shape)}, got {list(arr.shape)}")
    if arr.dtype.type not in dtypes:
        raise UnrollError(f"{key}: expected dtype {np.dtype(dtypes[0])}, got {arr.dtype}")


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
                     self.versions[idx])

    def to(self, device: torch.device) -> "Batch":
        """Move every tensor to ``device``."""
        mv = lambda x: None if x is None else x.to(device, non_blocking=True)  # noqa: E731
        return Batch(mv(self.obs), mv(self.actions), mv(self.behaviour_logp), mv(self.rewards), mv(self.terminated),
                     mv(self.truncated), mv(self.trunc_obs), mv(self.trunc_index), mv(self.mask), self.tasks,
                     mv(self.versions))


@dataclass
class _Segment:
    msg: Message
    e0: int
    e1: int


@dataclass
class ColumnQueue:
    """Accumulates accepted unrolls and cuts batches of exactly ``batch_size`` columns."""

    batch_size: int
    segments: list[_Segment] = field(default_factory=list)
    columns: int = 0

    def add(self, msg: Message, num_columns: int) -> None:
        """Queue all columns of an accepted unroll."""
        self.segments.append(_Segment(msg, 0, num_columns))
        self.columns += num_columns

    def ready(self) -> bool:
        """Whether a full batch can be cut."""
        return self.columns >= self.batch_size

    def pop_batch(self) -> tuple[Batch, list[Message]]:
        """Cut one batch of ``batch_size`` columns (call only when :meth:`ready`).

        Returns the batch and the messages whose last columns went into it (now fully used).
        """
        need, taken, done = self.batch_size, [], []
        while need:
            seg = self.segments[0]
            n = min(need, seg.e1 - seg.e0)
            taken.append(_Segment(seg.msg, seg.e0, seg.e0 + n))
            seg.e0 += n
            need -= n
            if seg.e0 == seg.e1:
                done.append(self.segments.pop(0).msg)
        self.columns -= self.batch_size
        return assemble(taken), done

    def drain_messages(self) -> list[Message]:
        """Remove and return the messages still queued (for accounting at shutdown)."""
        msgs = [s.msg for s in self.segments]
        self.segments, self.columns = [], 0
        return msgs


def assemble(segments: Sequence[_Segment]) -> Batch:
    """Concatenate column ranges of several unrolls along the batch axis."""
    def cat(key: str, axis: int = 1) -> np.ndarray:
        parts = [s.msg.arrays[key][:, s.e0:s.e1] for s in segments]
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=axis)

    trunc_obs, trunc_idx, tasks, versions, masks = [], [], [], [], []
    offset = 0
    for s in segments:
        a = s.msg.arrays
        ti = a["trunc_index"]
        if ti.shape[0]:
            sel = (ti[:, 1] >= s.e0) & (ti[:, 1] < s.e1)
            if sel.any():
                idx = ti[sel].astype(np.int64)
                idx[:, 1] += offset - s.e0
                trunc_idx.append(idx)
                trunc_obs.append(a["trunc_obs"][sel])
        n = s.e1 - s.e0
        tasks += [str(s.msg.meta.get("task", ""))] * n
        versions += [s.msg.policy_version] * n
        if "mask" in a:
            masks.append(np.broadcast_to(a["mask"], (n, a["mask"].shape[0])))
        offset += n
    obs_shape = segments[0].msg.arrays["obs"].shape[2:]
    obs_dtype = segments[0].msg.arrays["obs"].dtype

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
    )
