"""The union of several MiniHack tasks' action sets, for one policy head shared by all tasks."""

from __future__ import annotations

import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from actors.envs.minihack_tasks import TaskSpec, action_name, task_actions

__all__ = ["ActionUnion"]


def _task_list(tasks: Iterable[TaskSpec]) -> list[tuple[str, dict[str, Any]]]:
    """Normalise ``[id | (id, kwargs), ...]`` to ``[(id, kwargs), ...]``."""
    out = []
    for task in tasks:
        if isinstance(task, str):
            out.append((task, {}))
        else:
            env_id, env_kwargs = task
            out.append((env_id, dict(env_kwargs or {})))
    return out


@dataclass(frozen=True)
class ActionUnion:
    """The ordered union of several tasks' action sets, for one policy head shared by all tasks.

    ``actions`` holds NLE action values in first-seen order across the tasks (deterministic for
    a given task list). A policy samples a union index; :meth:`mask` says which indices a task
    allows and :meth:`to_local` maps them to the task's own action indices for ``env.step``.
    Tasks are keyed by env id, so one id must not appear with two different action sets.
    """

    actions: tuple[int, ...]
    tasks: tuple[tuple[str, tuple[int, ...]], ...]
    _local: Mapping[str, np.ndarray] = field(init=False, repr=False, compare=False)
    _global: Mapping[str, np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Validate the union and build the per-task lookup tables."""
        actions = tuple(int(a) for a in self.actions)
        if len(set(actions)) != len(actions):
            raise ValueError(f"ActionUnion.actions has duplicates: {list(actions)}")
        position = {a: i for i, a in enumerate(actions)}
        local: dict[str, np.ndarray] = {}
        to_global: dict[str, np.ndarray] = {}
        tasks = []
        for env_id, task_acts in self.tasks:
            task_acts = tuple(int(a) for a in task_acts)
            if env_id in local:
                raise ValueError(f"ActionUnion: task {env_id!r} listed twice")
            missing = [a for a in task_acts if a not in position]
            if missing:
                raise ValueError(f"ActionUnion: {env_id} actions {missing} are not in the union")
            table = np.full(len(actions), -1, dtype=np.int64)
            glob = np.array([position[a] for a in task_acts], dtype=np.int64)
            table[glob] = np.arange(len(task_acts))
            table.setflags(write=False)
            glob.setflags(write=False)
            local[env_id], to_global[env_id] = table, glob
            tasks.append((str(env_id), task_acts))
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "tasks", tuple(tasks))
        object.__setattr__(self, "_local", types.MappingProxyType(local))
        object.__setattr__(self, "_global", types.MappingProxyType(to_global))

    @classmethod
    def from_tasks(cls, tasks: Iterable[TaskSpec]) -> ActionUnion:
        """Build the union from ``[(env_id, env_kwargs), ...]`` (a bare id means no kwargs)."""
        union: dict[int, None] = {}
        per_task: dict[str, tuple[int, ...]] = {}
        for env_id, env_kwargs in _task_list(tasks):
            acts = task_actions(env_id, env_kwargs)
            if env_id in per_task:
                if per_task[env_id] != acts:
                    raise ValueError(
                        f"ActionUnion: {env_id} appears with two different action sets "
                        f"({list(per_task[env_id])} and {list(acts)}); tasks are keyed by id"
                    )
                continue
            per_task[env_id] = acts
            union.update(dict.fromkeys(acts))
        return cls(actions=tuple(union), tasks=tuple(per_task.items()))

    @property
    def size(self) -> int:
        """Number of actions in the union (the policy head's width)."""
        return len(self.actions)

    @property
    def task_ids(self) -> tuple[str, ...]:
        """The env ids this union covers, in the order given."""
        return tuple(env_id for env_id, _ in self.tasks)

    def _table(self, env_id: str, tables: Mapping[str, np.ndarray]) -> np.ndarray:
        """Look up a per-task table, with a clear error for an unknown task."""
        try:
            return tables[env_id]
        except KeyError:
            raise ValueError(
                f"ActionUnion has no task {env_id!r}; tasks: {', '.join(self.task_ids)}"
            ) from None

    def local_actions(self, env_id: str) -> tuple[int, ...]:
        """The task's own action set (NLE values, env order)."""
        self._table(env_id, self._local)
        return dict(self.tasks)[env_id]

    def mask(self, env_id: str) -> np.ndarray:
        """Boolean ``[size]`` array: True where the union action is legal for the task."""
        return self._table(env_id, self._local) >= 0

    def global_indices(self, env_id: str) -> np.ndarray:
        """Union index of each of the task's local actions, in local order (``[n_local]``)."""
        return self._table(env_id, self._global).copy()

    def to_local(self, env_id: str, global_actions: np.ndarray | int) -> np.ndarray:
        """Map union indices to the task's own action indices; raise ValueError if illegal."""
        table = self._table(env_id, self._local)
        g = np.asarray(global_actions)
        if g.dtype.kind not in "iu":
            raise ValueError(f"{env_id}: actions must be integers, got dtype {g.dtype}")
        if g.size and (g.min() < 0 or g.max() >= self.size):
            raise ValueError(f"{env_id}: action index out of range [0, {self.size}): {g}")
        local = table[g]
        if g.size and local.min() < 0:
            bad = sorted({int(x) for x in np.atleast_1d(g)[np.atleast_1d(local) < 0]})
            names = ", ".join(f"{i} ({action_name(self.actions[i])})" for i in bad)
            raise ValueError(f"{env_id}: union actions not legal for this task: {names}")
        return local

    def to_global(self, env_id: str, local_actions: np.ndarray | int) -> np.ndarray:
        """Map the task's own action indices to union indices (the inverse of :meth:`to_local`)."""
        glob = self._table(env_id, self._global)
        loc = np.asarray(local_actions)
        if loc.dtype.kind not in "iu" or (loc.size and (loc.min() < 0 or loc.max() >= len(glob))):
            raise ValueError(f"{env_id}: local actions must be integers in [0, {len(glob)})")
        return glob[loc]

    def names(self) -> tuple[str, ...]:
        """Readable union action names, e.g. ``"CompassDirection.N"``, ``"Command.KICK"``."""
        return tuple(action_name(a) for a in self.actions)

    def to_dict(self) -> dict[str, Any]:
        """Plain lists and strings only (msgpack/JSON/YAML safe); inverse of :meth:`from_dict`."""
        return {
            "actions": list(self.actions),
            "tasks": [[env_id, list(acts)] for env_id, acts in self.tasks],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ActionUnion:
        """Rebuild from :meth:`to_dict` output; raise ValueError on a malformed mapping."""
        try:
            actions = tuple(_as_int(a) for a in data["actions"])
            tasks = tuple((_as_str(t[0]), tuple(_as_int(a) for a in t[1])) for t in data["tasks"])
        except (KeyError, IndexError, TypeError) as exc:
            raise ValueError(f"malformed ActionUnion mapping: {exc!r}") from exc
        return cls(actions=actions, tasks=tasks)


def _as_int(value: Any) -> int:
    """Strict int conversion for decoded data (bools and floats are rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"expected an int, got {value!r}")
    return int(value)


def _as_str(value: Any) -> str:
    """Strict str conversion for decoded data (msgpack may hand back bytes)."""
    if isinstance(value, bytes):
        return value.decode()
    if not isinstance(value, str):
        raise TypeError(f"expected a str, got {value!r}")
    return value
