"""Training tasks an actor keeps alive while it runs another one (``actors.park_tasks``).

With fewer actors than tasks, a rotating stage (``rotate_every_steps``) moves each actor over the stage's
tasks in turn. Rebuilding a task's environments at every move would restart every episode in progress and
every robot's terrain-curriculum level, so a task visited for less than an episode length would never finish
an episode or climb a level. A parked task keeps its environments, the observation of the step it stopped
at, its policy (with a recurrent core's state) and its smoothness tracker; resumed, its episodes go on where
they stopped. Nothing of a parked task runs or is sent while it is parked.

A task is parked under ``(run, task label)``; :meth:`ParkedTasks.take` hands it back only for an
assignment whose environments are the same (env id, env kwargs, observation, environment count, unroll
length, episode limit): anything else closes it. The least recently parked one is closed first when more
than ``capacity`` are parked.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, Iterator, Optional

from protocol.assignment import TaskAssignment


def env_signature(asg: TaskAssignment, envs: int) -> tuple:
    """What a parked task's environments and buffers were built from (equal: they can be reused)."""
    kwargs = tuple(sorted((str(k), repr(v)) for k, v in asg.env_kwargs.items()))
    return asg.env_id, kwargs, asg.observation, int(envs), asg.unroll_length, asg.max_episode_steps


class ParkedTasks:
    """Parked training tasks, least recently parked first; ``close`` is called on every task dropped."""

    def __init__(self, close: Callable[[Any], None]) -> None:
        self._tasks: "OrderedDict[tuple[str, str], Any]" = OrderedDict()
        self._close = close

    def __len__(self) -> int:
        return len(self._tasks)

    def __iter__(self) -> Iterator[Any]:
        return iter(list(self._tasks.values()))

    def park(self, task: Any, capacity: int) -> None:
        """Keep ``task`` (an actor's ``ActorTask`` in training mode) for later; close it if ``capacity`` is 0,
        and close the oldest parked ones beyond ``capacity``."""
        key = (task.asg.run, task.asg.task)
        old = self._tasks.pop(key, None)
        if old is not None:
            self._close(old)
        if capacity <= 0:
            self._close(task)
            return
        self._tasks[key] = task
        while len(self._tasks) > capacity:
            _, oldest = self._tasks.popitem(last=False)
            self._close(oldest)

    def take(self, asg: TaskAssignment, envs: int) -> Optional[Any]:
        """The parked task for ``asg`` if its environments fit it (removed from the parked set), else None.
        Parked tasks of other runs are closed: a new run never resumes an old run's episodes."""
        for key in [k for k in self._tasks if k[0] != asg.run]:
            self._close(self._tasks.pop(key))
        task = self._tasks.pop((asg.run, asg.task), None)
        if task is None:
            return None
        if env_signature(task.asg, task.E) != env_signature(asg, envs):
            self._close(task)
            return None
        return task

    def close_all(self) -> None:
        """Close every parked task."""
        while self._tasks:
            _, task = self._tasks.popitem(last=False)
            self._close(task)
