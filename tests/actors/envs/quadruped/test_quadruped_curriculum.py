"""Terrain and command curricula of the quadruped batch (actors/envs/quadruped/curriculum.py)."""
import numpy as np
import pytest

from actors.envs.quadruped.commands import CommandConfig
from actors.envs.quadruped.curriculum import (CommandCurriculum, TerrainCurriculum, next_levels, parkour_moves,
                                              walking_moves, widen_commands)


def _slow_walking(level, distance, tile_length, cmd, episode_s, num_levels, top):
    """legged_gym's _update_terrain_curriculum, one robot at a time."""
    up = distance > tile_length / 2
    down = (not up) and distance < np.hypot(*cmd) * episode_s * 0.5
    new = level + (1 if up else 0) - (1 if down else 0)
    if new >= num_levels:
        new = None if top == "random" else num_levels - 1
    return max(new, 0) if new is not None else None


@pytest.mark.parametrize("top", ["random", "saturate"])
def test_walking_promotion_and_demotion_match_a_slow_reference(top: str) -> None:
    rng = np.random.default_rng(5)
    n, num_levels = 400, 10
    levels = rng.integers(0, num_levels, n)
    distance = rng.uniform(0, 8, n)
    cmd = rng.uniform(-1, 1, (n, 2))
    up, down = walking_moves(distance, 8.0, cmd, 20.0)
    new = next_levels(levels, up, down, num_levels, np.random.default_rng(0), top)
    for i in range(n):
        want = _slow_walking(levels[i], distance[i], 8.0, cmd[i], 20.0, num_levels, top)
        if want is None:  # wrapped past the top: a random level
            assert levels[i] == num_levels - 1 and 0 <= new[i] < num_levels
        else:
            assert new[i] == want, (i, levels[i], distance[i], cmd[i])
    assert up.any() and down.any() and (~up & ~down).any()


def _slow_parkour(walked, speed, episode_s, success):
    """Extreme Parkour's rule, one robot at a time: up past 0.8 of speed x time (or at the finish line),
    down under 0.4 of it."""
    asked = speed * episode_s
    up = success or walked > 0.8 * asked
    return up, (not up) and walked < 0.4 * asked


def test_parkour_moves_match_a_slow_reference_and_scale_with_the_speed() -> None:
    rng = np.random.default_rng(7)
    n = 400
    speed = rng.uniform(0.3, 0.8, n)
    walked = rng.uniform(-1.0, 17.0, n)
    success = rng.random(n) < 0.1
    up, down = parkour_moves(walked, speed, 20.0, success)
    for i in range(n):
        assert (up[i], down[i]) == _slow_parkour(walked[i], speed[i], 20.0, success[i]), i
    assert up.any() and down.any() and (~up & ~down).any() and (success & (walked < 3)).any()
    # a robot told 0.3 m/s that walked 5.9 m of a 13 m hurdle course did as told: it goes up, where a rule
    # on the fraction of the course alone (< 0.5) would send it down; a fast one that walked as far goes down
    up, down = parkour_moves(np.array([5.9, 5.9]), np.array([0.3, 0.8]), 20.0, np.array([False, False]))
    assert up.tolist() == [True, False] and down.tolist() == [False, True]
    new = next_levels(np.array([3, 0, 9]), np.array([True, False, True]), np.array([False, True, False]), 10,
                      np.random.default_rng(0), "saturate")
    assert new.tolist() == [4, 0, 9]  # no level below the first, none above the last


def test_terrain_curriculum_is_seeded_and_bounded() -> None:
    a, b = TerrainCurriculum(50, 2, 10, 4, seed=3), TerrainCurriculum(50, 2, 10, 4, seed=3)
    assert np.array_equal(a.level, b.level) and a.level.max() <= 4
    assert np.array_equal(a.tiles() % 10, a.level) and set(a.tiles() // 10) == {0, 1}
    with pytest.raises(ValueError):
        TerrainCurriculum(5, 1, 10, 10, seed=0)


def test_command_ranges_widen_only_when_tracking_is_good() -> None:
    cur = CommandCurriculum(step=0.5, threshold=0.8)
    start = CommandConfig(lin_vel_x=(0.0, 0.5), lin_vel_y=(0.0, 0.0), yaw_rate=(0.0, 0.0))
    assert widen_commands(start, cur, 0.79, 0.5) == start
    wide = widen_commands(start, cur, 0.81, 0.5)
    assert wide.lin_vel_x == (-0.5, 1.0) and wide.lin_vel_y == (-0.5, 0.5) and wide.yaw_rate == (0.0, 0.0)
    wider = widen_commands(widen_commands(wide, cur, 0.9, 0.9), cur, 0.9, 0.9)
    assert wider.lin_vel_x == (-1.0, 1.0) and wider.yaw_rate == (-1.0, 1.0)  # saturate at the limits
    assert CommandCurriculum.from_kwargs(False) is None and CommandCurriculum.from_kwargs(True) == CommandCurriculum()


def test_batch_reports_levels_and_moves_robots() -> None:
    """A batch with the curriculum: a rows x levels world, robots move at their episode ends, extras report."""
    from actors.quadruped_vector import BatchedQuadrupedEnvs

    kw = {"terrain_curriculum": True, "curriculum_levels": 5, "max_init_level": 2, "tiles": [1, 5],
          "curriculum_top": "saturate"}
    envs = BatchedQuadrupedEnvs("dpnet/Go1-Flat-v0", 6, kw, seed=1, max_episode_steps=5)
    assert envs.batch.terrain.levels.shape == (1, 5) and envs.batch.env_tile.max() <= 2
    envs.reset()
    before = envs.batch.curriculum.level.copy()
    eps = []
    for _ in range(5):
        eps += envs.step(np.zeros((6, 12))).episodes
    assert len(eps) == 6 and all("curriculum/terrain_level" in e.extras for e in eps)
    assert np.all(envs.batch.curriculum.level <= before)  # standing still never moves a robot up
    envs.close()


def test_terrain_level_reaches_the_learner_metrics() -> None:
    from learner.run.episode_stats import EpisodeStats
    from protocol.episodes import EpisodeStat

    stat = EpisodeStat.from_wire({"task": "Flat", "return": 1.0, "length": 5, "success": False, "mode": "train",
                                  "extras": {"curriculum/terrain_level": 3.0, "progress": 0.2}})
    stats = EpisodeStats(10)
    stats.add(stat)
    m = stats.metrics()
    assert m["curriculum/terrain_level/Flat"] == 3.0 and m["train/Flat/progress"] == 0.2
