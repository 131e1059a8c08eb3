"""The actor reads its assignment through TaskAssignment: a malformed one is logged and ignored."""
from __future__ import annotations

import logging

from actors.actor import read_assignment, task_key
from protocol.assignment import TaskAssignment

WIRE = {"run": "r1", "task": "Room", "env_id": "MiniHack-Room-5x5-v0", "env_kwargs": {}, "max_episode_steps": None,
        "observation": "glyph-crop", "envs": 2, "unroll_length": 4, "threads": 1, "model": {"arch": "cnn"},
        "model_rev": 0, "spaces": {}, "union": None, "mode": "train", "seed": 0, "smoothness_weight": 0.0,
        "param_wait_s": 0.0, "eval": None}


def test_a_good_assignment_replaces_the_current_one() -> None:
    asg = read_assignment(WIRE, None)
    assert isinstance(asg, TaskAssignment) and task_key(asg) == ("r1", "Room", "train", None, (), 0)
    assert read_assignment(None, asg) is None  # the learner says: no task now


def test_a_malformed_assignment_is_logged_and_the_current_one_kept(caplog) -> None:
    current = read_assignment(WIRE, None)
    with caplog.at_level(logging.WARNING, logger="actors.actor"):
        assert read_assignment({**WIRE, "envs": "four"}, current) is current
        assert read_assignment("garbage", None) is None
    assert "'envs' must be a positive integer" in caplog.text and "expected a map" in caplog.text
