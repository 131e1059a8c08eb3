"""The curriculum controller, driven by the learner's env-step count.

It composes three parts: :mod:`curricula.schedule` (the segments of the run, the settings and events
at each step), :mod:`curricula.evaluation` (the evaluation rounds) and :mod:`curricula.allocation`
(which actor runs what). The names they define are importable from here too.

Everything that depends only on the step count (position, settings, events, actor assignment) is a pure
function of it, so a fake step clock drives it in tests and a resumed run continues exactly. The only
state is the evaluation bookkeeping (the round in progress and the history), saved by
:meth:`Controller.state_dict`.

What the learner calls, and when:

1. at the start of a run (and after resuming at step S): ``stage_settings(S)`` for the smoothness
   weight, regulariser, weight decay and learning rate; ``model_config(S)`` for the network to build
   (the grown one if a growth stage has started); on a fresh run ``advance(-1, 0)``, which returns the
   first stage's :class:`StageStart` and the step-0 :class:`EvalDue`;
2. after every update that moved the count from ``before`` to ``after``: ``advance(before, after)``
   and, for each event in the returned order: :class:`TaskBoundary` -> take the EWC snapshot of
   ``finished`` if ``boundary.snapshot`` (with ``boundary.regularizer``'s settings), *before* any
   growth; :class:`StageStart` -> apply ``settings`` and, if ``grow`` is set, grow the network with that
   model block and rebuild the optimiser; :class:`EvalDue` -> nothing more (``advance`` opened the
   evaluation round). If any event came back, re-send every actor its ``assign(...)``;
3. for every finished evaluation episode: ``record_eval(task, return, success, greedy)`` (``greedy``: the
   mode it was played in); when it returns True the set of tasks still being evaluated changed: re-send
   ``assign(...)``. An evaluator's job asks for ``eval_round_episodes`` episodes per mode (the final
   round's ``final_episodes``, else ``episodes``), in both modes when ``evaluation.both_modes``;
4. each update: ``regularizer_active(env_steps)`` says whether to add the EWC penalty;
5. the run is over when ``finished(env_steps)``: the budget is spent and the final evaluation done;
   ``history`` and ``task_schedule()`` then go to :func:`curricula.results.write_results`.
"""
from __future__ import annotations

from typing import Any, Collection, Mapping, Optional, Sequence

from curricula.allocation import ActorJob, Assignment, allocate, apportion
from curricula.evaluation import EvaluationRounds
from curricula.schedule import (Boundary, EvalDue, Event, Position, Schedule, Segment, StageSettings, StageStart,
                                TaskBoundary)
from curricula.schema import RunConfig
from learner.models.config import ModelConfig

STATE_FORMAT_VERSION = 1

__all__ = ["ActorJob", "Assignment", "Boundary", "Controller", "EvalDue", "Event", "Position", "Segment",
           "StageSettings", "StageStart", "TaskBoundary", "apportion"]


