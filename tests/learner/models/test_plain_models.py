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
    for bad, match in (({"actor_obs": 8}, "model.actor_obs"), ({"actor_obs": 0}, "model.actor_obs"),
                       ({"actor_obs": 2.5}, "model.actor_obs"), ({"critic_obs": [[0, 3], [2, 5]]}, "non-overlapping"),
                       ({"critic_obs": [[3, 3]]}, "model.critic_obs"), ({"actor_obs": [0, 3]}, "model.actor_obs"),
                       ({"actor_obs": 3, "shared_trunk": True}, "shared_trunk"),
                       ({"actor_obs": 3, "hidden": []}, "hidden layer")):
        with pytest.raises(ModelConfigError, match=match):
            build_model({"arch": "mlp", "hidden": [8], **bad}, space, acts)


def test_mlp_obs_ranges_pick_the_listed_values_for_each_trunk() -> None:
    torch.manual_seed(0)
    space, acts = gym.spaces.Box(-1, 1, (9,), np.float32), gym.spaces.Box(-1, 1, (2,), np.float32)
    model = build_model({"arch": "mlp", "hidden": [16], "actor_obs": [[6, 8], [1, 3]], "critic_obs": [[2, 9]],
                         "value_head_gain": 1.0, "policy_head_gain": 1.0}, space, acts)
    assert model.actor_trunk.body[1].index.tolist() == [6, 7, 1, 2]
    assert model.actor_trunk.body[2].in_features == 4 and model.critic_trunk.body[2].in_features == 7
    x = torch.randn(5, 9)
    base = model(x)
    for k in range(9):
        moved = x.clone()
        moved[:, k] += 2.0
        out = model(moved)
        assert torch.equal(out.policy, base.policy) == (k not in (1, 2, 6, 7)), k
        assert torch.equal(out.value, base.value) == (k < 2), k
    # the selections are rebuilt from the config, not stored: checkpoints keep the plain layout
    assert not any("index" in k for k in model.state_dict())
