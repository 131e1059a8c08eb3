"""An evaluator's episodes: which mode each environment plays, and which of its episodes count.

An evaluation job (:class:`~protocol.assignment.EvalSpec`) asks for ``episodes`` episodes of the task in
its mode (greedy or sampled) and, with ``both``, as many in the other mode. The episodes are fixed in
advance: ``episodes x modes`` slots, the modes interleaved, dealt round-robin to the E environments, and
each environment plays its slots in order (its first slot from the reset, the next from its next episode).
So the episodes that count do not depend on how long they last -- taking the first M to finish would
favour short ones -- and with an even E and both modes half the environments act greedily and half sample,
in one batched forward (:meth:`greedy` is the per-environment mask for :meth:`actors.policy.ActorPolicy.act`).
An environment whose slots are done keeps stepping in lockstep; its episodes are not reported.
"""
from __future__ import annotations

from collections import deque
from typing import Optional

import numpy as np

from protocol.assignment import EvalSpec
from protocol.episodes import EVAL_GREEDY

SAMPLED = "eval"


def mode_of(greedy: bool) -> str:
    """The episode mode on the wire: :data:`protocol.episodes.EVAL_GREEDY` or ``"eval"`` (sampled)."""
    return EVAL_GREEDY if greedy else SAMPLED


def eval_envs(spec: EvalSpec, envs: int) -> int:
    """No more environments than episodes to run (in both modes together)."""
    return max(1, min(int(envs), spec.episodes * (2 if spec.both else 1)))


class EvalPlan:
    """The slots (episode modes) of each environment of one evaluation job."""

    def __init__(self, spec: EvalSpec, num_envs: int) -> None:
        modes = (spec.greedy, not spec.greedy) if spec.both else (spec.greedy,)
        slots = [m for _ in range(spec.episodes) for m in modes]
        self.slots: list[deque] = [deque(slots[e::num_envs]) for e in range(num_envs)]
        self.wanted = {mode_of(m): spec.episodes for m in modes}
        self._greedy = np.array([q[0] if q else spec.greedy for q in self.slots], dtype=bool)

    @property
    def greedy(self) -> np.ndarray:
        """``[E]`` bool: whether each environment's current episode acts greedily."""
        return self._greedy

    def finished(self, env_index: int) -> Optional[str]:
        """An episode of ``env_index`` ended: the mode it counts in, or None (that environment is done)."""
        q = self.slots[env_index]
        if not q:
            return None
        greedy = q.popleft()
        if q:
            self._greedy[env_index] = q[0]
        return mode_of(greedy)

    @property
    def done(self) -> bool:
        """Every slot played."""
        return not any(self.slots)
