"""The run configuration: one YAML file describes tasks, actors, learner, loss, optimiser, model and
curriculum. It is validated at load into the frozen dataclasses below; every field is documented in
its ``metadata["doc"]`` (``dpnet`` prints them in errors).

Step counts are environment steps (frames) summed over all actors. Task budgets and the total
budget are in these units.

A curriculum has one of two styles (see :class:`CurriculumConfig`):

- sequential (MiniHack, Sec. 4.4): the task list, put in order by ``curriculum.order``, is trained one
  task at a time for ``steps_per_task`` steps each (``tasks[i].steps`` overrides it), ``cycles`` times;
- staged (locomotion, Sec. 4 and Appendix B): ``curriculum.stages`` lists stages, each training a set
  of tasks in parallel with actor shares, with its own budget and settings, optionally growing the
  network into a DPNet at its start.
"""
from __future__ import annotations

import difflib
import functools
from dataclasses import dataclass, field
from typing import Any, Literal, Optional

from curricula.limits import (MAX_COUNT, MAX_ENVS_PER_ACTOR, MAX_EPISODE_STEPS, MAX_LR, MAX_REWARD, MAX_STEPS,
                              MAX_THREADS, MAX_TOTAL_STEPS, MAX_UNROLL_LENGTH, MAX_WEIGHT)
from curricula.ordering import order_tasks
from curricula.schema_learning import LearnerConfig, LossConfig, OptimizerConfig
from curricula.schema_regularizer import RegularizerConfig
from curricula.validate import RUN_NAME_DOC, RUN_NAME_PATTERN
from curricula.validate import setting as _f
from learner.models.config import DPNET_ARCHS, ModelConfig, parse_model_config
from learner.models.errors import ModelConfigError

ORDER_POLICIES = ("explicit", "by-type", "atomic-to-compositional", "compositional-to-atomic")

GROW_DEFAULTS: dict[str, Any] = {"span": 3, "shortcuts": True, "self_dilation": True,
                                 "backbone_gating": True, "branch_gating": True}
"""Keys of the grown ``model:`` block when a stage says ``grow: dpnet`` (its ``grow_model`` is merged
over these): the paper's locomotion DPNet, span N = 3 with all branches and gates (Sec. 4)."""


@dataclass(frozen=True)
class TaskConfig:
    """One task of the task set."""

    id: str = field(metadata={"doc": "environment id, e.g. MiniHack-Room-Random-5x5-v0 or dpnet/Go1-Flat-v0"})
    name: Optional[str] = _f(None, "short name used in metrics (default: the id without its prefix and -v0)")
    type: str = _f("default", "task type (room, corridor, hide-and-seek, walking, parkour) for ordering")
    direct_reward: Optional[float] = _f(None, "reward of this task trained alone (for reward-based ordering)",
                                        min=-MAX_REWARD, max=MAX_REWARD)
    env_kwargs: dict[str, Any] = _f(doc="keyword arguments for this task's environment (override env.env_kwargs)",
                                    factory=dict)
    max_episode_steps: Optional[int] = _f(None, "time limit (truncation) for this task", min=1,
                                          max=MAX_EPISODE_STEPS)
    steps: Optional[int] = _f(None, "sequential curricula: steps of each visit of this task (default: "
                                    "curriculum.steps_per_task); not used with stages", min=1, max=MAX_STEPS)

    @property
    def label(self) -> str:
        """The name used in metrics."""
        if self.name:
            return self.name
        short = self.id.split("/")[-1]
        for prefix in ("MiniHack-",):
            short = short.removeprefix(prefix)
        return short.removesuffix("-v0")


@dataclass(frozen=True)
class EnvConfig:
    """Settings shared by all tasks."""

    observation: str = _f("glyph-crop", "observation preset: glyph-crop (9x9 glyph ids), glyph-map (21x79 "
                                        "map + 9x9 crop + blstats in one int16 vector), pixel84 (3x84x84 "
                                        "pixels) or proprio-scandots (quadruped)")
    env_kwargs: dict[str, Any] = _f(doc="keyword arguments for every environment (reward_win, penalty_step, ...)",
                                    factory=dict)
    max_episode_steps: Optional[int] = _f(None, "time limit (truncation) for every task", min=1,
                                          max=MAX_EPISODE_STEPS)
    exploration_bonus: float = _f(0.0, "MiniHack glyph presets: training reward per map cell the hero sees for "
                                       "the first time in an episode (0: none); returns and evaluations report "
                                       "the task's own reward", min=0.0, max=1.0)
    exploration_stop: Literal["never", "goal_seen"] = _f(
        "never", "when an episode's exploration bonus ends: never, or goal_seen (once the down staircase, the "
                 "navigation tasks' goal, is on the map, so exploring cannot outbid the goal)")


