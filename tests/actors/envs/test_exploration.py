"""The new-cells exploration bonus (actors.envs.exploration) against a slow reference, and in LockstepEnvs on
real Corridor-R2 envs: the rewards carry it, the episode returns do not, its extra adds up."""
from __future__ import annotations

import numpy as np
import pytest

from actors.envs.exploration import NewCellsBonus, goal_glyph, seen_cells
from actors.envs.minihack import make_minihack
from actors.envs.tasks import TaskSpecLite, describe_task_set
from actors.vector import LockstepEnvs

TASK = "MiniHack-Corridor-R2-v0"


def _stone() -> int:
    from nle import nethack

    return int(nethack.GLYPH_CMAP_OFF)


def slow_seen(glyph_map: np.ndarray) -> int:
    """Count the non-stone cells one by one."""
    stone = _stone()
    return sum(1 for row in glyph_map.tolist() for g in row if g != stone)


def slow_has_goal(glyph_map: np.ndarray) -> bool:
    """Whether any cell shows the down staircase (NLE's S_dnstair: map symbol 24)."""
    from nle import nethack

    return any(g == nethack.GLYPH_CMAP_OFF + 24 for row in glyph_map.tolist() for g in row)


def test_seen_cells_matches_the_slow_count() -> None:
    rng = np.random.default_rng(0)
    stone = _stone()
    for _ in range(20):
        g = np.where(rng.random((21, 79)) < rng.random(), stone, rng.integers(0, 5000, (21, 79))).astype(np.int16)
        assert seen_cells(g) == slow_seen(g)
    assert seen_cells(np.full((21, 79), stone, np.int16)) == 0


def test_bonus_pays_each_cell_once_per_episode() -> None:
    """beta times the rise of the episode's best count; dips pay nothing; a restart sets a new baseline."""
    stone = _stone()
    maps = [np.full((3, 4), stone, np.int16) for _ in range(2)]
    bonus = NewCellsBonus(maps, 0.5)
    maps[0][0, :2] = 1  # two cells visible at the first observation: no reward for them
    bonus.restart_all()
    assert bonus.best.tolist() == [2, 0]
    maps[0][1, :3] = 7
    maps[1][2, 0] = 9
    assert bonus.reward(0) == pytest.approx(1.5) and bonus.reward(1) == pytest.approx(0.5)
    assert bonus.reward(0) == 0.0  # nothing new
    maps[0][1, 0] = stone  # a dip (5 -> 4 cells) ...
    assert bonus.reward(0) == 0.0
    maps[0][1, 0] = 3  # ... and its recovery pay nothing
    assert bonus.reward(0) == 0.0
    maps[0][2, :] = 4  # four new cells
    assert bonus.reward(0) == pytest.approx(2.0)
    maps[0][:] = stone
    maps[0][0, 0] = 1
    bonus.restart(0)  # new episode: baseline 1, env 1 untouched
    assert bonus.best.tolist() == [1, 1]
    maps[0][0, 1] = 1
    assert bonus.reward(0) == pytest.approx(0.5)
    for beta in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite positive"):
            NewCellsBonus(maps, beta)


def test_goal_seen_ends_the_episode_bonus() -> None:
    """exploration_stop goal_seen: the step that puts the goal on the map is paid, later steps are not; an
    episode that starts with the goal in view earns nothing; a restart without it pays again; never pays on."""
    stone, goal = _stone(), goal_glyph()
    maps = [np.full((3, 4), stone, np.int16) for _ in range(2)]
    gated, plain = NewCellsBonus(maps, 0.5, "goal_seen"), NewCellsBonus(maps[1:], 0.5)
    maps[1][0, 0] = goal  # env 1 starts with the goal in view
    gated.restart_all()
    plain.restart_all()
    assert gated.stopped.tolist() == [False, True]
    maps[0][0, :2] = 1
    maps[1][1, :2] = 1
    assert gated.reward(0) == pytest.approx(1.0) and gated.reward(1) == 0.0
    assert plain.reward(0) == pytest.approx(1.0)  # the same map, never stopped
    maps[0][1, 0], maps[0][1, 1] = goal, 1  # the goal and one more cell appear: this step is still paid
    assert gated.reward(0) == pytest.approx(1.0) and gated.stopped[0]
    maps[0][2, :] = 1
    assert gated.reward(0) == 0.0  # new cells after the goal pay nothing
    maps[1][2, :] = 1
    assert plain.reward(0) == pytest.approx(2.0)
    maps[0][:] = stone
    gated.restart(0)  # a new episode without the goal in view pays again
    assert not gated.stopped[0]
    maps[0][0, 0] = 1
    assert gated.reward(0) == pytest.approx(0.5)
    maps[0][0, 0] = goal  # the goal shows on a cell already seen (a monster left the stairs): no new cell ...
    assert gated.reward(0) == 0.0 and gated.stopped[0]
    maps[0][0, 1] = 1
    assert gated.reward(0) == 0.0  # ... and the bonus has ended all the same
    with pytest.raises(ValueError, match="exploration_stop"):
        NewCellsBonus(maps, 0.5, "goal")


