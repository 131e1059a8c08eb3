"""An evaluation job's tasks run together: one batched policy forward over the environments of all of them.

An evaluation assignment names its task and, in ``eval.also`` (:class:`~protocol.assignment.EvalSpec`), the
job's other tasks (``curriculum.evaluation.tasks_per_actor``). Each task gets its own environments, seeds and
fixed plan of episodes (:class:`~actors.actor_task.ActorTask`, :mod:`actors.evaluation`), exactly as when it
is evaluated alone; what they share is one :class:`~actors.policy.ActorPolicy`, so a step is one forward
over the concatenated observations (each row with its task's legal-action mask and, for a recurrent core,
its own state) instead of one small forward per task, one task after another. A task whose plan is done
leaves the batch: its environments stop stepping and its rows leave the forward. Greedy episodes are the
ones each task plays alone (``tests/actors/test_eval_group.py``); sampled ones draw from the one shared
generator, so they are other draws of the same policy. What it saves is measured by
``benchmarks/eval_round.py`` (BENCHMARKS.md, section 1).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Optional

import numpy as np

from actors.actor_task import ActorTask, eval_signature, task_seed
from actors.policy import ActorPolicy
from protocol.assignment import TaskAssignment
from protocol.cputime import CpuLedger, clock
from protocol.episodes import EpisodeStat


def member_assignments(asg: TaskAssignment) -> list[TaskAssignment]:
    """The single-task assignments of an evaluation job: its own task first, then ``eval.also``'s."""
    assert asg.eval is not None
    own = replace(asg, eval=replace(asg.eval, also=()))
    return [own] + [replace(own, task=t.task, env_id=t.env_id, env_kwargs=dict(t.env_kwargs),
                            max_episode_steps=t.max_episode_steps) for t in asg.eval.also]


class EvalGroup:
    """The tasks of one evaluation job, stepped in lockstep through one shared policy."""

    mode = "eval"

    def __init__(self, asg: TaskAssignment, actor_id: int, incarnation: int, envs_override: Optional[int],
                 spares: Optional[dict[tuple, ActorTask]] = None) -> None:
        """``spares``: the tasks of an earlier job of this actor by :func:`~actors.actor_task.eval_signature`;
        a task of this job with the same signature plays on that one's environments (taken out of
        ``spares``) instead of building its own."""
        assert asg.mode == "eval" and asg.eval is not None
        self.asg, self.key, self.eval = asg, asg.key, asg.eval
        self.members: list[ActorTask] = []
        subs = member_assignments(asg)
        self.policy = ActorPolicy(dict(asg.model), dict(asg.spaces), task_seed(subs[0], actor_id, incarnation))
        self.reused = 0
        try:
            for sub in subs:
                spare = (spares or {}).pop(eval_signature(sub, envs_override), None)
                if spare is not None:
                    spare.reuse_for_eval(sub, actor_id, incarnation, self.policy)
                    self.members.append(spare)
                    self.reused += 1
                else:
                    self.members.append(ActorTask(sub, actor_id, incarnation, envs_override, policy=self.policy))
        except BaseException:
            self.close()
            raise
        self.T = self.members[0].T
        self.active = list(self.members)  # the tasks still playing their plan, in batch order
        self._set_masks()

    @property
    def eval_done(self) -> bool:
        """Every task has played its plan."""
        return not self.active

    def _set_masks(self) -> None:
        masks = [m.mask for m in self.active]
        if len(masks) == 1 or all(m is None for m in masks):
            self.policy.set_mask(masks[0] if masks else None)
            return
        A = self.policy.model.num_actions
        self.policy.set_mask(np.concatenate([np.broadcast_to(np.ones(A, bool) if mk is None else mk, (m.E, A))
                                             for m, mk in zip(self.active, masks)]))

    def play(self, steps: int, cpu: CpuLedger) -> tuple[int, dict[str, list[EpisodeStat]]]:
        """Up to ``steps`` lockstep steps of the tasks still playing; returns the environment steps taken
        and, per task, the counted episodes that finished (in order)."""
        finished: dict[str, list[EpisodeStat]] = {}
        taken = 0
        for _ in range(steps):
            if not self.active:
                break
            c = clock()
            obs = [m.obs[0] for m in self.active]
            greedy = [m.plan.greedy for m in self.active]
            a, _lp, _out = self.policy.act(obs[0] if len(obs) == 1 else np.concatenate(obs),
                                           greedy=greedy[0] if len(greedy) == 1 else np.concatenate(greedy))
            cpu.lap("inference", c)
            ended, start, leaving = [], 0, []
            for i, m in enumerate(self.active):
                mine = a[start:start + m.E]
                start += m.E
                res = m.envs.step(m.union.to_local(m.asg.env_id, mine) if m.union is not None else mine)
                ended.append(res.terminated | res.truncated)
                m.obs[0] = res.obs
                for ep in res.episodes:
                    mode = m.plan.finished(ep.env_index)
                    if mode is not None:
                        finished.setdefault(m.asg.task, []).append(m.episode(ep, mode))
                taken += m.E
                if m.plan.done:
                    leaving.append(i)
            # a recurrent core restarts where an episode ended
            self.policy.episodes_ended(ended[0] if len(ended) == 1 else np.concatenate(ended))
            if leaving:
                self._leave(leaving)
        return taken, finished

    def _leave(self, leaving: list[int]) -> None:
        """Take the tasks at these batch positions out of the batch (their plans are done): the policy keeps
        the other rows' core state and masks."""
        rows, start = [], 0
        for i, m in enumerate(self.active):
            if i not in leaving:
                rows.extend(range(start, start + m.E))
            start += m.E
        self.policy.keep_rows(np.asarray(rows, dtype=np.int64))
        self.active = [m for i, m in enumerate(self.active) if i not in leaving]

    def spares(self) -> dict[tuple, ActorTask]:
        """The job's tasks whose environments a later job may play on (``ActorTask.reusable``), by
        signature; the caller closes the others."""
        return {eval_signature(m.asg, m.E): m for m in self.members if m.reusable}

    def set_smoothness(self, weight: float) -> None:
        """Nothing: evaluation episodes earn no smoothness reward (the job's weight is 0)."""

    def env_cpu_seconds(self) -> dict[str, float]:
        """The environments' own CPU seconds per ledger component, over the job's tasks."""
        out: dict[str, float] = {}
        for m in self.members:
            for k, v in m.env_cpu_seconds().items():
                out[k] = out.get(k, 0.0) + v
        return out

    def close(self) -> None:
        """Close every task's environments."""
        for m in self.members:
            m.close()

    def __repr__(self) -> str:
        return f"EvalGroup({', '.join(m.asg.task for m in self.members)}; round {self.eval.round})"


def make_task(asg: TaskAssignment, actor_id: int, incarnation: int, envs_override: Optional[int],
              spares: Optional[dict[tuple, ActorTask]] = None) -> Any:
    """What an actor runs for ``asg``: an :class:`EvalGroup` for an evaluation job (one task or several;
    ``spares``: :class:`EvalGroup`'s), else an :class:`~actors.actor_task.ActorTask`."""
    if asg.mode == "eval" and asg.eval is not None:
        return EvalGroup(asg, actor_id, incarnation, envs_override, spares)
    return ActorTask(asg, actor_id, incarnation, envs_override)
