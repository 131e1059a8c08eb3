"""The CPU-time ledger: where a process's CPU seconds go, per named component, and how the totals travel.

Every actor and the learner keep one :class:`CpuLedger`. Around calls they already make they read the
calling thread's CPU clock (:data:`clock`, ``time.thread_time``: a blocked or preempted thread is not
charged) and add the difference to a component; the totals are cumulative since the process started.
The cost is one clock read per boundary (about 0.4 us), a few per environment step: always on.

What crosses a process boundary:

- an actor's heartbeat status carries ``cpu_<component>`` for each of :data:`ACTOR_COMPONENTS` and
  ``cpu_process`` (``time.process_time()``: all its threads, the ZeroMQ I/O thread included), in seconds;
- the learner writes into every metrics record its own totals, ``cpu/learner/<component>_s`` and
  ``cpu/learner/process_s``, and the sum of its actors' latest statuses, ``cpu/actors/<component>_s``,
  ``cpu/actors/process_s``, with ``cpu/actors/steps`` (the env steps those actors report) and
  ``cpu/actors/count``.

A component's seconds never exceed the process's: the difference is what no timer covers (interpreter
loop, heartbeat and control threads, ZeroMQ I/O). ``benchmarks/ledger.py`` turns two records into CPU
seconds per 1,000 env steps.
"""
from __future__ import annotations

import time
from typing import Any, Iterable, Mapping

#: Actor components. The environment's own three (``env_step``: NLE/MuJoCo step; ``env_reset``; ``obs``:
#: the observation preset's transform) are kept by each environment; ``env_loop`` is the vector env's
#: time outside them (the lockstep loop, copies into the unroll buffer, episode bookkeeping);
#: ``inference`` the batched policy forward and sampling; ``encode`` building the Trajectory and its
#: message; ``send`` the PUSH send (CPU only: a wait for the high-water mark is not charged); ``params``
#: draining and loading published weights.
ACTOR_COMPONENTS = ("env_step", "env_reset", "obs", "env_loop", "inference", "encode", "send", "params")
#: Learner components. ``receive``: reading a message off the trajectory socket, decoding and validating
#: it; ``batching``: the fate decision, column queue and batch assembly; ``forward``: the update outside
#: backward and optimizer (device copy, forward pass, V-trace, loss); ``backward``; ``optimizer``: gradient
#: clipping and the optimiser step; ``publish``: serialising and sending the weights; ``metrics``: episode
#: statistics, the metrics record and its sinks.
LEARNER_COMPONENTS = ("receive", "batching", "forward", "backward", "optimizer", "publish", "metrics")
#: The prefix of the ledger fields in an actor's heartbeat status.
STATUS_PREFIX = "cpu_"

clock = time.thread_time
"""The clock every component is measured with: CPU seconds of the calling thread."""


class CpuLedger:
    """Cumulative thread CPU seconds per component (each component written by one thread only)."""

    __slots__ = ("seconds",)

    def __init__(self, components: Iterable[str]) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(components, 0.0)

    def add(self, component: str, seconds: float) -> None:
        """Charge ``seconds`` to ``component`` (a name not yet in the ledger starts at 0)."""
        self.seconds[component] = self.seconds.get(component, 0.0) + seconds

    def lap(self, component: str, since: float) -> float:
        """Charge ``clock() - since`` to ``component`` and return the clock now (the next lap's start)."""
        now = clock()
        self.seconds[component] += now - since
        return now

    def status(self, extra: Mapping[str, float] = ()) -> dict[str, float]:
        """Heartbeat fields: ``cpu_<component>`` of these totals plus ``extra`` (the seconds of the current
        environments, say, not yet folded in with :meth:`add`), and ``cpu_process``."""
        total = dict(self.seconds)
        for k, v in dict(extra).items():
            total[k] = total.get(k, 0.0) + v
        fields = {f"{STATUS_PREFIX}{k}": round(v, 6) for k, v in total.items()}
        fields[f"{STATUS_PREFIX}process"] = round(time.process_time(), 6)
        return fields

    def record(self, prefix: str = "cpu/learner/") -> dict[str, float]:
        """Metrics fields: ``<prefix><component>_s`` and ``<prefix>process_s``."""
        out = {f"{prefix}{k}_s": v for k, v in self.seconds.items()}
        out[f"{prefix}process_s"] = time.process_time()
        return out


def actors_record(actors: Iterable[Mapping[str, Any]], prefix: str = "cpu/actors/") -> dict[str, float]:
    """The metrics fields summing the ledger in the actors' latest statuses (the control server's actor
    table: one row per actor, its status fields merged in): ``<prefix><component>_s`` for every
    component and ``process``, ``<prefix>steps`` and ``<prefix>count`` (rows that carried a ledger)."""
    out = {f"{prefix}{c}_s": 0.0 for c in (*ACTOR_COMPONENTS, "process")}
    steps = count = 0
    for row in actors:
        if f"{STATUS_PREFIX}process" not in row:
            continue
        count += 1
        steps += int(row.get("steps", 0))
        for c in (*ACTOR_COMPONENTS, "process"):
            value = row.get(f"{STATUS_PREFIX}{c}", 0.0)
            out[f"{prefix}{c}_s"] += float(value) if isinstance(value, (int, float)) else 0.0
    out[f"{prefix}steps"], out[f"{prefix}count"] = steps, count
    return out
