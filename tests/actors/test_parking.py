"""Parked tasks (``actors.park_tasks``): an actor moved over a rotating stage's tasks keeps each task's
environments alive, so a task it returns to resumes its episodes (and terrain-curriculum levels) where they
stopped; eval tasks, other runs, changed environments and tasks beyond the capacity are rebuilt."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from actors.actor import Actor
from actors.parking import ParkedTasks, env_signature
from curricula.loader import parse_config as load_config_text
from learner.run.state import park_tasks
from protocol.assignment import EvalSpec, TaskAssignment
from protocol.errors import ProtocolError

GLYPHS = {"obs": {"shape": [9, 9], "dtype": "int16", "low": 0, "high": 5976},
          "action": {"type": "discrete", "n": 8}}
BASE = TaskAssignment(
    run="r1", task="Room", env_id="MiniHack-Room-5x5-v0", env_kwargs={}, max_episode_steps=None,
    observation="glyph-crop", envs=2, unroll_length=4, threads=1,
    model={"arch": "cnn", "channels": [4], "hidden": [16]}, model_rev=0, spaces=GLYPHS, union=None,
    mode="train", seed=0, smoothness_weight=0.0, param_wait_s=0.0, park_tasks=2)


def asg(**kw) -> TaskAssignment:
    return dataclasses.replace(BASE, **kw)


def test_park_tasks_is_optional_on_the_wire_and_checked() -> None:
    wire = BASE.to_wire()
    assert TaskAssignment.from_wire(wire) == BASE
    del wire["park_tasks"]
    assert TaskAssignment.from_wire(wire).park_tasks == 0  # a learner that predates the key
    with pytest.raises(ProtocolError, match="'park_tasks' must be a non-negative integer"):
        TaskAssignment.from_wire({**BASE.to_wire(), "park_tasks": -1})


class _FakeTask:
    def __init__(self, a: TaskAssignment, E: int = 2) -> None:
        self.asg, self.E, self.closed = a, E, False


def test_parked_set_capacity_runs_and_signatures() -> None:
    closed: list[_FakeTask] = []
    parked = ParkedTasks(lambda t: closed.append(t))
    a, b, c = (_FakeTask(asg(task=n)) for n in "ABC")
    parked.park(a, 2)
    parked.park(b, 2)
    parked.park(c, 2)  # over capacity: the least recently parked (A) is closed
    assert closed == [a] and len(parked) == 2
    assert parked.take(asg(task="A"), 2) is None
    assert parked.take(asg(task="B", envs=3), 3) is None and closed[-1] is b  # other envs: rebuilt
    assert parked.take(asg(task="C", smoothness_weight=0.5, model_rev=1), 2) is c  # same envs: resumed
    parked.park(c, 0)  # capacity 0: never kept
    assert closed[-1] is c and len(parked) == 0
    d = _FakeTask(asg(task="D"))
    parked.park(d, 4)
    assert parked.take(asg(run="r2", task="D"), 2) is None and closed[-1] is d  # a new run: old ones closed
    assert env_signature(asg(), 2) != env_signature(asg(env_kwargs={"x": 1}), 2)


def _actor() -> Actor:
    return Actor("tcp://127.0.0.1:9", name="park-test")  # never connects: the test drives _sync_task itself


def test_actor_resumes_a_parked_task_with_its_environments_and_episodes(nle_tmp) -> None:
    actor = _actor()
    try:
        actor.assignment = asg(task="A")
        actor._sync_task()
        a = actor.task
        envs_a = a.envs
        rng = np.random.default_rng(0)
        for _ in range(3):  # move the episodes on, so a rebuild would show
            res = a.envs.step(rng.integers(0, 8, size=a.E))
        a.obs[0] = res.obs
        obs_a = a.obs[0].copy()
        actor.assignment = asg(task="B")
        actor._sync_task()
        assert actor.task is not a and len(actor.parked) == 1
        actor.assignment = asg(task="A", smoothness_weight=0.25)
        actor._sync_task()
        assert actor.task is a and a.envs is envs_a and len(actor.parked) == 1  # B parked now
        np.testing.assert_array_equal(a.obs[0], obs_a)
        assert a.asg.smoothness_weight == 0.25 and a.key == asg(task="A", smoothness_weight=0.25).key
        policy = a.policy
        actor.assignment = asg(task="B", model_rev=1, model={"arch": "cnn", "channels": [4], "hidden": [8]})
        actor._sync_task()
        actor.assignment = asg(task="A", model_rev=1, model={"arch": "cnn", "channels": [4], "hidden": [8]})
        actor._sync_task()
        assert actor.task is a and a.envs is envs_a and a.policy is not policy  # grown model: new network
        assert a.policy.version < 0  # no weights yet: it waits for the learner's
        ev = asg(task="A", model_rev=1, mode="eval", eval=EvalSpec(round=0, episodes=2),
                 model={"arch": "cnn", "channels": [4], "hidden": [8]})
        actor.assignment = ev
        actor._sync_task()
        assert actor.task is not a and actor.task.mode == "eval"  # evaluation: fresh environments
        assert len(actor.parked) == 2  # A and B wait for the training assignment
        actor._close_task()
        actor.parked.close_all()
        assert not any(nle_tmp.glob("nle*"))  # every parked task's environments were closed
    finally:
        actor._close_task()
        actor.parked.close_all()
        actor.push.close(0)
        actor.sub.close(0)
        actor.ctx.term()


def test_without_parking_a_move_rebuilds(nle_tmp) -> None:
    actor = _actor()
    try:
        actor.assignment = asg(task="A", park_tasks=0)
        actor._sync_task()
        a = actor.task
        actor.assignment = asg(task="B", park_tasks=0)
        actor._sync_task()
        actor.assignment = asg(task="A", park_tasks=0)
        actor._sync_task()
        assert actor.task is not a and len(actor.parked) == 0
    finally:
        actor._close_task()
        actor.push.close(0)
        actor.sub.close(0)
        actor.ctx.term()


ROTATING = """
name: park
tasks:
  - {id: MiniHack-Room-5x5-v0, name: A, type: room}
  - {id: MiniHack-Room-5x5-v0, name: B, type: room}
  - {id: MiniHack-Room-5x5-v0, name: C, type: room}
actors: {count: 1}
curriculum:
  stages:
    - {name: one, steps: 1000, tasks: [{task: A}]}
    - {name: all, steps: 3000, rotate_every_steps: 100, tasks: [{task: A}, {task: B}, {task: C}]}
"""


def test_the_learner_parks_as_many_tasks_as_the_largest_rotating_stage_has() -> None:
    assert park_tasks(load_config_text(ROTATING)) == 3
    doc = yaml.safe_load(ROTATING)
    doc["actors"]["park_tasks"] = 0
    assert park_tasks(load_config_text(yaml.safe_dump(doc))) == 0
    del doc["actors"]["park_tasks"]
    for st in doc["curriculum"]["stages"]:
        st.pop("rotate_every_steps", None)
    assert park_tasks(load_config_text(yaml.safe_dump(doc))) == 0  # no rotation: nothing to keep
