"""Evaluating actors that deliver nothing lose their job: every evaluation round completes or says why not.

An actor that joins and heartbeats but never runs its evaluation episodes (a stuck process, a fake peer)
must not stall a round. :class:`EvaluatorWatch` keeps, per evaluating actor, when it last showed progress
on its job (the job's start, or its last report of evaluation episodes). One silent for longer than
``curriculum.evaluation.actor_timeout_s`` is *barred* for the rest of the round: the allocation gives its
job to another actor (:func:`curricula.allocation.allocate`, ``barred``). When every live actor is barred
the round is closed incomplete with the reason (``evaluations.json``: ``"complete": false, "reason"``).
A new round clears the bars: an actor that was slow once is tried again.

One evaluator's episodes count per task. When several actors evaluate the same task (every actor once the
budget is spent, or more evaluators than tasks), each plays the round's full, fixed plan of episodes
(:mod:`actors.evaluation`); if the round took the first episodes to arrive from any of them, it would take
the short ones, and on a task whose failures outlast its successes (a time limit) it would overstate the
success. So each task of the round has an *owner*, the first of its evaluators (by name) when the task
gets its first, kept while it evaluates that task; only the owner's episodes count, and the others' are
ignored. Only when an owner leaves the task mid-round (barred, dead) does a new owner's plan complete the
count that the old one started.
"""
from __future__ import annotations

import logging
from typing import Any, Collection, Mapping, Optional

from learner.run.files import eval_metrics, eval_record, write_evaluations
from learner.run.progress import progress_log

log = logging.getLogger(__name__)


class EvaluatorWatch:
    """Per evaluating actor: its job and when it last made progress; and the actors barred this round."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = float(timeout_s)
        self.round: Optional[int] = None
        # actor -> (the tasks of its evaluation job, last progress)
        self.since: dict[str, tuple[tuple[str, ...], float]] = {}
        self.barred: set[str] = set()
        self.owner: dict[str, str] = {}  # task -> the evaluator whose episodes count this round
        self.timed_out = 0  # evaluation jobs taken away, over the run

    def jobs(self, round_step: Optional[int], jobs: Mapping[str, Any], now: float) -> None:
        """Follow the new assignment ``jobs`` (actor -> ActorJob) of the round at ``round_step``. An
        evaluation job may hold several tasks (``ActorJob.tasks``); its actor owns each of them that has no
        owner yet (the first such evaluator by name)."""
        if round_step != self.round:
            self.round, self.barred = round_step, set()
            self.since.clear()
            self.owner.clear()
        evaluating = {n: tuple(j.tasks) for n, j in jobs.items() if j.mode == "eval"}
        for n in [n for n in self.since if self.since[n][0] != evaluating.get(n)]:
            del self.since[n]  # no longer evaluating, or on other tasks: its clock restarts
        for n, tasks in evaluating.items():
            self.since.setdefault(n, (tasks, now))
        for task in {t for tasks in evaluating.values() for t in tasks}:
            if task not in evaluating.get(self.owner.get(task, ""), ()):  # no owner yet, or it left the task
                self.owner[task] = min(n for n, tasks in evaluating.items() if task in tasks)

    def counts(self, actor: str, task: str) -> bool:
        """Whether ``actor``'s evaluation episodes of ``task`` count in this round (it owns the task, or
        the task has no owner: no assignment was made through :meth:`jobs`)."""
        return self.owner.get(task, actor) == actor

    def progress(self, actor: str, now: float) -> None:
        """``actor`` reported evaluation episodes of the open round."""
        if actor in self.since:
            self.since[actor] = (self.since[actor][0], now)

    def expire(self, now: float) -> list[str]:
        """Bar (and return) the evaluating actors silent for longer than the timeout."""
        late = sorted(n for n, (_task, t) in self.since.items() if now - t > self.timeout_s)
        for n in late:
            del self.since[n]
            self.barred.add(n)
        self.timed_out += len(late)
        return late

    def nobody_left(self, alive: Collection[str]) -> bool:
        """Every live actor is barred (and there is one at least): no actor can run the round."""
        return bool(alive) and all(a in self.barred for a in alive)


def publish_round(run: Any, sinks: Any) -> None:
    """The round that just closed (the last of ``run.controller.history``): its metrics, ``evaluations.json``
    and the progress line."""
    rec = eval_record(run.controller.history[-1])
    sinks.write(rec["step"], eval_metrics(rec))
    write_evaluations(run.run_dir, run.controller.history)
    why = "" if rec["complete"] else f" (incomplete: {rec.get('reason')})"
    progress_log.info("evaluation at step %s: average return %s | %s%s", f"{rec['step']:,}",
                      "n/a" if rec["avg_return"] is None else f"{rec['avg_return']:+.3f}",
                      " ".join(f"{t} {v['return']:+.2f}" for t, v in rec["tasks"].items()
                               if v["return"] is not None), why)


def watch(run: Any, alive: Collection[str], sinks: Any) -> bool:
    """:meth:`learner.run.state.Run.watch_evaluators`, publishing the round if that closed it. Returns
    whether the assignments must be recomputed."""
    before = len(run.controller.history)
    changed = run.watch_evaluators(alive)
    if len(run.controller.history) > before:
        publish_round(run, sinks)
    return changed
