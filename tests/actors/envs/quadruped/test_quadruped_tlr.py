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
