"""The ranges of the run configuration's numbers.

Every int and float field of :class:`curricula.schema.RunConfig` has a ``min`` and a ``max``
(``tests/curricula/test_limits.py`` walks the schema and checks it), so that any value the schema
accepts is physically sensible and can travel in a task assignment (msgpack integers are 64-bit).
"""
from __future__ import annotations

MAX_STEPS = 10**12
"""Environment steps of one task visit, one stage, an evaluation interval (the paper's runs: < 1e9)."""
MAX_TOTAL_STEPS = 10**13
"""Environment steps of a whole run (all tasks, all cycles)."""
MAX_EPISODE_STEPS = 10**7
"""A time limit of an episode."""
MAX_COUNT = 10_000
"""Counts: actor processes, cycles, evaluation episodes and actors, training columns per batch."""
MAX_THREADS = 1024
"""Torch threads of one process."""
MAX_ENVS_PER_ACTOR = 4096
MAX_UNROLL_LENGTH = 10_000
MAX_WEIGHT = 1e9
"""Loss weights, EWC lambda, smoothness weights, stage shares."""
MAX_REWARD = 1e9
"""A reward (a task's direct reward, a reward clip)."""
MAX_LR = 10.0
"""A learning rate or weight decay."""
