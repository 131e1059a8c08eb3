"""Multi-task training on few actors: a rotating stage moves its actors round-robin over all its tasks."""
from __future__ import annotations

from collections import Counter

import pytest

from curricula.controller import Controller
from curricula.loader import parse_config
from curricula.schedule import Rotate
from curricula.validate import ConfigError

FIVE = """tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: A}
  - {id: MiniHack-Corridor-R2-v0, name: B}
  - {id: MiniHack-HideNSeek-v0, name: C}
  - {id: MiniHack-Room-Dark-5x5-v0, name: D}
  - {id: MiniHack-Room-Trap-5x5-v0, name: E}
curriculum:
  evaluation: {episodes: 0}
  stages:
    - name: joint
      steps: 1000
      rotate_every_steps: 100
      tasks: [{task: A}, {task: B}, {task: C}, {task: D}, {task: E}]
    - name: after
      steps: 500
      tasks: [{task: A}]
"""


def controller(text: str = FIVE) -> Controller:
    return Controller(parse_config(text))


def test_rotations_are_events_inside_the_stage_only() -> None:
    c = controller()
    rot = [e.at_step for e in c.events(-1, 1500) if isinstance(e, Rotate)]
    assert rot == list(range(100, 1000, 100))  # not at the stage start (StageStart), not at its end
    assert [e.at_step for e in c.events(150, 420) if isinstance(e, Rotate)] == [200, 300, 400]
    assert [e for e in c.events(100, 199) if isinstance(e, Rotate)] == []  # (before, after]: 100 is past


def test_two_actors_visit_every_task_equally_over_the_stage() -> None:
    c = controller()
    seen: Counter = Counter()
    prev = None
    for step in range(0, 1000, 100):
        jobs = c.assign(step, ["a0", "a1"], current=prev)
        assert sorted(j.mode for j in jobs.values()) == ["train", "train"]
        tasks = [j.task for j in jobs.values()]
        assert len(set(tasks)) == 2  # two different tasks at a time
        seen.update(tasks)
        prev = jobs
    assert seen == Counter({t: 4 for t in "ABCDE"})  # 10 windows x 2 actors over 5 tasks


def test_enough_actors_means_no_rotation_and_the_shares_hold() -> None:
    c = controller()
    names = [f"a{i}" for i in range(5)]
    first, later = c.assign(0, names), c.assign(550, names)
    assert sorted(j.task for j in first.values()) == list("ABCDE")
    assert {a: j.task for a, j in first.items()} == {a: j.task for a, j in c.assign(550, names, first).items()}
    assert sorted(j.task for j in later.values()) == list("ABCDE")


def test_without_rotation_the_largest_shares_keep_the_actors() -> None:
    c = controller(FIVE.replace("      rotate_every_steps: 100\n", ""))
    assert [e for e in c.events(-1, 1500) if isinstance(e, Rotate)] == []
    tasks = {j.task for s in range(0, 1000, 100) for j in c.assign(s, ["a0", "a1"]).values()}
    assert tasks == {"A", "B"}  # the point of rotation: C, D, E would never train


def test_rotate_every_steps_is_checked_at_load() -> None:
    with pytest.raises(ConfigError, match="rotate_every_steps"):
        parse_config(FIVE.replace("rotate_every_steps: 100", "rotate_every_steps: 0"))
