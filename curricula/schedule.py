"""The curriculum's schedule: what is trained at each environment step, with which settings, and the
events crossed when the step count moves. Pure functions of the step count and the config.

The schedule is a list of :class:`Segment` s, stretches of steps with one fixed set of tasks:

- sequential curricula (MiniHack): one segment per task visit, the ordered task list repeated
  ``cycles`` times, each visit ``steps_per_task`` steps (or the task's own ``steps``);
- staged curricula (locomotion): one segment per stage, its tasks trained in parallel by shares of the
  actors.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Any, Optional, Union

from curricula.ordering import order_tasks
from curricula.schema import GROW_DEFAULTS, RegularizerConfig, RunConfig, TaskConfig
from learner.models.config import ModelConfig


@dataclass(frozen=True)
class Segment:
    """A stretch ``[start, end)`` of the schedule with one set of tasks and their normalised shares."""

    index: int
    name: str  # the task label (sequential) or the stage name (staged)
    start: int
    end: int
    cycle: int
    shares: tuple[tuple[str, float], ...]  # (task label, share), shares sum to 1
    stage: Optional[int]  # index into curriculum.stages; None for sequential curricula
    rotate_every: Optional[int] = None  # steps between task rotations when actors are fewer than tasks

    def rotation(self, env_steps: int) -> int:
        """How many rotations have happened in this segment by ``env_steps`` (0 without rotation)."""
        if not self.rotate_every:
            return 0
        return max(0, min(env_steps, self.end - 1) - self.start) // self.rotate_every

    @property
    def labels(self) -> tuple[str, ...]:
        """The segment's task labels in their configured order."""
        return tuple(label for label, _ in self.shares)

    @property
    def steps(self) -> int:
        """Length of the segment in environment steps."""
        return self.end - self.start


@dataclass(frozen=True)
class Position:
    """Where the curriculum is."""

    index: int  # segment index: position in the flattened (cycle, task) sequence, or the stage index
    cycle: int
    task: TaskConfig  # the task trained (sequential) or the stage's first task (staged)
    task_steps: int  # steps already spent in this segment (this task visit, or this stage)
    done: bool
    stage: Optional[int] = None  # stage index (staged), None (sequential)
    stage_name: Optional[str] = None
    tasks: frozenset = field(default_factory=frozenset)  # labels of the tasks trained now


@dataclass(frozen=True)
class StageSettings:
    """The training settings in force in one segment."""

    stage: Optional[int]
    name: str
    role: str  # "atomic" or "compositional" (sequential: "atomic")
    smoothness_weight: float  # per-step weight of r_smooth in the training reward
    regularizer: Optional[RegularizerConfig]  # None: no continual-learning penalty in this segment
    weight_decay: float
    lr: float


@dataclass(frozen=True)
class TaskBoundary:
    """The segment ``index`` ended at ``at_step``: ``finished`` were trained, ``started`` train next.

    Sequential curricula: one task each side. Staged curricula: the boundary is the stage end and the
    snapshot covers all of the stage's tasks (one Fisher estimated on data of all of them). At the end
    of the run ``started`` is empty. ``regularizer`` carries the settings for the EWC snapshot (Fisher
    samples, normalisation), taken from the next segment that uses a regulariser; it is None when no
    later segment does, and then no snapshot is needed.
    """

    at_step: int
    index: int
    finished: tuple[str, ...]
    started: tuple[str, ...]
    regularizer: Optional[RegularizerConfig] = None

    @property
    def snapshot(self) -> bool:
        """Whether the learner should take an EWC snapshot here."""
        return self.regularizer is not None


Boundary = TaskBoundary  # the name used before staged curricula existed


@dataclass(frozen=True)
class StageStart:
    """Stage ``stage`` starts at ``at_step`` (staged curricula only; stage 0 at step 0)."""

    at_step: int
    stage: int
    name: str
    grow: Optional[dict[str, Any]]  # the grown model block's changes (for grow_dpnet) or None
    settings: StageSettings


@dataclass(frozen=True)
class EvalDue:
    """An evaluation of every task is due at ``at_step``."""

    at_step: int


@dataclass(frozen=True)
class Rotate:
    """The actors of a rotating stage move on to the next tasks at ``at_step`` (re-send assignments)."""

    at_step: int


Event = Union[TaskBoundary, StageStart, EvalDue, Rotate]
_EVENT_RANK = {TaskBoundary: 0, StageStart: 1, EvalDue: 2, Rotate: 3}  # same step: snapshot, grow, evaluate


