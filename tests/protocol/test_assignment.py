"""A TaskAssignment survives msgpack unchanged; a malformed one is refused with the bad key named."""
from __future__ import annotations

import msgpack
import pytest

from protocol.assignment import EvalSpec, EvalTask, TaskAssignment
from protocol.errors import ProtocolError

TRAIN = TaskAssignment(
    run="r1", task="Room-5x5", env_id="MiniHack-Room-5x5-v0", env_kwargs={"reward_win": 1.0},
    max_episode_steps=100, observation="glyph-crop", envs=4, unroll_length=20, threads=1,
    model={"arch": "cnn", "hidden": [32]}, model_rev=0,
    spaces={"obs": {"shape": [9, 9], "dtype": "<i2"}, "action": {"type": "discrete", "n": 8}},
    union={"actions": [0, 1], "tasks": [["MiniHack-Room-5x5-v0", [0, 1]]]}, mode="train", seed=3,
    smoothness_weight=0.0, param_wait_s=0.0)
EVAL = TaskAssignment(**{**TRAIN.__dict__, "mode": "eval", "eval": EvalSpec(round=5000, episodes=10, greedy=True)})
# an evaluation job of three tasks (curriculum.evaluation.tasks_per_actor)
GROUP = TaskAssignment(**{**EVAL.__dict__, "eval": EvalSpec(5000, 10, True, True, (
    EvalTask("Corridor", "MiniHack-Corridor-R2-v0", {"reward_win": 1.0}, None),
    EvalTask("Dark", "MiniHack-Room-Dark-5x5-v0", {}, 50)))})


@pytest.mark.parametrize("asg", [TRAIN, EVAL, GROUP, TaskAssignment(**{**TRAIN.__dict__, "param_wait_s": 10.0,
                                                               "lead_unrolls": 1}),
                                 TaskAssignment(**{**TRAIN.__dict__, "exploration_bonus": 0.01}),
                                 TaskAssignment(**{**TRAIN.__dict__, "exploration_bonus": 0.05,
                                                   "exploration_stop": "goal_seen"})])
def test_round_trip_through_msgpack(asg: TaskAssignment) -> None:
    wire = msgpack.unpackb(msgpack.packb(asg.to_wire(), use_bin_type=True), raw=False)
    back = TaskAssignment.from_wire(wire)
    assert back == asg
    assert back.key == asg.key


def test_key_changes_with_what_needs_a_rebuild() -> None:
    assert TRAIN.key != EVAL.key
    again = TaskAssignment(**{**EVAL.__dict__, "eval": EvalSpec(round=6000, episodes=10)})
    assert again.key != EVAL.key  # a new round is a new job
    assert GROUP.key != EVAL.key  # other tasks in the job: other environments
    smoother = TaskAssignment(**{**TRAIN.__dict__, "smoothness_weight": 0.5})
    assert smoother.key == TRAIN.key  # a stage setting: applied in place


@pytest.mark.parametrize("change, text", [
    ({"run": 5}, "'run' must be a non-empty string"),
    ({"envs": 0}, "'envs' must be a positive integer"),
    ({"envs": True}, "'envs' must be a positive integer"),
    ({"unroll_length": "20"}, "'unroll_length' must be a positive integer"),
    ({"max_episode_steps": 1.5}, "'max_episode_steps' must be a positive integer or null"),
    ({"model": ["cnn"]}, "'model' must be a map"),
    ({"env_kwargs": None}, "'env_kwargs' must be a map"),
    ({"mode": "test"}, "'mode' must be one of"),
    ({"smoothness_weight": float("nan")}, "'smoothness_weight' must be a finite number"),
    ({"param_wait_s": -1}, "'param_wait_s' must be a finite non-negative"),
    ({"lead_unrolls": -1}, "'lead_unrolls' must be a non-negative integer"),
    ({"lead_unrolls": 1.0}, "'lead_unrolls' must be a non-negative integer"),
    ({"exploration_bonus": -0.01}, "'exploration_bonus' must be a finite non-negative number"),
    ({"exploration_bonus": float("inf")}, "'exploration_bonus' must be a finite non-negative number"),
    ({"exploration_stop": "goal"}, "'exploration_stop' must be one of \\['never', 'goal_seen'\\]"),
    ({"exploration_stop": None}, "'exploration_stop' must be one of"),
    ({"surprise": 1}, "unknown keys \\['surprise'\\]"),
    ({"mode": "eval"}, "'eval' is required when mode is 'eval'"),
    ({"eval": {"round": 1}}, "eval is missing 'episodes'"),
    ({"eval": {"round": 1, "episodes": 0}}, "eval 'episodes' must be a positive integer"),
    ({"eval": {"round": 1, "episodes": 2, "greedy": "yes"}}, "eval 'greedy' must be a boolean"),
    ({"eval": {"round": 1, "episodes": 2, "n": 1}}, "eval has unknown keys"),
    ({"eval": {"round": 1, "episodes": 2, "also": "Dark"}}, "eval 'also' must be a list of tasks"),
    ({"eval": {"round": 1, "episodes": 2, "also": [5]}}, "eval 'also' \\[0\\]: expected a map"),
    ({"eval": {"round": 1, "episodes": 2, "also": [{"task": "D", "env_id": "E", "env_kwargs": {}}]}},
     "eval 'also' \\[0\\]: missing key 'max_episode_steps'"),
    ({"eval": {"round": 1, "episodes": 2, "also": [{"task": "D", "env_id": "", "env_kwargs": {},
                                                    "max_episode_steps": None}]}},
     "eval 'also' \\[0\\]: 'env_id' must be a non-empty string"),
    ({"eval": {"round": 1, "episodes": 2, "also": [{"task": "D", "env_id": "E", "env_kwargs": {},
                                                    "max_episode_steps": None, "seed": 1}]}},
     "eval 'also' \\[0\\]: unknown keys \\['seed'\\]"),
    ({"eval": {"round": 1, "episodes": 2, "also": [{"task": "Room-5x5", "env_id": "E", "env_kwargs": {},
                                                    "max_episode_steps": None}]}},
     "an evaluation job names a task twice"),
])
def test_bad_assignment_names_the_key(change, text) -> None:
    wire = {**TRAIN.to_wire(), **change}
    with pytest.raises(ProtocolError, match=text):
        TaskAssignment.from_wire(wire)


def test_missing_key_and_not_a_map() -> None:
    wire = TRAIN.to_wire()
    del wire["lead_unrolls"]  # from a learner that predates the key: no lead
    assert TaskAssignment.from_wire(wire).lead_unrolls == 0
    del wire["exploration_bonus"]  # likewise: no bonus
    assert TaskAssignment.from_wire(wire).exploration_bonus == 0.0
    del wire["spaces"]
    with pytest.raises(ProtocolError, match="missing key 'spaces'"):
        TaskAssignment.from_wire(wire)
    with pytest.raises(ProtocolError, match="expected a map"):
        TaskAssignment.from_wire(["run"])
