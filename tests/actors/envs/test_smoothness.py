"""Tests for actors.envs.smoothness: the second-difference action penalty and its per-env tracker."""

from __future__ import annotations

import numpy as np
import pytest

from actors.envs.smoothness import SmoothnessTracker, smoothness_penalty


def test_penalty_by_hand() -> None:
    # (3 - 2*1 + 0)^2 + (0 - 2*1 + 1)^2 = 1 + 1
    assert smoothness_penalty([3.0, 0.0], [1.0, 1.0], [0.0, 1.0]) == pytest.approx(2.0)
    # a constant velocity (linear ramp) has zero acceleration
    assert smoothness_penalty([3.0], [2.0], [1.0]) == 0.0
    batch = smoothness_penalty(np.array([[1.0, 0.0], [0.0, 1.0]]), np.zeros((2, 2)), np.array([[0.0, 0.0], [0.0, 1.0]]))
    np.testing.assert_allclose(batch, [1.0, 4.0])
    # bound for probability vectors: a, b, a one-hot gives the maximum 8
    assert smoothness_penalty([1.0, 0.0], [0.0, 1.0], [1.0, 0.0]) == pytest.approx(8.0)


def test_tracker_hand_computation_with_reset() -> None:
    tr = SmoothnessTracker(num_envs=2, action_dim=1)
    seq = [np.array([[1.0], [0.0]]), np.array([[2.0], [1.0]]), np.array([[4.0], [1.0]]),
           np.array([[4.0], [3.0]]), np.array([[5.0], [0.0]]), np.array([[9.0], [2.0]])]
    got = []
    for t, a in enumerate(seq):
        if t == 3:
            tr.reset([0])  # env 0 starts a new episode with the action at t=3
        got.append(tr.reward(a))
    got = np.stack(got)
    # env 0: t0, t1 no history -> 0; t2: -(4-4+1)^2=-1; reset: t3, t4 -> 0; t5: -(9-10+4)^2=-9
    np.testing.assert_allclose(got[:, 0], [0.0, 0.0, -1.0, 0.0, 0.0, -9.0])
    # env 1 never reset: t2: -(1-2+0)^2=-1; t3: -(3-2+1)^2=-4; t4: -(0-6+1)^2=-25; t5: -(2-0+3)^2=-25
    np.testing.assert_allclose(got[:, 1], [0.0, 0.0, -1.0, -4.0, -25.0, -25.0])


def test_reset_with_boolean_mask_and_probabilities() -> None:
    tr = SmoothnessTracker(num_envs=3, action_dim=2)
    p = np.array([[0.5, 0.5], [1.0, 0.0], [0.2, 0.8]])
    q = np.array([[0.9, 0.1], [0.0, 1.0], [0.2, 0.8]])
    tr.reward(p)
    tr.reward(q)
    tr.reset(np.array([False, True, False]))
    r = tr.reward(p)
    want0 = -smoothness_penalty(p[0], q[0], p[0])
    np.testing.assert_allclose(r, [want0, 0.0, 0.0])
    assert want0 < 0


def test_shape_errors() -> None:
    tr = SmoothnessTracker(2, 3)
    with pytest.raises(ValueError, match="shape"):
        tr.reward(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="mask"):
        tr.reset(np.array([True]))
    with pytest.raises(ValueError):
        SmoothnessTracker(0, 1)
