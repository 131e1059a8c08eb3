"""Multi-task training on few actors: a rotating stage moves its actors over all its tasks, each task's time
by its share (round-robin for equal shares)."""
from __future__ import annotations

import random
from collections import Counter

import pytest

from curricula.allocation import rotation_window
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


def test_equal_shares_rotate_round_robin_in_the_stage_order() -> None:
    for k in range(2, 9):
        labels = [f"T{i}" for i in range(k)]
        for n in range(1, k):
            shares = [(t, 1 / k) for t in labels]
            for r in range(60):
                assert rotation_window(shares, n, r) == tuple(labels[(r * n + j) % k] for j in range(n)), (k, n, r)


def test_shares_set_each_tasks_turns_within_one_of_its_due() -> None:
    rng = random.Random(0)
    cases = [[4, 4, 4, 9, 9], [4, 4, 4, 4.5, 4.5, 4.5, 4.5], [1, 1, 2], [5, 1], [1, 2, 3, 4, 5, 6, 7]]
    cases += [[rng.uniform(0.1, 5.0) for _ in range(rng.randint(2, 7))] for _ in range(20)]
    for raw in cases:
        shares = [(f"T{i}", s / sum(raw)) for i, s in enumerate(raw)]
        for n in range(1, len(raw)):
            turns: Counter = Counter()
            for r in range(80):
                window = rotation_window(shares, n, r)
                assert len(window) == n
                turns.update(window)
                for t, s in shares:
                    assert abs(turns[t] - (r + 1) * n * s) < 1 + 1e-9, (raw, n, r, t)


def test_a_share_above_one_actor_takes_two_actors_in_a_window() -> None:
    shares = [("A", 0.7), ("B", 0.15), ("C", 0.15)]
    windows = [rotation_window(shares, 2, r) for r in range(20)]
    assert sum(w.count("A") == 2 for w in windows) > 0
    assert Counter(t for w in windows for t in w) == Counter(A=28, B=6, C=6)


def test_the_controller_gives_a_rotating_stage_its_shares_of_the_time() -> None:
    text = FIVE.replace("tasks: [{task: A}, {task: B}, {task: C}, {task: D}, {task: E}]",
                        "tasks: [{task: A, share: 1}, {task: B, share: 1}, {task: C, share: 2}, "
                        "{task: D, share: 2}, {task: E, share: 4}]")
    c = controller(text)
    seen: Counter = Counter()
    prev = None
    for step in range(0, 1000, 100):
        prev = c.assign(step, ["a0", "a1"], current=prev)
        seen.update(j.task for j in prev.values())
    assert seen == Counter(A=2, B=2, C=4, D=4, E=8)  # 20 actor-turns by shares 1:1:2:2:4
