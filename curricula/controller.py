"""The curriculum controller, driven by the learner's env-step count.

The schedule is a list of :class:`Segment` s, stretches of steps with one fixed set of tasks:

- sequential curricula (MiniHack): one segment per task visit, the ordered task list repeated
  ``cycles`` times, each visit ``steps_per_task`` steps (or the task's own ``steps``);
- staged curricula (locomotion): one segment per stage, its tasks trained in parallel by shares of the
  actors.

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
3. for every finished evaluation episode: ``record_eval(task, return, success)``; when it returns True
   the set of tasks still being evaluated changed: re-send ``assign(...)``;
4. each update: ``regularizer_active(env_steps)`` says whether to add the EWC penalty;
5. the run is over when ``finished(env_steps)``: the budget is spent and the final evaluation done;
   ``history`` and ``task_schedule()`` then go to :func:`curricula.results.write_results`.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence, Union

from curricula.ordering import order_tasks
from curricula.schema import GROW_DEFAULTS, RegularizerConfig, RunConfig, TaskConfig

STATE_FORMAT_VERSION = 1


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
    grow: Optional[dict[str, Any]]  # the grown model block (for grow_dpnet) or None
    settings: StageSettings


@dataclass(frozen=True)
class EvalDue:
    """An evaluation of every task is due at ``at_step``."""

    at_step: int


Event = Union[TaskBoundary, StageStart, EvalDue]
_EVENT_RANK = {TaskBoundary: 0, StageStart: 1, EvalDue: 2}  # same step: snapshot, then grow, then evaluate


@dataclass(frozen=True)
class Assignment:
    """What one actor should run now."""

    task: str
    mode: str  # "train" or "eval"
    smoothness_weight: float = 0.0
    greedy: bool = False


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


class Controller:
    """The curriculum of one run: schedule, settings, events, actor assignment and evaluation."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        cur = cfg.curriculum
        self.by_label: dict[str, TaskConfig] = {t.label: t for t in cfg.tasks}
        self.staged = cur.staged
        segments: list[Segment] = []
        start = 0
        if self.staged:
            for i, stage in enumerate(cur.stages):
                segments.append(Segment(i, stage.name, start, start + stage.steps, 0,
                                        tuple(stage.shares.items()), i))
                start += stage.steps
            seen: list[str] = []
            for seg in segments:
                seen += [x for x in seg.labels if x not in seen]
            self.order: list[TaskConfig] = [self.by_label[x] for x in seen]
            self.sequence: list[TaskConfig] = []  # sequential curricula only
            self.steps_per_task: Optional[int] = None
        else:
            names = order_tasks(cur.order, [(t.label, t.type, t.direct_reward) for t in cfg.tasks],
                                type_order=cur.type_order or None, interleave=cur.interleave)
            self.order = [self.by_label[name] for name in names]
            self.sequence = self.order * cur.cycles
            self.steps_per_task = cur.steps_per_task
            for k, task in enumerate(self.sequence):
                steps = task.steps or cur.steps_per_task
                segments.append(Segment(k, task.label, start, start + steps, k // len(self.order),
                                        ((task.label, 1.0),), None))
                start += steps
        self.segments: tuple[Segment, ...] = tuple(segments)
        self._ends = [s.end for s in self.segments]
        self.total_steps: int = self.segments[-1].end
        self._settings = [self._make_settings(s) for s in self.segments]
        self.evaluation = cur.evaluation if cur.evaluation.enabled else None
        self.history: list[dict[str, Any]] = []
        self._round: Optional[dict[str, Any]] = None
        self._last_eval_step: Optional[int] = None

    # -- schedule ----------------------------------------------------------------------------------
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

    def active_tasks(self, env_steps: int) -> frozenset:
        """Labels of the tasks trained at ``env_steps`` (whose training unrolls the learner accepts)."""
        return frozenset(self.segment_at(env_steps).labels)

    def task_schedule(self) -> dict[str, list[tuple[int, int]]]:
        """Task label -> the ``(start, end)`` step ranges in which it is trained, in schedule order."""
        out: dict[str, list[tuple[int, int]]] = {t.label: [] for t in self.cfg.tasks}
        for seg in self.segments:
            for label in seg.labels:
                out[label].append((seg.start, seg.end))
        return out

    def progress(self, env_steps: int) -> float:
        """Fraction of the whole budget done."""
        return min(1.0, env_steps / self.total_steps)

    # -- settings ----------------------------------------------------------------------------------
    def _make_settings(self, seg: Segment) -> StageSettings:
        cur, opt = self.cfg.curriculum, self.cfg.optimizer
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

    def stage_settings(self, env_steps: int) -> StageSettings:
        """Smoothness weight, regulariser (or None), weight decay and learning rate at ``env_steps``."""
        return self._settings[self.segment_at(env_steps).index]

    def model_config(self, env_steps: int) -> dict[str, Any]:
        """The ``model:`` block in force at ``env_steps``: the run's, merged with the grow block of every
        growth stage started at or before it (what to build when resuming there)."""
        model = dict(self.cfg.model)
        for seg in self.segments:
            if seg.stage is not None and seg.start <= env_steps:
                grow = self._grow(seg)
                if grow is not None:
                    model.update(grow)
        return model

    def _grow(self, seg: Segment) -> Optional[dict[str, Any]]:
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
        """Whether the regulariser's penalty applies at ``env_steps``.

        True when the current segment has a regulariser, at least one snapshot exists (this is not the
        first segment) and the task trained now has trained ``min_task_steps`` steps, counted by
        ``min_task_steps_scope`` (see :class:`curricula.schema.RegularizerConfig`); ``task_steps``
        overrides that count.
        """
        seg = self.segment_at(env_steps)
        reg = self._settings[seg.index].regularizer
        if reg is None or seg.index == 0 or env_steps >= self.total_steps:
            return False
        if task_steps is None:
            task_steps = self.task_steps(env_steps, reg.min_task_steps_scope)
        return task_steps >= reg.min_task_steps

    # -- events ------------------------------------------------------------------------------------
    def _next_regularizer(self, index: int) -> Optional[RegularizerConfig]:
        for s in self._settings[index + 1:]:
            if s.regularizer is not None:
                return s.regularizer
        return None

    def eval_steps(self, before: int, after: int) -> list[int]:
        """Steps ``s`` with ``before < s <= after`` at which an evaluation is due."""
        ev = self.evaluation
        if ev is None:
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
        """Events at steps ``s`` with ``before < s <= after`` (use ``before=-1`` to include step 0).

        Sorted by step; at one step a :class:`TaskBoundary` comes before the :class:`StageStart` (the
        snapshot is of the network before growth), which comes before the :class:`EvalDue`. A jump over
        several boundaries returns all of them. Pure: no state changes (see :meth:`advance`).
        """
        out: list[Event] = []
        for seg in self.segments:
            if before < seg.end <= after:
                nxt = self.segments[seg.index + 1].labels if seg.index + 1 < len(self.segments) else ()
                out.append(TaskBoundary(seg.end, seg.index, seg.labels, nxt, self._next_regularizer(seg.index)))
            if seg.stage is not None and before < seg.start <= after:
                out.append(StageStart(seg.start, seg.stage, seg.name, self._grow(seg), self._settings[seg.index]))
        out += [EvalDue(s) for s in self.eval_steps(before, after)]
        return sorted(out, key=lambda e: (e.at_step, _EVENT_RANK[type(e)]))

    def boundaries(self, before: int, after: int) -> list[TaskBoundary]:
        """Task boundaries crossed when the step count moves from ``before`` to ``after``."""
        return [e for e in self.events(before, after) if isinstance(e, TaskBoundary)]

    def advance(self, before: int, after: int) -> list[Event]:
        """:meth:`events`, and open an evaluation round for the last :class:`EvalDue` among them.

        An evaluation still open when a new one is due is closed with the episodes it has (its history
        entry says ``"complete": false``); due evaluations skipped by a jump over several are recorded
        with no tasks.
        """
        events = self.events(before, after)
        dues = [e.at_step for e in events if isinstance(e, EvalDue)]
        for step in dues[:-1]:
            self.begin_eval(step)
        if dues:
            self.begin_eval(dues[-1])
        return events

    # -- evaluation --------------------------------------------------------------------------------
    def begin_eval(self, at_step: int) -> None:
        """Open the evaluation round of ``at_step`` (closing any open one)."""
        if self._round is not None:
            self._close_round()
        labels = [t.label for t in self.cfg.tasks]
        self._round = {"step": int(at_step), "returns": {x: [] for x in labels}, "success": {x: [] for x in labels}}
        self._last_eval_step = int(at_step)

    @property
    def eval_round_step(self) -> Optional[int]:
        """The step of the open evaluation round (it identifies the round's episodes), or None."""
        return None if self._round is None else int(self._round["step"])

    def eval_pending(self) -> bool:
        """Whether an evaluation round is open."""
        return self._round is not None

    def pending_eval_tasks(self) -> list[str]:
        """Tasks of the open round that still need episodes, in task-list order."""
        if self._round is None or self.evaluation is None:
            return []
        m = self.evaluation.episodes
        return [x for x, r in self._round["returns"].items() if len(r) < m]

    def record_eval(self, task: str, episode_return: float, success: Optional[bool] = None) -> bool:
        """Count one finished evaluation episode; True when the set of pending tasks changed.

        Episodes beyond ``episodes`` per task, of unknown tasks, or with no round open are ignored. The
        round closes (into ``history``) when every task has its episodes.
        """
        if self._round is None or self.evaluation is None or task not in self._round["returns"]:
            return False
        returns = self._round["returns"][task]
        if len(returns) >= self.evaluation.episodes:
            return False
        returns.append(float(episode_return))
        if success is not None:
            self._round["success"][task].append(bool(success))
        if len(returns) < self.evaluation.episodes:
            return False
        if not self.pending_eval_tasks():
            self._close_round()
        return True

    def _close_round(self) -> None:
        rnd, m = self._round, self.evaluation.episodes if self.evaluation else 0
        assert rnd is not None
        rets = rnd["returns"]
        self.history.append({
            "step": rnd["step"],
            "tasks": {x: sum(r) / len(r) for x, r in rets.items() if r},
            "success": {x: sum(s) / len(s) for x, s in rnd["success"].items() if s},
            "episodes": {x: len(r) for x, r in rets.items()},
            "complete": all(len(r) >= m for r in rets.values()),
        })
        self._round = None

    def finished(self, env_steps: int) -> bool:
        """The budget is spent and the final evaluation (if configured) is done."""
        if env_steps < self.total_steps or self._round is not None:
            return False
        ev = self.evaluation
        if ev is None or not ev.at_end:
            return True
        return self._last_eval_step is not None and self._last_eval_step >= self.total_steps

    # -- actors ------------------------------------------------------------------------------------
    def assign(self, env_steps: int, actor_names: Sequence[str],
               current: Optional[Mapping[str, Assignment]] = None) -> dict[str, Assignment]:
        """What every actor should run at ``env_steps``.

        While an evaluation round is open, ``evaluation.actors`` actors evaluate (all of them once the
        budget is spent; otherwise at least one actor keeps training when there are two or more), spread
        over the tasks that still need episodes. The other actors train: the segment's shares become
        actor counts by :func:`apportion`. Without ``current`` the assignment is a function of the
        sorted actor list alone: evaluators are the first names, then each task takes a contiguous block
        of names in the segment's task order. With ``current`` (the previous assignment), actors keep
        their mode and task where the new counts allow, and only the surplus moves, so an actor joining
        or leaving moves as few others as possible; the result is still deterministic.
        """
        names = sorted(set(actor_names))
        if not names:
            return {}
        prev = dict(current or {})
        settings = self.stage_settings(env_steps)
        done = env_steps >= self.total_steps
        out: dict[str, Assignment] = {}
        train = names
        pending = self.pending_eval_tasks()
        if pending and self.evaluation is not None:
            n = len(names)
            n_eval = n if done else (min(self.evaluation.actors, n - 1) if n > 1 else 1)
            was_eval = [a for a in names if a in prev and prev[a].mode == "eval"]
            evaluators = sorted((was_eval + [a for a in names if a not in was_eval])[:n_eval])
            load = {x: 0 for x in pending}
            cap = math.ceil(n_eval / len(pending))
            free = []
            for a in evaluators:
                p = prev.get(a)
                if p is not None and p.mode == "eval" and p.task in load and load[p.task] < cap:
                    load[p.task] += 1
                    out[a] = Assignment(p.task, "eval", 0.0, self.evaluation.greedy)
                else:
                    free.append(a)
            for a in free:
                task = min(pending, key=lambda x: (load[x], pending.index(x)))
                load[task] += 1
                out[a] = Assignment(task, "eval", 0.0, self.evaluation.greedy)
            train = [a for a in names if a not in out]
        seg = self.segment_at(env_steps)
        labels = list(seg.labels)
        quota = dict(zip(labels, apportion([s for _, s in seg.shares], len(train))))
        rest = []
        for a in train:
            p = prev.get(a)
            if p is not None and p.mode == "train" and quota.get(p.task, 0) > 0:
                quota[p.task] -= 1
                out[a] = Assignment(p.task, "train", settings.smoothness_weight)
            else:
                rest.append(a)
        fill = [x for x in labels for _ in range(quota[x])]
        for a, task in zip(rest, fill):
            out[a] = Assignment(task, "train", settings.smoothness_weight)
        return {a: out[a] for a in names if a in out}

    # -- status and persistence --------------------------------------------------------------------
    def describe(self, env_steps: int) -> dict[str, Any]:
        """Status fields for metrics and `dpnet status`."""
        pos = self.position(env_steps)
        seg = self.segments[pos.index]
        out = {"curriculum/task_index": pos.index, "curriculum/cycle": pos.cycle, "curriculum/task": pos.task.label,
               "curriculum/progress": self.progress(env_steps),
               "curriculum/task_progress": min(1.0, pos.task_steps / seg.steps),
               "curriculum/smoothness_weight": self._settings[pos.index].smoothness_weight,
               "curriculum/regularizer_active": int(self.regularizer_active(env_steps)),
               "curriculum/eval_pending": int(self.eval_pending())}
        if self.staged:
            out["curriculum/stage"] = seg.name
            out["curriculum/stage_index"] = pos.index
        return out

    def _fingerprint(self) -> list[list[Any]]:
        return [[s.name, s.start, s.end] for s in self.segments]

    def state_dict(self) -> dict[str, Any]:
        """The evaluation bookkeeping as plain data (lists, dicts, numbers, strings)."""
        rnd = self._round
        return {
            "format_version": STATE_FORMAT_VERSION,
            "schedule": self._fingerprint(),
            "round": None if rnd is None else {"step": rnd["step"],
                                               "returns": {k: list(v) for k, v in rnd["returns"].items()},
                                               "success": {k: list(v) for k, v in rnd["success"].items()}},
            "history": [dict(h, tasks=dict(h["tasks"]), success=dict(h["success"]), episodes=dict(h["episodes"]))
                        for h in self.history],
            "last_eval_step": self._last_eval_step,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict` output. Raises ValueError if it was saved for another schedule."""
        if state.get("format_version") != STATE_FORMAT_VERSION:
            raise ValueError(f"controller state format_version {state.get('format_version')!r} "
                             f"is not {STATE_FORMAT_VERSION}")
        if [list(x) for x in state["schedule"]] != self._fingerprint():
            raise ValueError("controller state was saved for a different curriculum schedule")
        rnd = state["round"]
        self._round = None if rnd is None else {
            "step": int(rnd["step"]), "returns": {k: [float(x) for x in v] for k, v in rnd["returns"].items()},
            "success": {k: [bool(x) for x in v] for k, v in rnd["success"].items()}}
        self.history = [dict(h, tasks=dict(h["tasks"]), success=dict(h["success"]), episodes=dict(h["episodes"]))
                        for h in state["history"]]
        self._last_eval_step = state["last_eval_step"]
