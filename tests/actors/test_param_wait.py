"""The on-policy wait rule (actors.param_wait) against a table written out by hand, and the learner's
side of it: whom ``needed_actors`` lists, and the PARAMETERS message of a real Run that carries it."""
from __future__ import annotations

import itertools

import pytest
import torch

from actors.param_wait import (REPUBLISHES_TO_RELEASE, counts_as_republish, is_needed, may_lead, may_unroll,
                               outstanding, read_need, read_standing)
from curricula.allocation import ActorJob
from curricula.loader import parse_config
from learner.run.on_policy import needed_actors, standing_of
from learner.run.state import Run


def test_read_need_takes_a_name_to_sequence_map_and_nothing_else() -> None:
    assert read_need({"need": {"a": 3, "b": -1}}) == {"a": 3, "b": -1}
    assert read_need({"need": {}}) == {}
    for bad in ({}, {"need": None}, {"need": ["a"]}, {"need": {"a": "3"}}, {"need": {"a": True}},
                {"need": {1: 3}}, {"need": {"a": 1.5}}):
        assert read_need(bad) is None, bad


@pytest.mark.parametrize("need,last_sent,expected", [
    (None, 4, None),  # the learner does not say: the older rule
    ({}, 4, False),  # it says, and needs nobody listed (every actor is held)
    ({"b": 9}, 4, False),  # others are needed, not us: our newest unroll waits for the next batch
    ({"a": 4}, 4, True),  # listed, and it had our newest unroll when it sent this
    ({"a": 7}, 4, True),  # (an earlier incarnation of the name sent more)
    ({"a": 3}, 4, False),  # listed, but sent before our newest unroll arrived: it is on its way
    ({"a": -1}, -1, True),  # nothing sent yet, nothing received
])
def test_is_needed(need, last_sent, expected) -> None:
    assert is_needed(need, "a", last_sent) is expected


def _reference(version: int, last: int, needed, republished: int) -> bool:
    """The rule in words: an actor the learner says it does not need waits; any other starts on newer
    weights than its previous unroll's, or after two counted re-publishes of the same weights."""
    if needed is False:
        return False
    if version > last:
        return True
    return republished >= 2


def test_may_unroll_matches_the_rule_on_every_combination() -> None:
    assert REPUBLISHES_TO_RELEASE == 2
    for version, needed, republished in itertools.product((4, 5, 6), (None, False, True), (0, 1, 2, 3)):
        assert may_unroll(version, 5, needed, republished) is _reference(version, 5, needed, republished), \
            (version, needed, republished)


def test_read_standing_takes_name_to_sequence_and_held_pairs_and_nothing_else() -> None:
    assert read_standing({"standing": {"a": [3, 1], "b": [-1, 0]}}) == {"a": (3, 1), "b": (-1, 0)}
    assert read_standing({"standing": {}}) == {}
    for bad in ({}, {"standing": None}, {"standing": {"a": 3}}, {"standing": {"a": [3]}}, {"standing": {"a": [3, -1]}},
                {"standing": {"a": [3, True]}}, {"standing": {"a": [1.0, 0]}}, {"standing": {1: [3, 0]}},
                {"standing": {"a": [1, 0, 0]}}):
        assert read_standing(bad) is None, bad


@pytest.mark.parametrize("standing,last_sent,expected", [
    (None, 4, None),  # the learner does not say
    ({"b": (4, 0)}, 4, None),  # nor of us
    ({"a": (4, 0)}, 4, 0),  # it had our newest and trained everything
    ({"a": (4, 1)}, 4, 1),  # it holds our newest for the next batch
    ({"a": (3, 1)}, 4, 2),  # ... and our newest is still on its way
    ({"a": (2, 0)}, 4, 2),  # two sent since the newest it had, both untrained
    ({"a": (7, 0)}, 4, 0),  # an earlier incarnation of the name sent more: nothing counts negative
    ({"a": (-1, 0)}, -1, 0),  # nothing sent yet
])
def test_outstanding_counts_held_and_in_flight_unrolls(standing, last_sent, expected) -> None:
    assert outstanding(standing, "a", last_sent) == expected


def test_may_lead_matches_the_rule_on_every_combination() -> None:
    for pending, lead, republished in itertools.product((None, 0, 1, 2, 3), (1, 2), (0, 1, 2, 3)):
        want = None if pending is None else (pending <= lead or republished >= 2)
        assert may_lead(pending, lead, republished) is want, (pending, lead, republished)


def test_only_republishes_that_do_not_rule_the_actor_out_count() -> None:
    assert counts_as_republish(None) and counts_as_republish(True) and not counts_as_republish(False)


CONFIG = """
name: need
tasks:
  - {id: MiniHack-Room-Random-5x5-v0, name: room}
actors: {envs_per_actor: 4, unroll_length: 8, wait_for_new_params: true}
model: {arch: cnn, channels: [4], hidden: [16]}
curriculum: {steps_per_task: 1000}
"""


@pytest.fixture(scope="module")
def run() -> Run:
    return Run("r1", parse_config(CONFIG), None, torch.device("cpu"))


def test_the_learner_needs_the_training_actors_it_holds_nothing_of(run: Run) -> None:
    jobs = {"a": ActorJob("room", "train"), "b": ActorJob("room", "train"), "c": ActorJob("room", "train"),
            "e": ActorJob("room", "eval")}
    seqs = {"a": 5, "b": 2, "e": 9, "gone": 1}
    alive = ["a", "b", "c", "e"]
    assert needed_actors(True, jobs, alive, frozenset(), seqs) == {"a": 5, "b": 2, "c": -1}  # never an evaluator
    assert needed_actors(True, jobs, alive, frozenset({"a"}), seqs) == {"b": 2, "c": -1}
    assert needed_actors(True, jobs, ["a", "b", "e"], frozenset({"a"}), seqs) == {"b": 2}  # c is not alive
    # every training actor is held and the batch is still not full: it needs more than one unroll each
    assert needed_actors(True, jobs, alive, frozenset({"a", "b", "c"}), seqs) == {"a": 5, "b": 2, "c": -1}
    assert needed_actors(True, jobs, ["e", "x"], frozenset(), seqs) == {}  # nobody trains (x: unassigned)
    assert needed_actors(False, jobs, alive, frozenset(), seqs) is None  # free-running actors: nothing to say
    msg = run.parameters_message({"b": 2})
    assert read_need(msg.meta) == {"b": 2} and msg.meta["run"] == "r1"
    assert "need" not in run.parameters_message().meta and "standing" not in msg.meta


def test_the_learner_says_where_each_training_actors_unrolls_stand_when_actors_lead(run: Run) -> None:
    jobs = {"a": ActorJob("room", "train"), "b": ActorJob("room", "train"), "e": ActorJob("room", "eval")}
    held, seqs = {"a": 2, "e": 1}, {"a": 5, "b": 2, "e": 9}
    assert standing_of(1, jobs, ["a", "b", "e", "x"], held, seqs) == {"a": (5, 2), "b": (2, 0)}
    assert standing_of(1, jobs, ["b"], held, {}) == {"b": (-1, 0)}
    assert standing_of(0, jobs, ["a", "b"], held, seqs) is None  # no lead: the need rule alone
    msg = run.parameters_message({"b": 2}, {"a": (5, 2), "b": (2, 0)})
    assert read_standing(msg.meta) == {"a": (5, 2), "b": (2, 0)} and read_need(msg.meta) == {"b": 2}
