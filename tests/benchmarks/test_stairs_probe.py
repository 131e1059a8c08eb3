"""benchmarks/stairs_probe.py: the swing-apex rule against traces worked out by hand, and the rollout's
figures on real MuJoCo robots whose feet are placed where the answer is known."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.stairs_probe import rollout, swing_apexes


def test_swing_apexes_count_only_completed_air_phases_after_a_contact() -> None:
    # before the first contact (the spawn drop) and after the last lift-off nothing counts
    clearance = np.array([0.09, 0.05, 0.00, 0.02, 0.07, 0.04, 0.00, 0.00, 0.03, 0.06, 0.01, 0.00, 0.05, 0.08])
    contact = np.array([0, 0, 1, 0, 0, 0, 1, 1, 0, 0, 0, 1, 0, 0], dtype=bool)
    assert swing_apexes(clearance, contact) == pytest.approx([0.07, 0.06])


def test_swing_apexes_of_a_foot_that_never_lifts_or_never_lands_are_empty() -> None:
    assert swing_apexes(np.zeros(5), np.ones(5, dtype=bool)) == []
    assert swing_apexes(np.full(5, 0.1), np.zeros(5, dtype=bool)) == []


def _still(obs: np.ndarray) -> np.ndarray:
    """A policy that holds the default pose (zero action)."""
    return np.zeros((obs.shape[0], 12), dtype=np.float32)


def test_a_robot_holding_its_pose_stands_on_the_ground_without_edge_contacts() -> None:
    from actors.envs.quadruped import QuadrupedConfig

    r = rollout(_still, QuadrupedConfig(privileged_obs=True), "flat", None, 1.0, agents=2, seed=0, steps=40,
                edge_tol=0.01)
    assert r["crossed"] == 0.0 and r["fell"] == 0.0 and not any(r["fall_causes"].values())
    assert r["still_share_median"] > 0.9  # told 1 m/s, it stands
    assert r["edge_contacts_per_100_steps"] == 0.0  # its feet rest on the ground under them
    assert r["front_swings"] == 0  # no foot leaves the ground
    trace = r["trace"][0]
    # the foot bottom rests on the ground, within its soft contact's sink (~2 cm)
    assert abs(trace["foot_bottom"][-1] - trace["ground"][-1]) < 0.025


def test_on_stairs_the_platform_is_the_reference_and_the_step_height_is_the_levels() -> None:
    from actors.envs.quadruped import QuadrupedConfig

    r = rollout(_still, QuadrupedConfig(privileged_obs=True), "stairs", "up", 1.0, agents=2, seed=0,
                steps=10, edge_tol=0.01)
    assert r["step_height"] == pytest.approx(0.05)
    assert r["steps_climbed_max"] == 0.0  # it never left the platform
    assert r["front_swings"] == 0 and r["swings_below_step"] is None  # no swing, no share
    assert r["front_swing_apex_cm"]["median"] is None
