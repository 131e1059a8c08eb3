"""Elastic weight consolidation for the learner (Kirkpatrick et al. 2017; online: Schwarz et al. 2018).

- :func:`diagonal_fisher` (in :mod:`learner.algo.fisher`, re-exported here) estimates the true diagonal
  Fisher of the policy from per-state gradients.
- :class:`EWCState` holds consolidated snapshots (Fisher, theta*, task, steps) and a running online one.
- :func:`ewc_penalty` is lam / 2 * sum_tasks sum_i F_i (theta_i - theta*_i)^2.

Parameters absent from a snapshot (for example DPNet branches added by growth after it was taken)
contribute zero to the penalty: no Fisher was estimated for them, so they are free to move. A parameter
present in both with a different shape is an error.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from learner.algo.fisher import (
    ESTIMATORS,
    NORMALISATIONS,
    POLICIES,
    ModelFn,
    Params,
    diagonal_fisher,
)

__all__ = ["ESTIMATORS", "NORMALISATIONS", "POLICIES", "STATE_FORMAT_VERSION", "EWCSnapshot", "EWCState",
           "ModelFn", "Params", "diagonal_fisher", "ewc_penalty"]

STATE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class EWCSnapshot:
    """One consolidation point: Fisher and parameters theta* after ``steps`` steps on ``task``."""

    fisher: dict[str, Tensor]
    theta_star: dict[str, Tensor]
    task: str
    steps: int


def _detached(d: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Return a detached copy of a tensor dict (snapshots must not alias live parameters)."""
    return {k: v.detach().clone() for k, v in d.items()}


class EWCState:
    """Consolidated EWC snapshots, one per finished task, plus the running online-EWC snapshot.

    :meth:`add` appends a snapshot (multi-task EWC, penalty summed over tasks) and folds it into the
    online snapshot (Schwarz et al. 2018): F_online = gamma * F_online + F_new, theta*_online = the newest
    theta* (parameters only in the older snapshot keep their decayed Fisher and their old theta*).
    Schwarz et al. also scale the stored Fisher by gamma inside the penalty; we do not, which is the same
    as using lambda * gamma. With ``keep_snapshots=False`` only the online snapshot is kept (memory of
    one Fisher and one theta* instead of one per task).
    """

    def __init__(self, gamma: float = 1.0, keep_snapshots: bool = True) -> None:
        """Create an empty state; ``gamma`` in [0, 1] is online EWC's decay of the old Fisher."""
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.keep_snapshots = keep_snapshots
        self.snapshots: list[EWCSnapshot] = []
        self.online: EWCSnapshot | None = None

    def add(self, fisher: Mapping[str, Tensor], theta_star: Mapping[str, Tensor], task: str, steps: int) -> None:
        """Consolidate a finished task: store its Fisher and theta* and update the online snapshot."""
        missing = sorted(set(fisher) - set(theta_star))
        if missing:
            raise ValueError(f"theta_star lacks parameters that have a Fisher: {missing}")
        snap = EWCSnapshot(_detached(fisher), _detached({k: theta_star[k] for k in fisher}), task, int(steps))
        if self.keep_snapshots:
            self.snapshots.append(snap)
        if self.online is None:
            self.online = EWCSnapshot(_detached(snap.fisher), _detached(snap.theta_star), task, snap.steps)
            return
        old = self.online
        new_f = {k: self.gamma * v for k, v in old.fisher.items()}
        new_t = dict(old.theta_star)
        for k, v in snap.fisher.items():
            if k in new_f and new_f[k].shape != v.shape:
                raise ValueError(f"parameter {k!r} changed shape from {tuple(new_f[k].shape)} to {tuple(v.shape)}")
            new_f[k] = new_f[k] + v if k in new_f else v.clone()
            new_t[k] = snap.theta_star[k].clone()
        self.online = EWCSnapshot(new_f, new_t, task, old.steps + snap.steps)

    def state_dict(self) -> dict[str, Any]:
        """Return a checkpointable dict of tensors, strings and numbers (loads with weights_only=True)."""

        def snap(s: EWCSnapshot) -> dict[str, Any]:
            return {"fisher": dict(s.fisher), "theta_star": dict(s.theta_star), "task": s.task, "steps": s.steps}

        return {
            "format_version": STATE_FORMAT_VERSION,
            "gamma": self.gamma,
            "keep_snapshots": self.keep_snapshots,
            "snapshots": [snap(s) for s in self.snapshots],
            "online": None if self.online is None else snap(self.online),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict` output, replacing the current contents."""
        if state.get("format_version") != STATE_FORMAT_VERSION:
            raise ValueError(
                f"EWC state format_version {state.get('format_version')!r} is not {STATE_FORMAT_VERSION}"
            )

        def snap(d: Mapping[str, Any]) -> EWCSnapshot:
            return EWCSnapshot(_detached(d["fisher"]), _detached(d["theta_star"]), str(d["task"]), int(d["steps"]))

        self.gamma = float(state["gamma"])
        self.keep_snapshots = bool(state["keep_snapshots"])
        self.snapshots = [snap(s) for s in state["snapshots"]]
        self.online = None if state["online"] is None else snap(state["online"])


def _snapshot_penalty(params: Mapping[str, Tensor], snap: EWCSnapshot) -> Tensor | None:
    """Return sum_i F_i (theta_i - theta*_i)^2 over the parameters present in both, or None if none."""
    total: Tensor | None = None
    for k, f in snap.fisher.items():
        if k not in params:
            continue
        p = params[k]
        if p.shape != f.shape:
            raise ValueError(f"parameter {k!r} has shape {tuple(p.shape)} but its snapshot has {tuple(f.shape)}")
        f = f.to(device=p.device, dtype=p.dtype)
        t = snap.theta_star[k].to(device=p.device, dtype=p.dtype)
        term = (f * (p - t) ** 2).sum()
        total = term if total is None else total + term
    return total


def ewc_penalty(params: Mapping[str, Tensor], state: EWCState, lam: float, online: bool = False) -> Tensor:
    """Return lam / 2 * sum_snapshots sum_i F_i (theta_i - theta*_i)^2, differentiable in ``params``.

    ``online=False`` sums over all stored task snapshots (Kirkpatrick et al.); ``online=True`` uses the
    single running snapshot (Schwarz et al.). Parameters missing from a snapshot, and snapshot entries
    missing from ``params``, contribute zero. With nothing consolidated yet the penalty is a zero scalar.
    Whether the penalty is active yet (e.g. a minimum number of steps on the current task) is the
    caller's decision.
    """
    if online:
        snaps = [] if state.online is None else [state.online]
    else:
        if not state.keep_snapshots and state.online is not None:
            raise ValueError("this EWCState keeps only the online snapshot; call ewc_penalty with online=True")
        snaps = state.snapshots
    ref = next(iter(params.values()), None)
    zero = torch.zeros((), dtype=ref.dtype if ref is not None else torch.float32,
                       device=ref.device if ref is not None else None)
    total = zero
    for s in snaps:
        term = _snapshot_penalty(params, s)
        if term is not None:
            total = total + term
    return 0.5 * lam * total