@dataclass(frozen=True)
class ActorsConfig:
    """Actor processes."""

    count: int = _f(2, "number of actor processes `dpnet run` starts", min=0, max=MAX_COUNT)
    envs_per_actor: int = _f(16, "environments stepped in lockstep per actor", min=1, max=MAX_ENVS_PER_ACTOR)
    unroll_length: int = _f(20, "steps T per unroll (each unroll carries T+1 observations)", min=1,
                            max=MAX_UNROLL_LENGTH)
    threads: int = _f(1, "torch threads per actor process (`dpnet run` starts its actors with it)", min=1,
                      max=MAX_THREADS)
    wait_for_new_params: bool = _f(False, "start each unroll only once the learner has published parameters "
                                          "newer than those of the actor's previous unroll (while it holds "
                                          "that unroll for its next batch: the ones after), or re-published "
                                          "the same ones lacking this actor's unroll, or after "
                                          "param_wait_s: near on-policy batches for PPO epochs. Off: IMPALA's "
                                          "free-running actors")
    param_wait_s: float = _f(10.0, "wait_for_new_params: the longest wait for newer parameters [s]", min=0.0,
                             max=3600.0)
    lead_unrolls: int = _f(0, "wait_for_new_params: unrolls an actor may have untrained at the learner when it "
                              "starts the next. 0: each unroll made by the weights it is trained with; 1: the "
                              "actor collects on the weights it holds while the learner runs its epochs on the "
                              "batch before (overlapped, one version of policy lag)", min=0, max=8)
    restart_limit: int = _f(100, "how often the supervisor restarts a dying actor before giving up", min=0,
                            max=1_000_000)
    park_tasks: Optional[int] = _f(
        None, "training tasks each actor keeps alive (environments, episodes in progress, terrain-curriculum "
              "levels) when it is moved to another task, so a task it returns to resumes where it stopped; "
              "null: as many as the largest rotating stage has tasks (rotate_every_steps), 0 without one. 0: "
              "rebuild a task's environments at every move", min=0, max=MAX_COUNT)


# -- curriculum ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SmoothnessConfig:
    """The action-smoothness reward of progressive training (Sec. 3.3, eqs. 5-6):
    ``r += w * r_smooth`` with ``r_smooth = -sum_k (a_t - 2 a_{t-1} + a_{t-2})^2`` (actors/smoothness.py).

    ``w`` is ``weight`` (alpha_smooth) on atomic stages and ``epsilon * weight`` on compositional stages;
    a stage's ``smoothness_weight`` overrides both. A sequential curriculum uses ``weight`` throughout.
    """

    weight: float = _f(0.0, "alpha_smooth: per-step weight of the smoothness reward on atomic stages "
                            "(MiniHack: 0, Sec. 4)", min=0.0, max=MAX_WEIGHT)
    epsilon: float = _f(1.0, "epsilon of eq. 6: compositional stages use epsilon * weight", min=0.0, max=1.0)


OVERDUE_POLICIES = ("wait", "close")


@dataclass(frozen=True)
class EvaluationConfig:
    """Periodic evaluation of every task (Appendix D: all tasks every 1e5 steps). Evaluation episodes are
    run by ``actors`` actors (the others keep training) and reported apart from training episodes."""

    episodes: int = field(metadata={"doc": "episodes per task per evaluation (M; 0: no evaluation)", "min": 0,
                                    "max": MAX_COUNT})
    every_steps: Optional[int] = _f(None, "evaluate every N environment steps (null: only at start and end)",
                                    min=1, max=MAX_STEPS)
    actors: int = _f(1, "actors that run evaluation episodes during an evaluation (at least one actor keeps "
                        "training when there are two or more; after the budget is spent all evaluate)", min=1,
                    max=MAX_COUNT)
    greedy: bool = _f(False, "act greedily (argmax) in evaluation episodes instead of sampling")
    at_start: bool = _f(True, "evaluate at step 0 (the untrained policy; forward transfer needs it)")
    at_end: bool = _f(True, "evaluate when the budget is spent (the final rewards of eq. 7)")
    final_episodes: int = _f(20, "episodes per task (per mode) of the final round at the end of the budget "
                                 "(the final rewards; other rounds run `episodes`)", min=1, max=MAX_COUNT)
    both_modes: bool = _f(True, "also run as many episodes in the other mode (greedy when `greedy` is false, "
                                "else sampled), logged beside the primary mode's")
    tasks_per_actor: Optional[int] = _f(None, "tasks an evaluating actor runs at once, their environments stepped "
                                              "together in one batched policy forward (null: its whole share of "
                                              "the round's tasks; 1: one task after another)", min=1,
                                        max=MAX_COUNT)
    actor_timeout_s: float = _f(60.0, "an evaluator silent this long loses its job to another actor for the "
                                      "round; one no actor can run closes incomplete [s]", min=0.1, max=86400.0)
    overdue: str = _f("wait", "when the next evaluation is due before the open round has its episodes: "
                              "`wait` (training pauses, every actor evaluates until the open round completes, "
                              "then the due round opens) or `close` (the open round closes incomplete)",
                      choices=OVERDUE_POLICIES)

    def validate(self) -> None:
        """Cross-field checks."""
        if self.episodes == 0 and self != EvaluationConfig(0):
            raise ValueError("episodes: 0 means no evaluation; set episodes >= 1 to use these settings")

    @property
    def enabled(self) -> bool:
        """Whether the run evaluates at all."""
        return self.episodes > 0


