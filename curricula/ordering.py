"""Task ordering policies for continual training (Section 4.4, Fig. 6).

A task is a tuple ``(name, type, direct_reward)``: ``type`` groups tasks of one family (e.g. "room",
"corridor", "hide-and-seek"), ``direct_reward`` is the reward a policy reaches when trained on that task
alone (Table S2). ``direct_reward`` may be ``None`` for the policies that do not use it ("explicit",
"by-type"). Every function returns task names in training order and never mutates its input.

Section 3.3 uses direct reward to tell atomic from compositional tasks: within one type, a higher direct
reward means a more atomic task. The atomic-to-compositional order ranks each type by decreasing direct
reward and then interleaves the types; the paper leaves the interleave to human judgement, so
:func:`atomic_to_compositional` makes it a documented, deterministic algorithm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Task = tuple[str, str, float | None]
"""``(name, type, direct_reward)``; ``direct_reward`` is ``None`` when unknown."""

POLICIES: tuple[str, ...] = ("explicit", "by-type", "atomic-to-compositional", "compositional-to-atomic")
"""Valid values of the ``policy`` argument of :func:`order_tasks`."""

INTERLEAVES: tuple[str, ...] = ("zipper", "spread")
"""Valid values of the ``interleave`` argument of :func:`atomic_to_compositional`."""


def _check_names(tasks: Sequence[Task]) -> None:
    """Reject duplicate task names, because an order of names would be ambiguous."""
    seen: set[str] = set()
    for name, _type, _reward in tasks:
        if name in seen:
            raise ValueError(f"task {name!r} appears more than once; task names must be unique")
        seen.add(name)


def _types_first_seen(tasks: Sequence[Task]) -> list[str]:
    """Return the task types in the order in which they first appear in ``tasks``."""
    types: list[str] = []
    for _name, task_type, _reward in tasks:
        if task_type not in types:
            types.append(task_type)
    return types


def _ranked_by_type(tasks: Sequence[Task]) -> dict[str, list[str]]:
    """Group task names by type (first-seen type order), each group by decreasing direct reward.

    Ties in direct reward keep the input order (Python's sort is stable). A missing or NaN reward is an
    error naming the task, since these policies are defined by the reward.
    """
    for name, _type, reward in tasks:
        if reward is None or (isinstance(reward, float) and math.isnan(reward)):
            raise ValueError(f"task {name!r} has no direct reward; reward-based orderings need one for every task")
    groups: dict[str, list[tuple[str, float]]] = {t: [] for t in _types_first_seen(tasks)}
    for name, task_type, reward in tasks:
        groups[task_type].append((name, float(reward)))  # type: ignore[arg-type]
    return {t: [n for n, _ in sorted(g, key=lambda item: -item[1])] for t, g in groups.items()}


def _zipper(groups: list[list[str]]) -> list[str]:
    """Two-lane zipper merge: alternate between two lanes; an emptied lane takes the next group.

    Lane 0 starts with ``groups[0]`` and lane 1 with ``groups[1]``; turns alternate 0, 1, 0, 1, ...
    When a lane runs out, it is refilled with the next unused group (in the given order) before its
    next turn; when no group is left, the other lane continues alone.
    """
    pending = [list(g) for g in groups if g]
    lanes: list[list[str]] = [pending.pop(0) if pending else [], pending.pop(0) if pending else []]
    order: list[str] = []
    lane = 0
    while lanes[0] or lanes[1] or pending:
        for i in (0, 1):
            if not lanes[i] and pending:
                lanes[i] = pending.pop(0)
        if not lanes[lane]:
            lane = 1 - lane
        order.append(lanes[lane].pop(0))
        lane = 1 - lane
    return order


def _spread(groups: list[list[str]]) -> list[str]:
    """Spread each group over the whole sequence: task j of a k-task group sits at (j + 0.5) / k.

    All tasks are then merged by position; equal positions are broken by group order (first-seen type
    first), so the result is deterministic.
    """
    keyed = [((j + 0.5) / len(g), gi, name) for gi, g in enumerate(groups) for j, name in enumerate(g)]
    return [name for _pos, _gi, name in sorted(keyed)]


def atomic_to_compositional(tasks: Sequence[Task], interleave: str = "zipper") -> list[str]:
    """Order tasks from atomic to compositional (Section 4.4, Fig. 6b).

    Step 1 (the paper's rule): within each type, rank tasks by decreasing direct reward; ties keep the
    input order. Types are taken in the order in which they first appear in ``tasks``.

    Step 2 (the interleave, left to human judgement in the paper), ``interleave=``:

    - ``"zipper"`` (default): a two-lane zipper. The first two types fill two lanes and the output
      alternates between them, starting with the first type; when a lane runs out it is refilled with
      the next type, and when none is left the other lane finishes alone. On Table S2 with the tasks in
      id order (types room, corridor, hide-and-seek) this gives ids 1, 6, 7, 4, 3, 2, 5, 10, 9, 8:
      room/corridor alternate until the corridors are used up, then room/hide-and-seek alternate. Its
      sequence of types, R C R C R C R H R H, is exactly that of the paper's order (b), 1, 6, 7, 4, 3, 2,
      5, 8, 9, 10. (The paper puts 8 before 10 although task 10 has the higher direct reward, 0.026 vs
      0.019 with standard deviations 0.002 and 0.003, contrary to its own ranking rule; ours follows
      the rule, so only the type pattern, not the ids, can be reproduced.)
    - ``"spread"``: each type's k tasks are given positions (j + 0.5) / k, j = 0..k-1, and all tasks are
      merged by position, ties broken by first-seen type order. This spreads every type evenly over the
      sequence but does NOT reproduce the paper: on Table S2 it gives R C H R R C R H C R.

    How the default was chosen: the paper's pattern puts both hide-and-seek tasks after the last
    corridor task, which no "spread every type over the whole sequence" rule can do (with positions
    (j + c) / k the last corridor task at (2 + c) / 3 precedes the first hide-and-seek task at c / 2 only
    if c > 4). Round-robin over all types (R C H R C H ...) and "most remaining tasks first, never the
    same type twice in a row" (R C R C R H ...) do not match either. The zipper is the simplest rule we
    found that gives the paper's pattern; it is a reconstruction, not the authors' stated procedure.
    Type order matters for it: ordering the types by mean direct reward (room, hide-and-seek, corridor)
    would give R H R H R C R C R C, hence the first-seen rule, which the caller controls via input order.
    """
    if interleave not in INTERLEAVES:
        raise ValueError(f"unknown interleave {interleave!r}; valid: {', '.join(INTERLEAVES)}")
    _check_names(tasks)
    groups = list(_ranked_by_type(tasks).values())
    return _zipper(groups) if interleave == "zipper" else _spread(groups)


def compositional_to_atomic(tasks: Sequence[Task], interleave: str = "zipper") -> list[str]:
    """Order tasks from compositional to atomic (Fig. 6c): the reverse of :func:`atomic_to_compositional`.

    The paper calls its order (c) "the reversed compositional-to-atomic training order", so this is the
    exact reversal of the sequence, not a re-ranking by increasing reward.
    """
    return list(reversed(atomic_to_compositional(tasks, interleave=interleave)))


def by_type(tasks: Sequence[Task], type_order: Sequence[str] | None = None) -> list[str]:
    """Group tasks by type (Fig. 6a): all tasks of one type together, within a type in input order.

    Types come in ``type_order`` if given (it must list every type present, each once; extra names are
    an error too, to catch typos), else in the order in which they first appear in ``tasks``.

    Fig. 6a's order 1, 3, 5, 7, 9, 2, 4, 8, 10, 6 cannot come from the three types of Table S2 (room,
    corridor, hide-and-seek) under any type order, because it separates CorridorBattle (6) from the
    other corridor tasks (2, 4) by the hide-and-seek tasks. It is what this function returns for the
    tasks in id order when CorridorBattle is a type of its own (e.g. the task-name prefix before the
    first '-': Room, Corridor, CorridorBattle, HideNSeek) placed last:
    ``type_order=["room", "corridor", "hide-and-seek", "corridor-battle"]``. That is also the order of
    these four types by decreasing task count (5, 2, 2, 1), ties by first appearance.
    """
    _check_names(tasks)
    present = _types_first_seen(tasks)
    if type_order is None:
        order = present
    else:
        order = list(type_order)
        if len(set(order)) != len(order):
            raise ValueError(f"type_order lists a type more than once: {order}")
        missing = [t for t in present if t not in order]
        unknown = [t for t in order if t not in present]
        if missing or unknown:
            raise ValueError(
                f"type_order must list exactly the task types {present}; missing {missing}, unknown {unknown}"
            )
    return [name for t in order for name, task_type, _reward in tasks if task_type == t]


def order_tasks(
    policy: str,
    tasks: Sequence[Task],
    type_order: Sequence[str] | None = None,
    interleave: str = "zipper",
) -> list[str]:
    """Return task names in training order under a named ordering policy (a curriculum's ``order:``).

    ``"explicit"`` keeps the given order; ``"by-type"`` is :func:`by_type` (uses ``type_order``);
    ``"atomic-to-compositional"`` and ``"compositional-to-atomic"`` are the reward-based orders (use
    ``interleave``) and need a direct reward for every task. An unknown policy is a ValueError listing
    the valid names; duplicate task names are a ValueError under every policy.
    """
    if policy == "explicit":
        _check_names(tasks)
        return [name for name, _type, _reward in tasks]
    if policy == "by-type":
        return by_type(tasks, type_order=type_order)
    if policy == "atomic-to-compositional":
        return atomic_to_compositional(tasks, interleave=interleave)
    if policy == "compositional-to-atomic":
        return compositional_to_atomic(tasks, interleave=interleave)
    raise ValueError(f"unknown ordering policy {policy!r}; valid: {', '.join(POLICIES)}")
