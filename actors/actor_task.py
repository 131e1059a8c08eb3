"""One task as an actor runs it: the environments, the policy and the buffers built from one assignment.

An actor holds the task it runs (``Actor.task``) and, with ``actors.park_tasks``, the training tasks it was
moved off (:mod:`actors.parking`); :meth:`ActorTask.rebind` resumes a parked one under a new assignment.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from actors.envs.minihack import ActionUnion
from actors.envs.smoothness import SmoothnessTracker
from actors.evaluation import EvalPlan, eval_envs
from actors.parking import env_signature
from actors.policy import ActorPolicy
from actors.quadruped_vector import make_vector_envs
from actors.vector import EpisodeRecord
from protocol.assignment import TaskAssignment
from protocol.episodes import EpisodeStat


def task_seed(asg: TaskAssignment, actor_id: int, incarnation: int) -> int:
    """The seed of an assignment's environments (environment i: seed + i) and of its policy's draws: the
    run's seed, the actor and its incarnation; an evaluation job's also its round, so each round plays
    fresh levels (and action noise) and a round repeats exactly."""
    seed = (asg.seed * 1_000_003 + actor_id * 10_007 + incarnation * 101) % (2**31 - 1)
    if asg.eval is not None:
        seed = (seed + (asg.eval.round + 1) * 7_919) % (2**31 - 1)
    return seed


def eval_signature(asg: TaskAssignment, envs_override: Optional[int]) -> Optional[tuple]:
    """What an evaluation task's environments are built from: another job with the same signature can play
    on them (:meth:`ActorTask.reuse_for_eval`); None for a training task."""
    if asg.eval is None or asg.mode != "eval":
        return None
    return asg.run, asg.task, env_signature(asg, eval_envs(asg.eval, int(envs_override or asg.envs)))


class ActorTask:
    """Everything built from one assignment: environments, policy, buffers."""

    def __init__(self, asg: TaskAssignment, actor_id: int, incarnation: int, envs_override: Optional[int],
                 policy: Optional[ActorPolicy] = None) -> None:
        """``policy``: act through this one (shared with other tasks: :mod:`actors.eval_group`, which sets
        its masks) instead of building a network of the task's own."""
        self.asg = asg
        self.key = asg.key
        self.mode = asg.mode
        self.eval = asg.eval
        self.E = int(envs_override or asg.envs)
        if self.eval is not None:  # no more environments than episodes to run
            self.E = eval_envs(self.eval, self.E)
        self.plan = EvalPlan(self.eval, self.E) if self.eval is not None else None
        self.T = asg.unroll_length
        self.seed = seed = task_seed(asg, actor_id, incarnation)
        self.union = ActionUnion.from_dict(asg.union) if asg.union else None
        self.mask = self.union.mask(asg.env_id) if self.union is not None else None
        self.policy = policy if policy is not None else self._make_policy(asg)
        self.envs = make_vector_envs(asg.env_id, asg.observation, self.E, dict(asg.env_kwargs),
                                     seed=seed, max_episode_steps=asg.max_episode_steps,
                                     exploration_bonus=asg.exploration_bonus if self.mode == "train" else 0.0,
                                     exploration_stop=asg.exploration_stop)
        space = self.envs.observation_space
        self.obs = np.empty((self.T + 1, self.E, *space.shape), dtype=space.dtype)
        self.envs.reset(seeds=[seed + i for i in range(self.E)], out=self.obs[0])
        self.smoother: Optional[SmoothnessTracker] = None
        self.set_smoothness(asg.smoothness_weight)

    def reuse_for_eval(self, asg: TaskAssignment, actor_id: int, incarnation: int, policy: ActorPolicy) -> None:
        """Play the evaluation job ``asg`` (of the same task and environments: :func:`eval_signature`) on
        these environments: its round's seeds, reset now, a fresh plan, acting through ``policy``. Lockstep
        MiniHack environments restart their seed streams at a seeded reset, so the episodes are those of
        environments built afresh for the job (``tests/actors/test_eval_group.py``)."""
        assert asg.eval is not None and self.eval is not None
        self.asg, self.key, self.eval = asg, asg.key, asg.eval
        self.plan = EvalPlan(self.eval, self.E)
        self.seed = task_seed(asg, actor_id, incarnation)
        self.policy = policy
        self.envs.reset(seeds=[self.seed + i for i in range(self.E)], out=self.obs[0])

    @property
    def reusable(self) -> bool:
        """Whether another evaluation job may play on these environments: lockstep environments, whose
        seeded reset restarts each one's seed stream (the Go1's batch draws its terrain when it is built)."""
        from actors.vector import LockstepEnvs

        return self.mode == "eval" and isinstance(self.envs, LockstepEnvs)

    def _make_policy(self, asg: TaskAssignment) -> ActorPolicy:
        policy = ActorPolicy(dict(asg.model), dict(asg.spaces), self.seed)
        policy.set_mask(self.mask)
        return policy

    def rebind(self, asg: TaskAssignment) -> None:
        """Resume this parked task under ``asg`` (same environments): a new network when the model changed
        (growth; it waits for the learner's weights), the stage's smoothness weight."""
        if asg.model_rev != self.asg.model_rev or dict(asg.model) != dict(self.asg.model):
            self.policy = self._make_policy(asg)
        self.asg, self.key = asg, asg.key
        self.set_smoothness(asg.smoothness_weight)

    def episode(self, ep: EpisodeRecord, mode: Optional[str] = None) -> EpisodeStat:
        """The statistics of an episode that just finished in one of this task's environments (``mode``:
        an evaluation episode's, "eval" or "eval-greedy"; default the task's mode)."""
        return EpisodeStat(self.asg.task, ep.episode_return, ep.length, ep.success, mode or self.mode,
                           dict(ep.extras))

    def set_smoothness(self, weight: float) -> None:
        """Apply the stage's smoothness weight: inside the environment where it computes the reward on the
        actions it applies (quadruped), else here on the policy's action output."""
        if hasattr(self.envs, "set_smoothness_weight"):
            self.envs.set_smoothness_weight(weight)
            self.smooth_w = 0.0
        else:
            self.smooth_w = weight

    def env_cpu_seconds(self) -> dict[str, float]:
        """The environments' own CPU seconds per ledger component (``{}`` where they keep none)."""
        return self.envs.cpu_seconds() if hasattr(self.envs, "cpu_seconds") else {}

    def close(self) -> None:
        self.envs.close()