@dataclass(frozen=True)
class StageTaskConfig:
    """One task of a stage and its share of the training actors."""

    task: str = field(metadata={"doc": "label of a task of the top-level tasks list"})
    share: float = _f(1.0, "relative share of the stage's training actors (> 0; normalised over the stage)",
                      min=0.0, max=MAX_WEIGHT)

    def validate(self) -> None:
        """Cross-field checks."""
        if not self.share > 0:
            raise ValueError(f"share: expected a value > 0, got {self.share!r}")


@dataclass(frozen=True)
class StageConfig:
    """One stage of a staged curriculum: its tasks train in parallel for ``steps`` steps."""

    name: str = field(metadata={"doc": "stage name (unique; used in metrics)"})
    steps: int = field(metadata={"doc": "environment steps of this stage", "min": 1, "max": MAX_STEPS})
    tasks: tuple[StageTaskConfig, ...] = field(metadata={"doc": "the stage's tasks: [{task: LABEL, share: S}, ...]"})
    role: Literal["atomic", "compositional"] = _f(
        "atomic", "atomic: smoothness weight curriculum.smoothness.weight (eq. 5); compositional: "
                  "epsilon * weight (eq. 6)")
    smoothness_weight: Optional[float] = _f(None, "explicit smoothness weight for this stage (overrides role)",
                                            min=0.0, max=MAX_WEIGHT)
    regularize: Optional[bool] = _f(None, "train with the regulariser (this stage's block, else "
                                          "curriculum.regularizer); null: on iff this stage has a block")
    regularizer: RegularizerConfig = _f(doc="this stage's regulariser settings (kind: ewc)",
                                        factory=lambda: RegularizerConfig("none"))
    weight_decay: Optional[float] = _f(None, "weight decay in this stage (null: optimizer.weight_decay)", min=0.0,
                                       max=MAX_LR)
    lr: Optional[float] = _f(None, "learning rate in this stage (null: optimizer.lr)", min=0.0, max=MAX_LR)
    grow: Optional[Literal["dpnet"]] = _f(None, "dpnet: add the auxiliary branches at this stage's start")
    rotate_every_steps: Optional[int] = _f(
        None, "with fewer training actors than tasks: every N steps the actors move on to other tasks, each "
              "task's actor-turns following its share (smooth weighted round-robin; equal shares: round-robin "
              "in the stage's order), so all tasks train over the stage, each its share of the time "
              "(multi-task training on few actors); null: the largest shares keep the actors",
        min=1, max=MAX_STEPS)
    grow_model: dict[str, Any] = _f(doc="branch keys of the grown model block, merged over GROW_DEFAULTS and "
                                        "model: (validated at load, see RunConfig.stage_models)", factory=dict)

    def validate(self) -> None:
        """Cross-field checks."""
        if not self.tasks:
            raise ValueError("tasks: a stage needs at least one task")
        labels = [t.task for t in self.tasks]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"tasks: a task may appear once per stage, repeated: {dup}")
        if self.regularize is False and self.regularizer.enabled:
            raise ValueError("regularize: false contradicts this stage's regularizer block (remove one)")
        if self.grow_model and self.grow is None:
            raise ValueError("grow_model: given without grow: dpnet")

    @property
    def shares(self) -> dict[str, float]:
        """Task label -> normalised share (sums to 1), in the stage's task order."""
        total = sum(t.share for t in self.tasks)
        return {t.task: t.share / total for t in self.tasks}

    @property
    def uses_regularizer(self) -> bool:
        """Whether this stage trains with the regulariser."""
        return bool(self.regularize) or (self.regularize is None and self.regularizer.enabled)


