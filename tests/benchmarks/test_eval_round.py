"""benchmarks/eval_round.py plays the quick curriculum's evaluation jobs for real, one task after another and
in one job, and reports the figures of what it played."""
from __future__ import annotations

import pytest

from benchmarks.eval_round import NETWORKS, make_run, round_cost

pytestmark = pytest.mark.timeout(300)


def test_a_round_of_two_rooms_alone_and_in_one_job() -> None:
    run = make_run(NETWORKS["plain twin"], final=False)
    assert run.controller.eval_round_episodes == 5 and len(run.cfg.tasks) == 10  # the quick config's round
    rooms = ("Room-Random-5x5", "Room-Dark-5x5")
    alone = round_cost(run, False, rooms)
    together = round_cost(run, True, rooms)
    assert set(alone["per_task_s"]) == set(rooms) and "per_task_s" not in together
    for r in (alone, together):
        # 10 environments a task (5 episodes in each of two modes), each playing one episode of at most 100
        assert 2 * 10 <= r["env_steps"] <= 2 * 10 * 100
        assert r["build_s"] > 0 and r["play_s"] > 0 and r["wall_s"] == r["build_s"] + r["play_s"]
    spares: dict = {}
    round_cost(run, True, rooms, spares)
    again = round_cost(run, True, rooms, spares)  # the next round, on the environments the last one left
    assert again["reused"] == 2 and 2 * 10 <= again["env_steps"] <= 2 * 10 * 100
    for t in spares.values():
        t.close()
    assert make_run(None, final=True).controller.eval_round_episodes == 20  # the final round's count
