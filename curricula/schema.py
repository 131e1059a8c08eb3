"""The run configuration: one YAML file describes tasks, actors, learner, loss, optimiser, model and
curriculum. It is validated at load into the frozen dataclasses below; every field is documented in
its ``metadata["doc"]`` (``dpnet`` prints them in errors).

Step counts are environment steps (frames) summed over all actors. Task budgets and the total
budget are in these units.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Optional

from learner.losses import LossConfig

ORDER_POLICIES = ("explicit", "by-type", "atomic-to-compositional", "compositional-to-atomic")


def _f(default: Any = None, doc: str = "", factory: Any = None, **meta: Any) -> Any:
    meta["doc"] = doc
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class TaskConfig:
    """One task of the task set."""

    id: str = field(metadata={"doc": "environment id, e.g. MiniHack-Room-Random-5x5-v0 or dpnet/Go1-Flat-v0"})
    name: Optional[str] = _f(None, "short name used in metrics (default: the id without its prefix and -v0)")
    type: str = _f("default", "task type (room, corridor, hide-and-seek, walking, parkour) for ordering")
    direct_reward: Optional[float] = _f(None, "reward of this task trained alone (for reward-based ordering)")
    env_kwargs: dict[str, Any] = _f(doc="keyword arguments for this task's environment (override env.env_kwargs)",
                                    factory=dict)
    max_episode_steps: Optional[int] = _f(None, "time limit (truncation) for this task", min=1)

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

    observation: str = _f("glyph-crop", "observation preset: glyph-crop (9x9 glyph ids) or pixel84 (3x84x84 pixels)")
    env_kwargs: dict[str, Any] = _f(doc="keyword arguments for every environment (reward_win, penalty_step, ...)",
                                    factory=dict)
    max_episode_steps: Optional[int] = _f(None, "time limit (truncation) for every task", min=1)


@dataclass(frozen=True)
class ActorsConfig:
    """Actor processes."""

    count: int = _f(2, "number of actor processes `dpnet run` starts", min=0)
    envs_per_actor: int = _f(16, "environments stepped in lockstep per actor", min=1)
    unroll_length: int = _f(20, "steps T per unroll (each unroll carries T+1 observations)", min=1)
    threads: int = _f(1, "torch threads per actor process", min=1)
    heartbeat_s: float = _f(1.0, "heartbeat interval on the control channel", min=0.05)
    restart_limit: int = _f(100, "how often the supervisor restarts a dying actor before giving up", min=0)


@dataclass(frozen=True)
class LearnerConfig:
    """The learner process."""

    batch_size: int = _f(32, "environment trajectories (columns) per update", min=1)
    device: str = _f("auto", "torch device: auto (a GPU when present, else CPU), cpu, cuda, cuda:N, mps")
    threads: int = _f(1, "torch intra-op threads of the learner", min=1)
    publish_every: int = _f(1, "broadcast parameters every K updates", min=1)
    max_policy_lag: int = _f(50, "drop unrolls made by parameters more than this many versions old", min=0)
    reward_clip: Optional[float] = _f(1.0, "clip rewards to [-c, c] (null: no clipping)", min=0.0)
    queue_unrolls: int = _f(64, "unroll messages buffered between the socket thread and the learner", min=1)
    trajectory_hwm: int = _f(8, "ZeroMQ high-water mark of the trajectory sockets (messages)", min=1)
    checkpoint_every_s: float = _f(300.0, "seconds between checkpoints (and one at the end)", min=1.0)
    log_every_s: float = _f(10.0, "seconds between progress lines", min=0.1)
    episode_window: int = _f(100, "episodes in the running mean return per task", min=1)


@dataclass(frozen=True)
class OptimizerConfig:
    """The optimiser (IMPALA used RMSProp)."""

    name: Literal["rmsprop", "adam", "sgd"] = _f("rmsprop", "rmsprop, adam or sgd")
    lr: float = _f(6e-4, "learning rate", min=0.0)
    eps: float = _f(0.01, "epsilon (RMSProp: 0.01 as in IMPALA/TorchBeast; Adam: 1e-8 is usual)", min=0.0)
    alpha: float = _f(0.99, "RMSProp smoothing constant", min=0.0, max=1.0)
    momentum: float = _f(0.0, "RMSProp/SGD momentum", min=0.0)
    betas: tuple[float, ...] = _f((0.9, 0.999), "Adam betas")
    weight_decay: float = _f(0.0, "weight decay", min=0.0)
    grad_clip: Optional[float] = _f(40.0, "clip the global gradient norm (null: no clipping)", min=0.0)
    lr_schedule: Literal["constant", "linear"] = _f("constant", "constant, or linear decay to 0 over the budget")


@dataclass(frozen=True)
class CurriculumConfig:
    """How tasks are sequenced (a single task is a curriculum of one)."""

    order: str = _f("explicit", "task order: " + ", ".join(ORDER_POLICIES), choices=ORDER_POLICIES)
    steps_per_task: int = _f(1_000_000, "environment steps per task per cycle", min=1)
    cycles: int = _f(1, "how many times the task sequence is iterated", min=1)


@dataclass(frozen=True)
class RunConfig:
    """A whole run."""

    name: str = _f("run", "run name (used for the run directory)")
    seed: int = _f(1, "base random seed (actors derive theirs from it)")
    tasks: tuple[TaskConfig, ...] = _f(doc="the task set (at least one task)", factory=tuple)
    env: EnvConfig = _f(doc="settings shared by all tasks", factory=EnvConfig)
    actors: ActorsConfig = _f(doc="actor processes", factory=ActorsConfig)
    learner: LearnerConfig = _f(doc="learner process", factory=LearnerConfig)
    loss: LossConfig = _f(doc="IMPALA / V-trace loss", factory=LossConfig)
    optimizer: OptimizerConfig = _f(doc="optimiser", factory=OptimizerConfig)
    model: dict[str, Any] = _f(doc="model block, see learner.models.build_model",
                               factory=lambda: {"arch": "cnn"})
    curriculum: CurriculumConfig = _f(doc="task sequencing", factory=CurriculumConfig)

    def validate(self) -> None:
        """Cross-field checks."""
        if not self.tasks:
            raise ValueError("tasks: at least one task is required")
        labels = [t.label for t in self.tasks]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"tasks: task names must be unique, repeated: {dup}")
        if "arch" not in self.model:
            raise ValueError("model: expected a mapping with an 'arch' key")

    @property
    def total_steps(self) -> int:
        """The run's budget in environment steps."""
        return self.curriculum.steps_per_task * len(self.tasks) * self.curriculum.cycles
