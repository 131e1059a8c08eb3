"""Terrain level reached: the 90% / 75% rule on synthetic crossings, edge cases and the evaluation grid."""

from __future__ import annotations

import numpy as np
import pytest

from actors.envs.quadruped.tlr import evaluate_tlr, evaluation_grid, terrain_level_reached


def _agents(pass_rates: dict[float, float], n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """n agents per level; a fraction ``rate`` of them crosses 80% of the tile, the rest 50%."""
    diff, prog = [], []
    for level, rate in pass_rates.items():
        k = int(round(rate * n))
        diff += [level] * n
        prog += [0.8] * k + [0.5] * (n - k)
    return np.array(diff), np.array(prog)


def test_highest_level_with_ninety_percent_past_three_quarters() -> None:
    rates = {1.0: 1.0, 2.0: 1.0, 3.0: 0.95, 4.0: 0.9, 5.0: 0.85, 6.0: 0.2}
    rates.update({float(k): 0.0 for k in range(7, 11)})
    assert terrain_level_reached(*_agents(rates)) == 4.0  # exactly 90% passes, 85% does not


def test_distance_threshold_is_strict_and_configurable() -> None:
    diff = np.full(10, 3.0)
    assert terrain_level_reached(diff, np.full(10, 0.75)) == 0.0  # "more than 75%"
    assert terrain_level_reached(diff, np.full(10, 0.7501)) == 3.0
    assert terrain_level_reached(diff, np.full(10, 0.6), distance_fraction=0.5) == 3.0
    assert terrain_level_reached(diff, np.r_[np.ones(7), np.zeros(3)], success_fraction=0.7) == 3.0
    assert terrain_level_reached(diff, np.r_[np.ones(7), np.zeros(3)]) == 0.0


def test_edge_cases_none_all_gaps_and_consecutive() -> None:
    levels = {float(k): 0.0 for k in range(1, 11)}
    assert terrain_level_reached(*_agents(levels)) == 0.0  # no level passed
    assert terrain_level_reached(*_agents({float(k): 1.0 for k in range(1, 11)})) == 10.0  # all passed
    holes = {1.0: 1.0, 2.0: 0.5, 3.0: 1.0, 4.0: 0.0}
    assert terrain_level_reached(*_agents(holes)) == 3.0  # literal highest level
    assert terrain_level_reached(*_agents(holes), consecutive=True) == 1.0
    diff, prog = _agents({1.0: 1.0, 2.0: 1.0})
    assert terrain_level_reached(diff, prog) == 2.0  # levels without agents cannot pass
    assert terrain_level_reached([], []) == 0.0
    with pytest.raises(ValueError):
        terrain_level_reached([1.0, 2.0], [0.9])


def test_evaluation_grid_layout() -> None:
    tmap = evaluation_grid("gap", rows=3, cols=10, seed=0)
    assert tmap.levels.shape == (3, 10)
    np.testing.assert_allclose(tmap.levels[0], np.arange(1.0, 11.0))
    np.testing.assert_array_equal(tmap.levels[0], tmap.levels[2])
    assert not np.array_equal(tmap.tile(0, 4).height, tmap.tile(1, 4).height)  # random details per row


def test_evaluate_tlr_rollout_counts_agents_per_level() -> None:
    calls = []

    def still(obs: np.ndarray) -> np.ndarray:
        calls.append(obs.shape)
        return np.zeros((len(obs), 12))

    result = evaluate_tlr(still, "flat", num_agents=12, rows=2, cols=3, max_steps=5)
    assert calls[0] == (12, 921) and len(calls) == 5
    np.testing.assert_allclose(sorted(result.success_rate), [1.0, 5.5, 10.0])
    assert np.bincount(np.searchsorted([1.0, 5.5, 10.0], result.difficulties)).tolist() == [4, 4, 4]
    assert result.tlr == 0.0 and np.all(result.progress < 0.1)  # standing still crosses nothing


def _random_policy(scale: float | np.ndarray):
    """A fixed random linear policy; ``scale`` [n] per robot gives robots of different strengths."""
    w = np.random.default_rng(0).normal(0.0, 1.0, (921, 12)).astype(np.float32) / 30
    scale = np.asarray(scale, dtype=np.float32).reshape(-1, 1)

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.tanh(obs @ w) * scale

    return policy


# gap: every parkour robot is told one speed, so the robots of a uniform policy behave alike and levels are
# decided together at the end; robots of five strengths (0..8) cross, stand or fall at different times
_MIXED = 8.0 * ((np.arange(60) * 7) % 5) / 4.0


@pytest.mark.parametrize("terrain, scale, distance", [("stairs", 4.0, 0.01), ("gap", _MIXED, 0.003)])
def test_early_exit_gives_the_full_rollouts_tlr(terrain: str, scale, distance: float) -> None:
    """Stopping decided levels and finished robots changes nothing: same TLR and same pass/fail per level.

    A fixed random policy; the thresholds are scaled to what it does within a 4 s episode, so that
    levels are decided both ways (enough robots crossed; too many fell) before the end."""
    from actors.envs.quadruped.config import QuadrupedConfig

    kw = dict(num_agents=60, config=QuadrupedConfig(episode_length_s=4.0), distance_fraction=distance,
              success_fraction=0.5)
    fast = evaluate_tlr(_random_policy(scale), terrain, early_exit=True, **kw)
    full = evaluate_tlr(_random_policy(scale), terrain, early_exit=False, **kw)
    assert fast.tlr == full.tlr
    passed = {lv: r >= 0.5 for lv, r in full.success_rate.items()}
    assert {lv: r >= 0.5 for lv, r in fast.success_rate.items()} == passed
    assert 0 < sum(passed.values()) < len(passed) and fast.robot_steps < 0.7 * full.robot_steps
    assert min(fast.decided_step.values()) < max(full.decided_step.values())  # some level stopped early


def test_column_world_holds_the_grids_tiles() -> None:
    from actors.envs.quadruped.terrain_map import build_terrain_map

    grid = evaluation_grid("hurdle", rows=3, cols=10, seed=3)
    column = build_terrain_map("hurdle", np.full((3, 1), grid.levels[0, 6]), seed=3, key_offset=(0, 6))
    for r in range(3):
        np.testing.assert_array_equal(column.tile(r, 0).height, grid.tile(r, 6).height)


@pytest.mark.parametrize("speed", [0.6, 1.0])
def test_eval_tlr_commands_the_walking_speed_it_is_given(speed: float) -> None:
    """`dpnet eval-tlr --speed V` puts V m/s forward (no sideways, no turning) into every walking robot's
    observation, and the parser refuses a speed outside (0, 5]."""
    import argparse

    from actors.envs.quadruped.config import QuadrupedConfig
    from actors.envs.quadruped.observations import OBS_LAYOUT
    from deploy.eval_tlr import _one_terrain, add_parser, main

    start, size = OBS_LAYOUT["commands"]
    seen = []

    def still(obs: np.ndarray) -> np.ndarray:
        seen.append(obs[:, start:start + size].copy())
        return np.zeros((len(obs), 12))

    _, res = _one_terrain("slope", 6, 0, 3, True, (still, QuadrupedConfig(), "test"), speed)
    commands = np.concatenate(seen)
    np.testing.assert_allclose(commands, np.tile([2.0 * speed, 0.0, 0.0], (len(commands), 1)), atol=1e-6)
    assert res["tlr"] == 0.0

    sub = argparse.ArgumentParser().add_subparsers()
    add_parser(sub)
    parser = sub.choices["eval-tlr"]
    assert parser.parse_args(["run"]).speed == 1.0
    with pytest.raises(ValueError, match="--speed"):
        main(parser.parse_args(["run", "--speed", "0"]))


@pytest.mark.parametrize("speed", [None, 0.5])
def test_eval_tlr_gives_every_parkour_robot_one_speed(speed) -> None:
    """On a parkour terrain every robot is told the same forward speed (default: the top of the training
    range), so a level's crossings do not depend on who drew a slow command; the CLI records it and refuses
    a speed outside (0, 5]."""
    import argparse

    from actors.envs.quadruped.config import QuadrupedConfig
    from actors.envs.quadruped.observations import OBS_LAYOUT
    from deploy.eval_tlr import _one_terrain, add_parser, main

    start, _ = OBS_LAYOUT["commands"]
    seen = []

    def still(obs: np.ndarray) -> np.ndarray:
        seen.append(obs[:, start].copy())
        return np.zeros((len(obs), 12))

    cfg = QuadrupedConfig()
    _one_terrain("hurdle", 12, 0, 3, True, (still, cfg, "test"), 1.0, speed)
    want = cfg.commands.parkour_speed[1] if speed is None else speed
    np.testing.assert_allclose(np.concatenate(seen), 2.0 * want, atol=1e-6)  # lin_vel obs scale 2.0

    sub = argparse.ArgumentParser().add_subparsers()
    add_parser(sub)
    parser = sub.choices["eval-tlr"]
    assert parser.parse_args(["run"]).parkour_speed is None
    with pytest.raises(ValueError, match="--parkour-speed"):
        main(parser.parse_args(["run", "--parkour-speed", "-1"]))
