"""Start-up work an actor can do before it knows its task: the imports.

``dpnet run`` starts the actors together with the learner (not after it): while the learner imports,
binds its sockets and builds its run, each actor imports torch and the actor loop (``dpnet actor``'s own
imports) and the environment families its run will use (:func:`preload`: MiniHack and NLE, or the Go1
stack and MuJoCo, which an actor would otherwise import only when its first assignment arrives), and
then waits for the learner's endpoints file (:func:`await_file`) before it connects, so that it meets a
bound socket rather than ZeroMQ's reconnect back-off. Nothing here builds an environment, reads an
assignment or touches a random number generator.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Iterable

log = logging.getLogger(__name__)

#: family name -> what importing it means (see :func:`preload`)
FAMILIES = ("minihack", "quadruped")


def preload(families: Iterable[str]) -> dict[str, float]:
    """Import the environment ``families`` (``"minihack"``: MiniHack and NLE, registering the ids;
    ``"quadruped"``: the Go1 batch and MuJoCo). Returns the seconds each took. An unknown family is a
    ValueError; a family that fails to import is logged and skipped (the assignment that needs it fails
    later, with its own error)."""
    times: dict[str, float] = {}
    for family in families:
        if family not in FAMILIES:
            raise ValueError(f"--preload: unknown environment family {family!r}; expected one of {list(FAMILIES)}")
        t = time.perf_counter()
        try:
            if family == "minihack":
                from actors.envs.minihack_tasks import registered_minihack_ids

                registered_minihack_ids()
            else:
                from actors.envs.quadruped import QuadrupedBatch  # noqa: F401  (imports MuJoCo)
        except ImportError as exc:
            log.warning("could not preload %s: %s", family, exc)
        times[family] = time.perf_counter() - t
    return times


def await_file(path: str, timeout_s: float = 300.0, poll_s: float = 0.01) -> bool:
    """Wait until ``path`` exists (the learner writes its endpoints file once its sockets are bound), checking
    every ``poll_s``; True if it appeared, False after ``timeout_s`` (the caller connects anyway: the control
    client retries)."""
    deadline = time.monotonic() + timeout_s
    while not os.path.exists(path):
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True