@dataclass(frozen=True)
class CurriculumConfig:
    """How tasks are sequenced (a single task is a curriculum of one).

    Without ``stages`` (sequential, MiniHack): ``order``, ``type_order``, ``interleave``,
    ``steps_per_task`` and ``cycles`` define the sequence; ``regularizer`` applies to every task.
    With ``stages`` (locomotion): each stage sets its budget, tasks and settings; the sequential keys must
    keep their defaults, and ``regularizer`` holds the settings of stages that say ``regularize: true``.
    """

    order: str = _f("explicit", "task order: " + ", ".join(ORDER_POLICIES), choices=ORDER_POLICIES)
    steps_per_task: int = _f(1_000_000, "environment steps per task per cycle", min=1, max=MAX_STEPS)
    cycles: int = _f(1, "how many times the task sequence is iterated", min=1, max=MAX_COUNT)
    type_order: tuple[str, ...] = _f((), "order: by-type: the order of the task types (default: first seen)")
    interleave: Literal["zipper", "spread"] = _f(
        "zipper", "reward-based orders: how the types are interleaved (curricula.ordering)")
    stages: tuple[StageConfig, ...] = _f((), "staged curriculum: the stages in order (empty: sequential)")
    regularizer: RegularizerConfig = _f(doc="the continual-learning regulariser (default: none)",
                                        factory=lambda: RegularizerConfig("none"))
    smoothness: SmoothnessConfig = _f(doc="the action-smoothness reward", factory=SmoothnessConfig)
    evaluation: EvaluationConfig = _f(doc="periodic evaluation of every task (default: none)",
                                      factory=lambda: EvaluationConfig(0))

    def validate(self) -> None:
        """Cross-field checks that need only the curriculum block."""
        if self.type_order and self.order != "by-type":
            raise ValueError(f"type_order: only used with order: by-type, not {self.order!r}")
        if not self.stages:
            return
        defaults = CurriculumConfig.__dataclass_fields__
        for key, why in (("order", "the stage list is the order"), ("steps_per_task", "each stage has steps"),
                         ("cycles", "stages are not repeated")):
            if getattr(self, key) != defaults[key].default:
                raise ValueError(f"{key}: not used with stages ({why}); remove it or the stages")
        names = [s.name for s in self.stages]
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise ValueError(f"stages: stage names must be unique, repeated: {dup}")
        if self.stages[0].grow is not None:
            raise ValueError(f"stages: the first stage ({self.stages[0].name!r}) cannot grow the network; "
                             "write the grown network in model: instead")
        for i, s in enumerate(self.stages):
            if s.regularize and not s.regularizer.enabled and not self.regularizer.enabled:
                raise ValueError(f"stages: stage {i} ({s.name!r}) has regularize: true but neither it nor "
                                 "curriculum.regularizer has a regularizer block")

    @property
    def staged(self) -> bool:
        """Whether this is a staged curriculum."""
        return bool(self.stages)


