"""Tests for curricula.ordering against the paper's Table S2 and Fig. 6 orders."""

from __future__ import annotations

import pytest

from curricula.ordering import (
    POLICIES,
    atomic_to_compositional,
    by_type,
    compositional_to_atomic,
    order_tasks,
)

# Table S2: task id, name, direct training reward; types as in the paper's Section 4.4 text.
TABLE_S2 = [
    (1, "Room-Random-5x5-v0", 0.845),
    (2, "Corridor-R2-v0", -0.862),
    (3, "Room-Dark-5x5-v0", 0.781),
    (4, "Corridor-R3-v0", -0.748),
    (5, "Room-Monster-5x5-v0", 0.677),
    (6, "CorridorBattle-v0", 0.018),
    (7, "Room-Trap-5x5-v0", 0.816),
    (8, "HideNSeek-v0", 0.019),
    (9, "Room-Ultimate-5x5-v0", 0.565),
    (10, "HideNSeek-Lava-v0", 0.026),
]


def _type(name: str) -> str:
    if name.startswith("Room-"):
        return "room"
    if name.startswith("Corridor"):
        return "corridor"
    return "hide-and-seek"


TASKS = [(name, _type(name), reward) for _id, name, reward in TABLE_S2]
ID = {name: i for i, name, _r in TABLE_S2}
TYPE_OF_ID = {i: _type(name) for i, name, _r in TABLE_S2}

PAPER_B = [1, 6, 7, 4, 3, 2, 5, 8, 9, 10]
PAPER_A = [1, 3, 5, 7, 9, 2, 4, 8, 10, 6]


def ids(names: list[str]) -> list[int]:
    return [ID[n] for n in names]


def test_atomic_to_compositional_reproduces_paper_type_pattern() -> None:
    order = ids(atomic_to_compositional(TASKS))
    assert [TYPE_OF_ID[i] for i in order] == [TYPE_OF_ID[i] for i in PAPER_B]
    # Within each type: decreasing direct reward. Differs from the paper only in 10 before 8 (0.026 > 0.019).
    assert order == [1, 6, 7, 4, 3, 2, 5, 10, 9, 8]
    assert sorted(order) == list(range(1, 11))


def test_within_type_ranking_is_decreasing_reward() -> None:
    reward = {ID[n]: r for n, _t, r in TASKS}
    order = ids(atomic_to_compositional(TASKS))
    for t in ("room", "corridor", "hide-and-seek"):
        rs = [reward[i] for i in order if TYPE_OF_ID[i] == t]
        assert rs == sorted(rs, reverse=True)


def test_spread_interleave_is_deterministic_and_differs_from_paper() -> None:
    order = ids(atomic_to_compositional(TASKS, interleave="spread"))
    types = [TYPE_OF_ID[i] for i in order]
    assert types == ["room", "corridor", "hide-and-seek", "room", "room", "corridor", "room",
                     "hide-and-seek", "corridor", "room"]
    assert types != [TYPE_OF_ID[i] for i in PAPER_B]


def test_zipper_refills_either_lane_and_finishes_alone() -> None:
    tasks = [("a1", "A", 1.0), ("a2", "A", 0.0), ("b1", "B", 5.0), ("b2", "B", 4.0), ("b3", "B", 3.0),
             ("b4", "B", 2.0), ("c1", "C", 0.0)]
    assert atomic_to_compositional(tasks) == ["a1", "b1", "a2", "b2", "c1", "b3", "b4"]
    assert atomic_to_compositional([("x", "X", 0.1)]) == ["x"]
    assert atomic_to_compositional([]) == []


def test_ties_keep_input_order() -> None:
    tasks = [("p", "A", 0.5), ("q", "A", 0.5), ("r", "A", 0.9)]
    assert atomic_to_compositional(tasks) == ["r", "p", "q"]


def test_compositional_to_atomic_is_exact_reverse() -> None:
    forward = atomic_to_compositional(TASKS)
    assert compositional_to_atomic(TASKS) == forward[::-1]
    assert ids(compositional_to_atomic(TASKS)) == [8, 9, 10, 5, 2, 3, 4, 7, 6, 1]


def test_by_type_first_seen_and_fig6a() -> None:
    assert ids(by_type(TASKS)) == [1, 3, 5, 7, 9, 2, 4, 6, 8, 10]
    # Fig. 6a needs CorridorBattle as its own type, placed last.
    four = [(n, "corridor-battle" if n.startswith("CorridorBattle") else t, r) for n, t, r in TASKS]
    fig6a = by_type(four, type_order=["room", "corridor", "hide-and-seek", "corridor-battle"])
    assert ids(fig6a) == PAPER_A
    # by-type does not need rewards.
    no_reward = [(n, t, None) for n, t, _r in TASKS]
    assert ids(order_tasks("by-type", no_reward)) == [1, 3, 5, 7, 9, 2, 4, 6, 8, 10]


def test_by_type_rejects_bad_type_order() -> None:
    with pytest.raises(ValueError, match="missing"):
        by_type(TASKS, type_order=["room", "corridor"])
    with pytest.raises(ValueError, match="unknown"):
        by_type(TASKS, type_order=["room", "corridor", "hide-and-seek", "rooom"])
    with pytest.raises(ValueError, match="more than once"):
        by_type(TASKS, type_order=["room", "room", "corridor", "hide-and-seek"])


def test_explicit_keeps_order_without_rewards() -> None:
    tasks = [("b", "x", None), ("a", "y", None), ("c", "x", 0.3)]
    assert order_tasks("explicit", tasks) == ["b", "a", "c"]


def test_order_tasks_dispatch() -> None:
    assert order_tasks("atomic-to-compositional", TASKS) == atomic_to_compositional(TASKS)
    assert order_tasks("compositional-to-atomic", TASKS) == compositional_to_atomic(TASKS)
    assert order_tasks("atomic-to-compositional", TASKS, interleave="spread") == atomic_to_compositional(
        TASKS, interleave="spread"
    )


def test_errors() -> None:
    with pytest.raises(ValueError) as info:
        order_tasks("random", TASKS)
    for name in POLICIES:
        assert name in str(info.value)
    missing = [*TASKS[:3], ("HideNSeek-Big-v0", "hide-and-seek", None)]
    for policy in ("atomic-to-compositional", "compositional-to-atomic"):
        with pytest.raises(ValueError, match="HideNSeek-Big-v0"):
            order_tasks(policy, missing)
    with pytest.raises(ValueError, match="HideNSeek-Big-v0"):
        order_tasks("atomic-to-compositional", [("HideNSeek-Big-v0", "h", float("nan"))])
    with pytest.raises(ValueError, match="more than once"):
        order_tasks("explicit", [("a", "x", None), ("a", "y", None)])
    with pytest.raises(ValueError, match="interleave"):
        atomic_to_compositional(TASKS, interleave="shuffle")
