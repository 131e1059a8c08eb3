"""The curriculum controller: which task is trained now, driven by the learner's env-step count.

A MiniHack-style curriculum trains the ordered task sequence one task at a time for
``steps_per_task`` environment steps, ``cycles`` times. The controller is a pure function of the step
count plus a little bookkeeping, so it can be driven by a fake step clock in tests and restored
exactly from a checkpoint.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from curricula.ordering import order_tasks
from curricula.schema import RunConfig, TaskConfig


@dataclass(frozen=True)
class Position:
    """Where the curriculum is."""

    index: int  # position in the flattened (cycle, task) sequence
    cycle: int
    task: TaskConfig
    task_steps: int  # steps already spent on this task in this cycle
    done: bool


@dataclass(frozen=True)
class Boundary:
    """A task boundary crossed between two step counts (EWC snapshots are taken here)."""

    finished: TaskConfig
    started: Optional[TaskConfig]
    at_step: int


class Controller:
    """Sequential task controller for one run."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        by_label = {t.label: t for t in cfg.tasks}
        order = order_tasks(cfg.curriculum.order, [(t.label, t.type, t.direct_reward) for t in cfg.tasks])
        self.order: list[TaskConfig] = [by_label[name] for name in order]
        self.sequence: list[TaskConfig] = self.order * cfg.curriculum.cycles
        self.steps_per_task = cfg.curriculum.steps_per_task
        self.total_steps = self.steps_per_task * len(self.sequence)

    def position(self, env_steps: int) -> Position:
        """The curriculum position after ``env_steps`` training steps."""
        done = env_steps >= self.total_steps
        idx = min(env_steps // self.steps_per_task, len(self.sequence) - 1)
        return Position(index=idx, cycle=idx // len(self.order), task=self.sequence[idx],
                        task_steps=env_steps - idx * self.steps_per_task, done=done)

    def boundaries(self, before: int, after: int) -> list[Boundary]:
        """Task boundaries crossed when the step count moves from ``before`` to ``after``."""
        out = []
        first = before // self.steps_per_task + 1
        last = min(after // self.steps_per_task, len(self.sequence))
        for k in range(first, last + 1):
            started = self.sequence[k] if k < len(self.sequence) else None
            out.append(Boundary(finished=self.sequence[k - 1], started=started, at_step=k * self.steps_per_task))
        return out

    def progress(self, env_steps: int) -> float:
        """Fraction of the whole budget done."""
        return min(1.0, env_steps / self.total_steps)

    def describe(self, env_steps: int) -> dict[str, Any]:
        """Status fields for metrics and `dpnet status`."""
        pos = self.position(env_steps)
        return {"curriculum/task_index": pos.index, "curriculum/cycle": pos.cycle, "curriculum/task": pos.task.label,
                "curriculum/progress": self.progress(env_steps), "curriculum/task_progress":
                min(1.0, pos.task_steps / self.steps_per_task)}
