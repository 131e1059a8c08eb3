"""At initialisation a DPNet's policy must depend on its input: with PyTorch's default initialisation
the 6-convolution DPNet-CNN produced logits that varied by ~4e-4 across observations and did not learn."""
from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

from learner.models import build_model

MODELS = Path(__file__).resolve().parents[3] / "curricula" / "models"


@pytest.mark.parametrize("name, obs_space, action_space", [
    ("minihack-quick-glyph.yaml", gym.spaces.Box(0, 5976, (9, 9), np.int16), gym.spaces.Discrete(8)),
    ("locomotion-quick-mlp.yaml", gym.spaces.Box(-1, 1, (921,), np.float32), gym.spaces.Box(-1, 1, (12,), np.float32)),
])
def test_outputs_depend_on_the_input_at_init(name, obs_space, action_space) -> None:
    torch.manual_seed(0)
    cfg = yaml.safe_load((MODELS / name).read_text())["model"]
    cfg["policy_head_gain"] = cfg["value_head_gain"] = None  # the trunks' signal; the default Gaussian heads
    # (small policy head, zero value head) are tested below
    model = build_model(cfg, obs_space, action_space)
    obs = torch.as_tensor(np.stack([obs_space.sample() for _ in range(64)]))
    with torch.no_grad():
        out = model(obs)
    assert out.policy.std(0).mean() > 0.01
    assert out.value.std() > 1e-3


@pytest.mark.parametrize("arch", ["mlp", "dpnet-mlp"])
def test_default_gaussian_head_starts_near_zero_but_input_dependent(arch) -> None:
    torch.manual_seed(0)
    obs_space = gym.spaces.Box(-3, 3, (40,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (12,), np.float32)
    small = build_model({"arch": arch, "hidden": [64, 64]}, obs_space, action_space)
    big = build_model({"arch": arch, "hidden": [64, 64], "policy_head_gain": None}, obs_space, action_space)
    obs = torch.as_tensor(np.stack([obs_space.sample() for _ in range(64)]))
    with torch.no_grad():
        m_small, m_big = small(obs).policy, big(obs).policy
    assert torch.allclose(small.policy_head.bias, torch.zeros(12))
    assert m_small.abs().max() < 0.1 < m_big.abs().max()
    assert m_small.std(0).mean() > 1e-4  # still a function of the input
    with torch.no_grad():
        assert torch.count_nonzero(small(obs).value) == 0  # zero value head: a constant critic at init


def test_policy_head_gain_is_validated() -> None:
    from learner.models.errors import ModelConfigError

    obs_space = gym.spaces.Box(-1, 1, (8,), np.float32)
    for arch in ("mlp", "dpnet-mlp"):
        with pytest.raises(ModelConfigError, match="policy_head_gain"):
            build_model({"arch": arch, "policy_head_gain": -1}, obs_space, gym.spaces.Discrete(3))
