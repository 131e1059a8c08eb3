"""Episode bookkeeping shared by the vector envs (``LockstepEnvs``, ``BatchedQuadrupedEnvs``).

:class:`EpisodeTracker` keeps the running return, length and per-term reward sums of E concurrent
episodes with batched numpy updates, and turns the episodes that end at a step into
:class:`EpisodeRecord` rows (then restarts their counters, as the envs auto-reset).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = ["EpisodeRecord", "EpisodeTracker"]


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode: which env, its undiscounted return, its length, and its outcome."""

    env_index: int
    episode_return: float
    length: int
    success: bool
    truncated: bool
    extras: Mapping[str, float] = field(default_factory=dict)
    """Per-step means of reward components over the episode, e.g. ``{"reward/tracking_lin_vel": 0.4}``
    (environments that report reward terms: the quadruped)."""


class EpisodeTracker:
    """Running returns (float64), lengths and reward-term sums of E episodes."""

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self.returns = np.zeros(num_envs, dtype=np.float64)
        self.lengths = np.zeros(num_envs, dtype=np.int64)
        self.terms: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        """Start every episode afresh (all envs were reset)."""
        self.returns[:] = 0.0
        self.lengths[:] = 0
        for v in self.terms.values():
            v[:] = 0.0

    def add(self, reward: np.ndarray, terms: Mapping[str, np.ndarray] | None = None) -> None:
        """Count one step of every env: ``reward [E]`` and optional weighted reward terms ``name -> [E]``
        (summed per episode; a term first seen mid-episode starts from zero)."""
        self.returns += reward
        self.lengths += 1
        for name, value in (terms or {}).items():
            acc = self.terms.setdefault(name, np.zeros(self.num_envs))
            acc += np.asarray(value, dtype=np.float64)

    def finish(self, done: np.ndarray, truncated: np.ndarray, success: np.ndarray,
               progress: np.ndarray | None = None) -> list[EpisodeRecord]:
        """Records of the envs with ``done[i]`` (in env order), then zero their counters.

        ``truncated``/``success``/``progress`` are ``[E]``, read only where ``done``. Extras hold the
        per-step mean of each reward term and, when ``progress`` is given, ``"progress"``.
        """
        ended = np.flatnonzero(done)
        records = []
        for i in ended:
            n = max(1, int(self.lengths[i]))
            extras = {f"reward/{k}": float(v[i]) / n for k, v in self.terms.items()}
            if progress is not None:
                extras["progress"] = float(progress[i])
            records.append(EpisodeRecord(env_index=int(i), episode_return=float(self.returns[i]),
                                         length=int(self.lengths[i]), success=bool(success[i]),
                                         truncated=bool(truncated[i]), extras=extras))
        self.returns[ended] = 0.0
        self.lengths[ended] = 0
        for v in self.terms.values():
            v[ended] = 0.0
        return records