@dataclass(frozen=True)
class RunConfig:
    """A whole run."""

    name: str = _f("run", "run name: the run directory is RUNS_ROOT/<name>-<time>-<id>; a name that is not "
                          "a safe directory name is refused, not rewritten", pattern=RUN_NAME_PATTERN,
                   pattern_doc=RUN_NAME_DOC)
    seed: int = _f(1, "base random seed (actors derive theirs from it)", min=0, max=2**32 - 1)
    tasks: tuple[TaskConfig, ...] = _f(doc="the task set (at least one task)", factory=tuple)
    env: EnvConfig = _f(doc="settings shared by all tasks", factory=EnvConfig)
    actors: ActorsConfig = _f(doc="actor processes", factory=ActorsConfig)
    learner: LearnerConfig = _f(doc="learner process", factory=LearnerConfig)
    loss: LossConfig = _f(doc="IMPALA / V-trace loss", factory=LossConfig)
    optimizer: OptimizerConfig = _f(doc="optimiser", factory=OptimizerConfig)
    model: ModelConfig = _f(doc="model block, see learner.models.parse_model_config",
                            factory=lambda: parse_model_config({"arch": "cnn"}))
    curriculum: CurriculumConfig = _f(doc="task sequencing", factory=CurriculumConfig)

    def validate(self) -> None:
        """Cross-field checks.

        Problems inside the curriculum that need the task list are reported on the key ``curriculum``
        with the rest of their key path at the start of the message (``curriculum: stages[1].tasks[0].task:
        unknown task ...``).
        """
        if not self.tasks:
            raise ValueError("tasks: at least one task is required")
        if self.total_steps > MAX_TOTAL_STEPS:
            raise ValueError(f"curriculum: the run's budget of {self.total_steps:,} steps exceeds {MAX_TOTAL_STEPS:,}")
        labels = [t.label for t in self.tasks]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"tasks: task names must be unique, repeated: {dup}")
        if self.model.recurrent and self.learner.minibatch_unit == "steps" and self.learner.minibatches > 1:
            raise ValueError("learner.minibatch_unit: steps minibatches cut the sequences a recurrent core "
                             "(model.core) re-runs from each column's initial state; use minibatch_unit: columns")
        if self.learner.minibatch_unit == "columns" and self.learner.minibatches > self.learner.batch_size:
            raise ValueError(f"learner: minibatches ({self.learner.minibatches}) must not exceed batch_size "
                             f"({self.learner.batch_size}) with minibatch_unit: columns")
        if self.actors.lead_unrolls and not self.actors.wait_for_new_params:
            raise ValueError(f"actors: lead_unrolls ({self.actors.lead_unrolls}) needs wait_for_new_params: true "
                             "(free-running actors have no lead to bound)")
        if self.actors.lead_unrolls > self.learner.max_policy_lag:
            raise ValueError(f"actors: lead_unrolls ({self.actors.lead_unrolls}) exceeds learner.max_policy_lag "
                             f"({self.learner.max_policy_lag}): the learner would drop the unrolls made ahead")
        if self.env.exploration_bonus and self.env.observation not in ("glyph-crop", "glyph-map"):
            raise ValueError(f"env: exploration_bonus ({self.env.exploration_bonus}) counts glyph-map cells, so it "
                             f"needs observation glyph-crop or glyph-map, got {self.env.observation!r}")
        cur = self.curriculum
        self.stage_models  # noqa: B018  every grown model block is valid (errors name its key path)
        if not cur.staged:
            try:
                order_tasks(cur.order, [(t.label, t.type, t.direct_reward) for t in self.tasks],
                            type_order=cur.type_order or None, interleave=cur.interleave)
            except ValueError as exc:
                raise ValueError(f"curriculum: order {cur.order!r}: {exc}") from None
            return
        for i, t in enumerate(self.tasks):
            if t.steps is not None:
                raise ValueError(f"tasks: tasks[{i}].steps: not used with curriculum.stages (each stage has steps)")
        trained: set[str] = set()
        for i, stage in enumerate(cur.stages):
            for j, st in enumerate(stage.tasks):
                if st.task not in labels:
                    lower = {x.lower(): x for x in labels}
                    near = difflib.get_close_matches(st.task.lower(), list(lower), n=1)
                    hint = f" (did you mean {lower[near[0]]!r}?)" if near else ""
                    raise ValueError(f"curriculum: stages[{i}].tasks[{j}].task: unknown task {st.task!r}{hint}; "
                                     f"tasks are {labels}")
                trained.add(st.task)
        idle = [x for x in labels if x not in trained]
        if idle:
            raise ValueError(f"curriculum: stages: tasks {idle} are not trained by any stage "
                             "(remove them from tasks or add them to a stage)")

    @functools.cached_property
    def stage_models(self) -> tuple[ModelConfig, ...]:
        """The model block in force during each stage: ``model:``, with the branch keys of every
        ``grow: dpnet`` stage up to and including it merged over it (``GROW_DEFAULTS``, then the stage's
        ``grow_model``). Empty for a sequential curriculum. Computed (and so validated) at load.

        Raises:
            ModelConfigError: naming ``curriculum.stages[i].grow_model`` (and the key) when a growth
                stage's block is invalid or the model is no DPNet.
        """
        out, model = [], self.model
        for i, stage in enumerate(self.curriculum.stages):
            if stage.grow is not None and model.arch not in DPNET_ARCHS:
                raise ModelConfigError(f"curriculum.stages[{i}].grow: {stage.grow} needs a DPNet model "
                                       f"(model.arch {' or '.join(DPNET_ARCHS)}), got arch {model.arch!r}")
            if stage.grow is not None:
                model = model.grown({**GROW_DEFAULTS, **stage.grow_model}, f"curriculum.stages[{i}].grow_model")
            out.append(model)
        return tuple(out)

    @property
    def total_steps(self) -> int:
        """The run's budget in environment steps."""
        cur = self.curriculum
        if cur.staged:
            return sum(s.steps for s in cur.stages)
        return sum(t.steps or cur.steps_per_task for t in self.tasks) * cur.cycles