def build_segments(cfg: RunConfig) -> tuple[tuple[Segment, ...], list[TaskConfig], list[TaskConfig]]:
    """``(segments, order, sequence)``: the schedule, the tasks in first-trained order, and (sequential
    curricula) the ordered task list repeated ``cycles`` times (empty for staged ones)."""
    cur = cfg.curriculum
    by_label = {t.label: t for t in cfg.tasks}
    segments: list[Segment] = []
    start = 0
    if cur.staged:
        for i, stage in enumerate(cur.stages):
            segments.append(Segment(i, stage.name, start, start + stage.steps, 0, tuple(stage.shares.items()), i,
                                    stage.rotate_every_steps))
            start += stage.steps
        seen: list[str] = []
        for seg in segments:
            seen += [x for x in seg.labels if x not in seen]
        return tuple(segments), [by_label[x] for x in seen], []
    names = order_tasks(cur.order, [(t.label, t.type, t.direct_reward) for t in cfg.tasks],
                        type_order=cur.type_order or None, interleave=cur.interleave)
    order = [by_label[name] for name in names]
    sequence = order * cur.cycles
    for k, task in enumerate(sequence):
        steps = task.steps or cur.steps_per_task
        segments.append(Segment(k, task.label, start, start + steps, k // len(order), ((task.label, 1.0),), None))
        start += steps
    return tuple(segments), order, sequence


def segment_settings(cfg: RunConfig, seg: Segment) -> StageSettings:
    """The settings of segment ``seg``: a stage's own, else the curriculum's and optimiser's."""
    cur, opt = cfg.curriculum, cfg.optimizer
    if seg.stage is None:
        reg = cur.regularizer if cur.regularizer.enabled else None
        return StageSettings(None, seg.name, "atomic", cur.smoothness.weight, reg, opt.weight_decay, opt.lr)
    st = cur.stages[seg.stage]
    if st.smoothness_weight is not None:
        weight = st.smoothness_weight
    elif st.role == "compositional":
        weight = cur.smoothness.epsilon * cur.smoothness.weight
    else:
        weight = cur.smoothness.weight
    reg = None
    if st.uses_regularizer:
        reg = st.regularizer if st.regularizer.enabled else cur.regularizer
    wd = opt.weight_decay if st.weight_decay is None else st.weight_decay
    lr = opt.lr if st.lr is None else st.lr
    return StageSettings(seg.stage, st.name, st.role, weight, reg, wd, lr)


class Schedule:
    """The segments of one run and everything that follows from the step count alone."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.staged = cfg.curriculum.staged
        self.by_label: dict[str, TaskConfig] = {t.label: t for t in cfg.tasks}
        self.segments, self.order, self.sequence = build_segments(cfg)
        self.steps_per_task: Optional[int] = None if self.staged else cfg.curriculum.steps_per_task
        self._ends = [s.end for s in self.segments]
        self.total_steps: int = self.segments[-1].end
        self.settings: tuple[StageSettings, ...] = tuple(segment_settings(cfg, s) for s in self.segments)

    def segment_at(self, env_steps: int) -> Segment:
        """The segment containing step ``env_steps`` (the last one once the budget is spent)."""
        k = bisect.bisect_right(self._ends, max(0, env_steps))
        return self.segments[min(k, len(self.segments) - 1)]

    def position(self, env_steps: int) -> Position:
        """The curriculum position after ``env_steps`` training steps."""
        seg = self.segment_at(env_steps)
        name = seg.name if self.staged else None
        return Position(index=seg.index, cycle=seg.cycle, task=self.by_label[seg.labels[0]],
                        task_steps=env_steps - seg.start, done=env_steps >= self.total_steps,
                        stage=seg.stage, stage_name=name, tasks=frozenset(seg.labels))

    def task_schedule(self) -> dict[str, list[tuple[int, int]]]:
        """Task label -> the ``(start, end)`` step ranges in which it is trained, in schedule order."""
        out: dict[str, list[tuple[int, int]]] = {t.label: [] for t in self.cfg.tasks}
        for seg in self.segments:
            for label in seg.labels:
                out[label].append((seg.start, seg.end))
        return out

    def stage_settings(self, env_steps: int) -> StageSettings:
        """Smoothness weight, regulariser (or None), weight decay and learning rate at ``env_steps``."""
        return self.settings[self.segment_at(env_steps).index]

    def model_config(self, env_steps: int) -> ModelConfig:
        """The model block in force at ``env_steps``: the run's, grown by every growth stage started at or
        before it (what to build when resuming there); see ``RunConfig.stage_models``."""
        seg = self.segment_at(env_steps)
        return self.cfg.model if seg.stage is None else self.cfg.stage_models[seg.stage]

    def grow(self, seg: Segment) -> Optional[dict[str, Any]]:
        """The model keys a growth at the start of ``seg`` changes (``GROW_DEFAULTS`` under the stage's
        ``grow_model``), or None when it does not grow."""
        if seg.stage is None:
            return None
        st = self.cfg.curriculum.stages[seg.stage]
        return None if st.grow is None else {**GROW_DEFAULTS, **st.grow_model}

    def task_steps(self, env_steps: int, scope: str = "visit") -> int:
        """Steps the task (sequential) or stage (staged) trained now has trained: in this visit
        (``scope="visit"``) or over the whole run so far (``"total"``, earlier cycles included)."""
        seg = self.segment_at(env_steps)
        steps = min(env_steps, seg.end) - seg.start
        if scope == "total" and not self.staged:
            steps += sum(s.steps for s in self.segments[:seg.index] if s.labels == seg.labels)
        return steps

    def regularizer_active(self, env_steps: int, task_steps: Optional[int] = None) -> bool:
        """Whether the regulariser's penalty applies at ``env_steps`` (see ``Controller.regularizer_active``)."""
        seg = self.segment_at(env_steps)
        reg = self.settings[seg.index].regularizer
        if reg is None or seg.index == 0 or env_steps >= self.total_steps:
            return False
        if task_steps is None:
            task_steps = self.task_steps(env_steps, reg.min_task_steps_scope)
        return task_steps >= reg.min_task_steps

    def next_regularizer(self, index: int) -> Optional[RegularizerConfig]:
        """The regulariser of the first segment after ``index`` that has one (its snapshot settings)."""
        for s in self.settings[index + 1:]:
            if s.regularizer is not None:
                return s.regularizer
        return None

    def eval_steps(self, before: int, after: int) -> list[int]:
        """Steps ``s`` with ``before < s <= after`` at which an evaluation is due."""
        ev = self.cfg.curriculum.evaluation
        if not ev.enabled:
            return []
        out = set()
        if ev.at_start and before < 0 <= after:
            out.add(0)
        if ev.every_steps:
            first = max(1, before // ev.every_steps + 1)
            last = min(after, self.total_steps) // ev.every_steps
            out.update(k * ev.every_steps for k in range(first, last + 1))
        if ev.at_end and before < self.total_steps <= after:
            out.add(self.total_steps)
        return sorted(out)

    def events(self, before: int, after: int) -> list[Event]:
        """Events at steps ``s`` with ``before < s <= after``, sorted by step; at one step a
        :class:`TaskBoundary` comes before the :class:`StageStart`, which comes before the :class:`EvalDue`."""
        out: list[Event] = []
        for seg in self.segments:
            if before < seg.end <= after:
                nxt = self.segments[seg.index + 1].labels if seg.index + 1 < len(self.segments) else ()
                out.append(TaskBoundary(seg.end, seg.index, seg.labels, nxt, self.next_regularizer(seg.index)))
            if seg.stage is not None and before < seg.start <= after:
                out.append(StageStart(seg.start, seg.stage, seg.name, self.grow(seg), self.settings[seg.index]))
            if seg.rotate_every:
                first = max(seg.start, before + 1)
                k = -(-(first - seg.start) // seg.rotate_every)  # the first rotation step >= first
                for s in range(seg.start + max(1, k) * seg.rotate_every, min(after, seg.end - 1) + 1,
                               seg.rotate_every):
                    out.append(Rotate(s))
        out += [EvalDue(s) for s in self.eval_steps(before, after)]
        return sorted(out, key=lambda e: (e.at_step, _EVENT_RANK[type(e)]))

    def fingerprint(self) -> list[list[Any]]:
        """``[name, start, end]`` per segment: tells whether saved state belongs to this schedule."""
        return [[s.name, s.start, s.end] for s in self.segments]

    def mismatch(self, saved: Any) -> Optional[str]:
        """How the fingerprint ``saved`` (from a checkpoint) differs from this schedule; None if it does not.

        Names the first segment that differs, e.g. ``segment 1: Corridor-R2 steps 80,000-160,000 in the
        checkpoint, Corridor-R2 steps 80,000-240,000 in the config``, or the segment counts.
        """
        mine = self.fingerprint()
        try:
            theirs = [[str(x[0]), int(x[1]), int(x[2])] for x in saved]
        except (TypeError, ValueError, IndexError):
            return f"the checkpoint's schedule is not a list of [name, start, end] segments: {saved!r:.200}"
        if theirs == mine:
            return None

        def seg(x: list) -> str:
            return f"{x[0]} steps {x[1]:,}-{x[2]:,}"

        for i, (a, b) in enumerate(zip(theirs, mine)):
            if a != b:
                return f"segment {i}: {seg(a)} in the checkpoint, {seg(b)} in the config"
        return (f"{len(theirs)} segments ({theirs[-1][2] if theirs else 0:,} steps) in the checkpoint, "
                f"{len(mine)} ({self.total_steps:,} steps) in the config")
