"""The plain baselines: the peers' glyph CNN exactly, and the MLP's bounded Gaussian mean."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import ModelConfigError, build_model

GLYPHS = gym.spaces.Box(0, 5976, (9, 9), np.int16)


def test_cnn_defaults_are_the_peers_213k_model() -> None:
    model = build_model({"arch": "cnn"}, GLYPHS, gym.spaces.Discrete(8))
    assert sum(p.numel() for p in model.parameters()) == 213_209  # shared/peers/README.md
    out = model(torch.randint(0, 5976, (5, 9, 9), dtype=torch.int16))
    assert out.policy.shape == (5, 8) and out.value.shape == (5,) and out.log_std is None


def test_mlp_mean_limit_bounds_the_gaussian_mean() -> None:
    torch.manual_seed(0)
    space = gym.spaces.Box(-1, 1, (4,), np.float32)
    model = build_model({"arch": "mlp", "hidden": [8], "mean_limit": 0.5}, space, gym.spaces.Box(-1, 1, (3,), np.float32))
    out = model(torch.randn(64, 4) * 1000)  # huge inputs saturate the head
    assert out.policy.abs().max() <= 0.5 and out.policy.abs().max() > 0.4
    free = build_model({"arch": "mlp", "hidden": [8]}, space, gym.spaces.Box(-1, 1, (3,), np.float32))
    assert free(torch.randn(64, 4) * 1000).policy.abs().max() > 1.0
    with pytest.raises(ModelConfigError, match="model.mean_limit"):
        build_model({"arch": "mlp", "mean_limit": 1.0}, space, gym.spaces.Discrete(3))