@pytest.mark.parametrize("task, stop", [(TASK, "never"), ("MiniHack-Room-Dark-5x5-v0", "goal_seen")])
def test_lockstep_rewards_carry_the_bonus_and_returns_do_not(task: str, stop: str) -> None:
    """Two LockstepEnvs on the same seeds and actions, with and without the bonus: the same observations and
    episodes; the rewards differ by beta times the new cells counted on a replica's map (until the goal is on
    it, with goal_seen: in a dark room the goal comes into view mid-episode and new cells follow); the extra adds
    up."""
    beta, n, seeds = 0.01, 3, [5, 6, 7]
    plain = LockstepEnvs.from_task(task, "glyph-crop", n, seed=seeds[0], max_episode_steps=150)
    bonused = LockstepEnvs.from_task(task, "glyph-crop", n, seed=seeds[0], max_episode_steps=150,
                                     exploration_bonus=beta, exploration_stop=stop)
    replicas = [make_minihack(task, "glyph-crop", seed=s, max_episode_steps=150) for s in seeds]
    rng = np.random.default_rng(1)
    with plain, bonused:
        np.testing.assert_array_equal(plain.reset(), bonused.reset())
        best, stopped = [], []
        for r in replicas:
            r.reset()
            best.append(slow_seen(r.glyph_map()))
            stopped.append(stop == "goal_seen" and slow_has_goal(r.glyph_map()))
        per_episode = [0.0] * n
        paid = ended_with_bonus = started_stopped = withheld = 0
        for _ in range(400):
            a = rng.integers(0, 8, size=n)
            p, b = plain.step(a), bonused.step(a)
            np.testing.assert_array_equal(p.obs, b.obs)
            expect = np.zeros(n)
            for i, r in enumerate(replicas):
                r.step(int(a[i]))
                cells = slow_seen(r.glyph_map())
                if stopped[i]:
                    withheld += cells > best[i]  # the never-stopping bonus would pay here
                    best[i] = max(best[i], cells)
                    continue
                expect[i] = beta * max(0, cells - best[i])
                best[i] = max(best[i], cells)
                per_episode[i] += expect[i]
                stopped[i] = stop == "goal_seen" and slow_has_goal(r.glyph_map())
            np.testing.assert_allclose(b.reward, (p.reward.astype(np.float64) + expect).astype(np.float32))
            paid += int((expect > 0).sum())
            assert [(e.env_index, e.episode_return, e.length, e.success) for e in p.episodes] == \
                [(e.env_index, e.episode_return, e.length, e.success) for e in b.episodes]
            for e in b.episodes:
                i = e.env_index
                assert e.extras["reward/exploration"] * e.length == pytest.approx(per_episode[i])
                ended_with_bonus += per_episode[i] > 0
                assert "reward/exploration" not in next(x for x in p.episodes if x.env_index == i).extras
                replicas[i].reset()
                best[i], per_episode[i] = slow_seen(replicas[i].glyph_map()), 0.0
                stopped[i] = stop == "goal_seen" and slow_has_goal(replicas[i].glyph_map())
                started_stopped += stopped[i]
    for r in replicas:
        r.close()
    assert paid > 0 and ended_with_bonus > 0  # the run reached both branches
    # goal_seen: episodes that start with the goal in view, and cells seen after it that are not paid
    assert (started_stopped > 0) == (stop == "goal_seen") and (withheld > 0) == (stop == "goal_seen")


def test_bonus_needs_a_glyph_map() -> None:
    env = make_minihack("MiniHack-Room-5x5-v0", "glyph-crop", seed=1, fast=False)
    with pytest.raises(ValueError, match="direct path"):
        LockstepEnvs([env], exploration_bonus=0.01)
    assert env.closed  # the envs it was given are closed, as on any failed construction


def test_quadruped_has_no_map_for_the_bonus() -> None:
    from actors.quadruped_vector import make_vector_envs

    with pytest.raises(ValueError, match="no map"):
        make_vector_envs("dpnet/Go1-Flat-v0", "proprio-scandots", 2, exploration_bonus=0.01)


def test_a_task_off_the_direct_path_is_refused_when_the_run_is_described() -> None:
    """MiniHack-Eat has a reward manager, so its envs keep no glyph map: a curriculum with the bonus is refused
    with the task's name (not in the actors' restart loop); without the bonus the same task set is fine."""
    tasks = [TaskSpecLite("room", "MiniHack-Room-5x5-v0", {}, None), TaskSpecLite("eat", "MiniHack-Eat-v0", {}, None)]
    refused = r"tasks: eat \(MiniHack-Eat-v0\): env.exploration_bonus needs .*reward manager"
    with pytest.raises(ValueError, match=refused):
        describe_task_set(tasks, "glyph-crop", exploration_bonus=0.05)
    assert describe_task_set(tasks, "glyph-crop").union is not None
    describe_task_set(tasks[:1], "glyph-crop", exploration_bonus=0.05)
