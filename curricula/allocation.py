"""Actor allocation: which actor runs which task, in which mode.

:func:`apportion` turns a segment's task shares into actor counts; :func:`allocate` applies the rule
(evaluators first while a round is open, then the training shares, keeping actors where they are when
the counts allow); :func:`rotation_window` gives a rotating segment's actors their tasks by the shares
when the actors are fewer than the tasks. An :class:`ActorJob` is the curriculum's decision for one
actor; the learner turns it into the wire's task assignment.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Collection, Mapping, Optional, Sequence

from curricula.schedule import Segment
from curricula.schema import EvaluationConfig


@dataclass(frozen=True)
class ActorJob:
    """What one actor should run now. An evaluation job may hold several tasks: ``task`` and ``also``,
    evaluated together (their environments stepped in one batched forward)."""

    task: str
    mode: str  # "train" or "eval"
    smoothness_weight: float = 0.0
    greedy: bool = False
    also: tuple[str, ...] = ()
    # an evaluation job's round (its step): a job of an earlier round is dealt afresh, not kept
    round: Optional[int] = field(default=None, compare=False)

    @property
    def tasks(self) -> tuple[str, ...]:
        """Every task of the job, ``task`` first."""
        return (self.task, *self.also)


Assignment = ActorJob  # the name before the wire's task assignment had its own type


def apportion(shares: Sequence[float], n: int) -> list[int]:
    """Turn shares into ``n`` actor counts by largest-remainder (Hamilton) rounding.

    Quotas are ``n * share / sum(shares)``; each task gets the floor of its quota and the leftover actors
    go to the largest remainders, ties to the earlier task. When ``n >= len(shares)`` every task gets at
    least one actor: a task left at zero takes one from the task most above its quota (ties: the later
    task). With fewer actors than tasks, the tasks with the largest shares get one each.
    """
    k = len(shares)
    if k == 0 or n <= 0:
        return [0] * k
    total = float(sum(shares))
    quotas = [n * s / total for s in shares]
    counts = [math.floor(q + 1e-9) for q in quotas]
    rest = n - sum(counts)
    by_remainder = sorted(range(k), key=lambda i: (-round(quotas[i] - counts[i], 9), i))
    for i in by_remainder[:rest]:
        counts[i] += 1
    if n >= k:
        for i in sorted((i for i in range(k) if counts[i] == 0), key=lambda i: (-quotas[i], i)):
            donor = max((j for j in range(k) if counts[j] > 1),
                        key=lambda j: (round(counts[j] - quotas[j], 9), j))
            counts[donor] -= 1
            counts[i] += 1
    return counts


# (shares, n) -> (the windows so far, each task's turns in them, the shares as integers over a common
# denominator)
_WINDOWS: dict[tuple[tuple[tuple[str, float], ...], int], tuple[list[tuple[str, ...]], list[int], list[int]]] = {}


def rotation_window(shares: Sequence[tuple[str, float]], n: int, rotation: int) -> tuple[str, ...]:
    """The tasks the ``n`` training actors of a rotating segment run in its ``rotation``-th window.

    Each task's actor-turns follow its share: window ``r`` goes, one actor at a time, to the task whose
    turns so far fall furthest below ``(r + 1) * n * share`` (ties: the earlier task in the stage's
    order), so after ``R`` windows every task has had within one turn of ``R * n * share`` (smooth
    weighted round-robin). Equal shares give plain round-robin in the stage's order: window ``r`` is
    tasks ``r*n .. r*n + n - 1`` modulo the task count. A task whose share exceeds ``1 / n`` takes more than
    one actor in some windows. Exact integer arithmetic, so equal shares tie exactly.
    """
    key = (tuple((str(t), float(s)) for t, s in shares), int(n))
    if key not in _WINDOWS:
        if len(_WINDOWS) >= 256:  # configs are few; bound the cache anyway
            _WINDOWS.clear()
        fractions = [Fraction(s) for _, s in key[0]]
        scale = math.lcm(*(f.denominator for f in fractions))
        _WINDOWS[key] = ([], [0] * len(fractions), [int(f * scale) for f in fractions])
    windows, turns, weights = _WINDOWS[key]
    total = sum(weights)
    while len(windows) <= rotation:
        r = len(windows)
        window = []
        for _ in range(n):  # due minus turns, in units of 1 / total
            i = max(range(len(weights)), key=lambda j: ((r + 1) * n * weights[j] - turns[j] * total, -j))
            window.append(key[0][i][0])
            turns[i] += 1
        windows.append(tuple(window))
    return windows[rotation]


def _evaluators(names: list[str], prev: Mapping[str, ActorJob], pending: list[str], evaluation: EvaluationConfig,
                done: bool, barred: Collection[str] = (), costs: Optional[Mapping[str, float]] = None,
                round_step: Optional[int] = None) -> dict[str, ActorJob]:
    """The evaluation jobs while a round is open (see :func:`allocate`).

    An evaluator keeps its previous job of this round (``round_step``), unchanged, while the job holds a
    pending task that no job kept before it holds (jobs of more tasks are considered first, then by
    name): the actor is part way through it, and a job that completed some of its tasks still plays the
    others. The pending tasks no kept job
    holds are dealt to the other evaluators, the costliest first (``costs``: a task's longest evaluation
    episode in the latest round; unknown: 0), each to the evaluator with the least cost so far (then the
    fewest tasks, then the first name), at most ``evaluation.tasks_per_actor`` each (null: no limit). An
    evaluator left without a task doubles the pending task fewest evaluators hold (its previous one on a
    tie), alone: more evaluators than tasks, or a backup of a task whose evaluator may be slow."""
    n = len(names)
    n_eval = n if done else (min(evaluation.actors, n - 1) if n > 1 else 1)
    able = [a for a in names if a not in barred]
    was_eval = [a for a in able if a in prev and prev[a].mode == "eval"]
    evaluators = sorted((was_eval + [a for a in able if a not in was_eval])[:n_eval])
    if not evaluators:
        return {}
    load = {x: 0 for x in pending}
    costs = costs or {}
    out: dict[str, ActorJob] = {}
    for a in sorted((a for a in evaluators if prev.get(a) is not None and prev[a].mode == "eval"
                     and prev[a].round == round_step), key=lambda a: (-len(prev[a].tasks), a)):
        p = prev[a]
        if any(load.get(x) == 0 for x in p.tasks):
            for x in p.tasks:
                if x in load:
                    load[x] += 1
            out[a] = ActorJob(p.task, "eval", 0.0, evaluation.greedy, p.also, round_step)
    free = [a for a in evaluators if a not in out]
    uncovered = sorted((x for x in pending if load[x] == 0), key=lambda x: -float(costs.get(x, 0.0)))
    limit = evaluation.tasks_per_actor or len(uncovered)
    batches: dict[str, list[str]] = {a: [] for a in free}
    spent = {a: 0.0 for a in free}
    for x in uncovered:
        open_ = [a for a in free if len(batches[a]) < limit]
        if not open_:
            break
        a = min(open_, key=lambda a: (spent[a], len(batches[a]), a))
        batches[a].append(x)
        spent[a] += float(costs.get(x, 0.0))
    for a in free:
        batch = sorted(batches[a], key=pending.index)  # in round order
        if not batch:
            was = prev[a].task if a in prev and prev[a].mode == "eval" else None
            batch = [min(pending, key=lambda x: (load[x], x != was, pending.index(x)))]
        for x in batch:
            load[x] += 1
        out[a] = ActorJob(batch[0], "eval", 0.0, evaluation.greedy, tuple(batch[1:]), round_step)
    return out


def allocate(actor_names: Sequence[str], segment: Segment, smoothness_weight: float, pending: Sequence[str],
             evaluation: Optional[EvaluationConfig], done: bool,
             current: Optional[Mapping[str, ActorJob]] = None, barred: Collection[str] = (),
             at_step: int = 0, eval_costs: Optional[Mapping[str, float]] = None,
             eval_round: Optional[int] = None) -> dict[str, ActorJob]:
    """What every actor should run (the rule of ``Controller.assign``).

    Args:
        actor_names: the live actors.
        segment: the schedule segment trained now (its shares become actor counts by :func:`apportion`).
        smoothness_weight: the training jobs' smoothness weight.
        pending: tasks the open evaluation round still needs episodes of (empty: no round open).
        evaluation: the evaluation settings (None: no evaluation).
        done: the budget is spent (then every actor evaluates).
        current: the previous jobs; actors keep their mode and task where the new counts allow.
        barred: actors that may not evaluate in this round (they timed out on an evaluation job); they
            train, and the evaluators are chosen from the others (none: the round gets no evaluator).
        at_step: the step count (selects the window of tasks of a rotating segment).
        eval_costs: per task, what evaluating it costs (the longest episode of its latest round): the
            pending tasks are dealt to several evaluators by it.
        eval_round: the open round's step (evaluation jobs of another round are not kept).
    """
    names = sorted(set(actor_names))
    if not names:
        return {}
    prev = dict(current or {})
    out: dict[str, ActorJob] = {}
    if pending and evaluation is not None:
        out = _evaluators(names, prev, list(pending), evaluation, done, barred, eval_costs, eval_round)
    train = [a for a in names if a not in out]
    labels = list(segment.labels)
    if segment.rotate_every and 0 < len(train) < len(labels):
        # rotation r trains a window of len(train) actor-turns, given out by the shares
        window = Counter(rotation_window(segment.shares, len(train), segment.rotation(at_step)))
        quota = {x: window[x] for x in labels}
    else:
        quota = dict(zip(labels, apportion([s for _, s in segment.shares], len(train))))
    rest = []
    for a in train:
        p = prev.get(a)
        if p is not None and p.mode == "train" and quota.get(p.task, 0) > 0:
            quota[p.task] -= 1
            out[a] = ActorJob(p.task, "train", smoothness_weight)
        else:
            rest.append(a)
    fill = [x for x in labels for _ in range(quota[x])]
    for a, task in zip(rest, fill):
        out[a] = ActorJob(task, "train", smoothness_weight)
    return {a: out[a] for a in names if a in out}
