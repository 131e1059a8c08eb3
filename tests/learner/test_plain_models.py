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


def test_mlp_actor_obs_hides_the_trailing_values_from_the_policy_only() -> None:
    torch.manual_seed(0)
    space, acts = gym.spaces.Box(-1, 1, (7,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
    model = build_model({"arch": "mlp", "hidden": [16, 8], "actor_obs": 5, "value_head_gain": 1.0,
                         "policy_head_gain": 1.0, "normalize_obs": True}, space, acts)
    x = torch.randn(4, 7)
    moved = x.clone()
    moved[:, 5:] += 3.0  # the privileged values change
    a, b = model(x), model(moved)
    assert torch.equal(a.policy, b.policy) and not torch.allclose(a.value, b.value)
    moved = x.clone()
    moved[:, :5] += 3.0
    assert not torch.allclose(model(moved).policy, a.policy)
    for bad, match in (({"actor_obs": 7}, r"\[1, 7\)"), ({"actor_obs": 0}, r"\[1, 7\)"),
                       ({"actor_obs": 2.5}, "integer"), ({"actor_obs": 3, "shared_trunk": True}, "shared_trunk")):
        with pytest.raises(ModelConfigError, match=match):
            build_model({"arch": "mlp", "hidden": [8], **bad}, space, acts)