class Controller:
    """The curriculum of one run: schedule, settings, events, actor assignment and evaluation."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.schedule = Schedule(cfg)
        self.rounds = EvaluationRounds(cfg.curriculum.evaluation, [t.label for t in cfg.tasks])
        s = self.schedule
        self.by_label, self.staged, self.segments = s.by_label, s.staged, s.segments
        self.order, self.sequence, self.steps_per_task = s.order, s.sequence, s.steps_per_task
        self.total_steps: int = s.total_steps
        self.evaluation = self.rounds.evaluation

    # -- schedule ----------------------------------------------------------------------------------
    def segment_at(self, env_steps: int) -> Segment:
        """The segment containing step ``env_steps`` (the last one once the budget is spent)."""
        return self.schedule.segment_at(env_steps)

    def position(self, env_steps: int) -> Position:
        """The curriculum position after ``env_steps`` training steps."""
        return self.schedule.position(env_steps)

    def active_tasks(self, env_steps: int) -> frozenset:
        """Labels of the tasks trained at ``env_steps`` (whose training unrolls the learner accepts)."""
        return frozenset(self.segment_at(env_steps).labels)

    def task_schedule(self) -> dict[str, list[tuple[int, int]]]:
        """Task label -> the ``(start, end)`` step ranges in which it is trained, in schedule order."""
        return self.schedule.task_schedule()

    def progress(self, env_steps: int) -> float:
        """Fraction of the whole budget done."""
        return min(1.0, env_steps / self.total_steps)

    # -- settings ----------------------------------------------------------------------------------
    def stage_settings(self, env_steps: int) -> StageSettings:
        """Smoothness weight, regulariser (or None), weight decay and learning rate at ``env_steps``."""
        return self.schedule.stage_settings(env_steps)

    def model_config(self, env_steps: int) -> ModelConfig:
        """The ``model:`` block in force at ``env_steps``: the run's, merged with the grow block of every
        growth stage started at or before it (what to build when resuming there)."""
        return self.schedule.model_config(env_steps)

    def task_steps(self, env_steps: int, scope: str = "visit") -> int:
        """Steps the task (sequential) or stage (staged) trained now has trained: in this visit
        (``scope="visit"``) or over the whole run so far (``"total"``, earlier cycles included)."""
        return self.schedule.task_steps(env_steps, scope)

    def regularizer_active(self, env_steps: int, task_steps: Optional[int] = None) -> bool:
        """Whether the regulariser's penalty applies at ``env_steps``.

        True when the current segment has a regulariser, at least one snapshot exists (this is not the
        first segment) and the task trained now has trained ``min_task_steps`` steps, counted by
        ``min_task_steps_scope`` (see :class:`curricula.schema.RegularizerConfig`); ``task_steps``
        overrides that count.
        """
        return self.schedule.regularizer_active(env_steps, task_steps)

    # -- events ------------------------------------------------------------------------------------
    def eval_steps(self, before: int, after: int) -> list[int]:
        """Steps ``s`` with ``before < s <= after`` at which an evaluation is due."""
        return self.schedule.eval_steps(before, after)

    def events(self, before: int, after: int) -> list[Event]:
        """Events at steps ``s`` with ``before < s <= after`` (use ``before=-1`` to include step 0).

        Sorted by step; at one step a :class:`TaskBoundary` comes before the :class:`StageStart` (the
        snapshot is of the network before growth), which comes before the :class:`EvalDue`. A jump over
        several boundaries returns all of them. Pure: no state changes (see :meth:`advance`).
        """
        return self.schedule.events(before, after)

    def boundaries(self, before: int, after: int) -> list[TaskBoundary]:
        """Task boundaries crossed when the step count moves from ``before`` to ``after``."""
        return [e for e in self.events(before, after) if isinstance(e, TaskBoundary)]

    def advance(self, before: int, after: int) -> list[Event]:
        """:meth:`events`, and open an evaluation round for the last :class:`EvalDue` among them.

        An evaluation still open when a new one is due waits for its episodes and the due one is queued
        (``evaluation.overdue: wait``: :meth:`assign` then gives every actor to the open round, so training
        pauses), or is closed with the episodes it has (``close``: its history entry says ``"complete":
        false``); due evaluations skipped by a jump over several are recorded with no tasks.
        """
        events = self.events(before, after)
        for step in [e.at_step for e in events if isinstance(e, EvalDue)]:
            self.begin_eval(step)
        return events

    # -- evaluation --------------------------------------------------------------------------------
    def begin_eval(self, at_step: int) -> None:
        """Open the evaluation round of ``at_step`` (closing any open one); the round at the end of the
        budget is the final one (``final_episodes`` per task)."""
        self.rounds.begin(at_step, final=at_step >= self.total_steps)

    @property
    def history(self) -> list[dict[str, Any]]:
        """The closed evaluation rounds, oldest first."""
        return self.rounds.history

    @property
    def eval_round_step(self) -> Optional[int]:
        """The step of the open evaluation round (it identifies the round's episodes), or None."""
        return self.rounds.round_step

    @property
    def eval_round_episodes(self) -> Optional[int]:
        """Episodes per task (per mode) the open evaluation round asks for, or None."""
        return self.rounds.round_episodes

    def eval_pending(self) -> bool:
        """Whether an evaluation round is open."""
        return self.rounds.pending()

    def pending_eval_tasks(self) -> list[str]:
        """Tasks of the open round that still need episodes, in task-list order."""
        return self.rounds.pending_tasks()

    def abandon_eval(self, reason: str) -> None:
        """Close the open evaluation round now, incomplete, saying ``reason`` (no actor can finish it)."""
        self.rounds.abandon(reason)

    def record_eval(self, task: str, episode_return: float, success: Optional[bool] = None,
                    greedy: Optional[bool] = None, version: Optional[int] = None,
                    length: Optional[int] = None) -> bool:
        """Count one finished evaluation episode (``greedy``: its mode; None: the primary one; ``version``: the
        policy version that played it; ``length``: its env steps, what the next rounds deal tasks by);
        True when the set of pending tasks changed.

        Episodes beyond the round's count per task and mode, of unknown tasks, or with no round open are
        ignored. The round closes (into ``history``) when every task has its episodes in both modes.
        """
        return self.rounds.record(task, episode_return, success, greedy, version, length)

    def finished(self, env_steps: int) -> bool:
        """The budget is spent and the final evaluation (if configured) is done."""
        return env_steps >= self.total_steps and self.rounds.final_done(self.total_steps)

    # -- actors ------------------------------------------------------------------------------------
    def assign(self, env_steps: int, actor_names: Sequence[str],
               current: Optional[Mapping[str, ActorJob]] = None, barred: Collection[str] = ()) -> dict[str, ActorJob]:
        """What every actor should run at ``env_steps``.

        While an evaluation round is open, ``evaluation.actors`` actors evaluate (all of them once the
        budget is spent or while the next round waits for this one; otherwise at least one actor keeps training when there are two or more), spread
        over the tasks that still need episodes. The other actors train: the segment's shares become
        actor counts by :func:`apportion`. Without ``current`` the assignment is a function of the
        sorted actor list alone: evaluators are the first names, then each task takes a contiguous block
        of names in the segment's task order. With ``current`` (the previous assignment), actors keep
        their mode and task where the new counts allow, and only the surplus moves, so an actor joining
        or leaving moves as few others as possible; the result is still deterministic. ``barred`` actors
        (timed out on an evaluation job this round) do not evaluate; see :func:`curricula.allocation.allocate`.
        """
        return allocate(actor_names, self.segment_at(env_steps), self.stage_settings(env_steps).smoothness_weight,
                        self.pending_eval_tasks(), self.evaluation,
                        env_steps >= self.total_steps or self.rounds.overdue, current, barred,
                        at_step=env_steps, eval_costs=self.rounds.longest, eval_round=self.eval_round_step)

    # -- status and persistence --------------------------------------------------------------------
    def describe(self, env_steps: int) -> dict[str, Any]:
        """Status fields for metrics and `dpnet status`."""
        pos = self.position(env_steps)
        seg = self.segments[pos.index]
        out = {"curriculum/task_index": pos.index, "curriculum/cycle": pos.cycle, "curriculum/task": pos.task.label,
               "curriculum/progress": self.progress(env_steps),
               "curriculum/task_progress": min(1.0, pos.task_steps / seg.steps),
               "curriculum/smoothness_weight": self.schedule.settings[pos.index].smoothness_weight,
               "curriculum/regularizer_active": int(self.regularizer_active(env_steps)),
               "curriculum/eval_pending": int(self.eval_pending()),
               "curriculum/eval_overdue": int(self.rounds.overdue)}
        if self.staged:
            out["curriculum/stage"] = seg.name
            out["curriculum/stage_index"] = pos.index
        return out

    def state_dict(self) -> dict[str, Any]:
        """The evaluation bookkeeping as plain data (lists, dicts, numbers, strings)."""
        return {"format_version": STATE_FORMAT_VERSION, "schedule": self.schedule.fingerprint(),
                **self.rounds.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output. Raises ValueError if it was saved for another schedule."""
        if state.get("format_version") != STATE_FORMAT_VERSION:
            raise ValueError(f"controller state format_version {state.get('format_version')!r} "
                             f"is not {STATE_FORMAT_VERSION}")
        diff = self.schedule.mismatch(state.get("schedule"))
        if diff is not None:
            raise ValueError(f"controller state was saved for a different curriculum schedule ({diff})")
        self.rounds.load_state_dict(state)
