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

MODELS = Path(__file__).resolve().parents[2] / "curricula" / "models"


@pytest.mark.parametrize("name, obs_space, action_space", [
    ("minihack-quick-glyph.yaml", gym.spaces.Box(0, 5976, (9, 9), np.int16), gym.spaces.Discrete(8)),
    ("locomotion-quick-mlp.yaml", gym.spaces.Box(-1, 1, (921,), np.float32), gym.spaces.Box(-1, 1, (12,), np.float32)),
])
def test_outputs_depend_on_the_input_at_init(name, obs_space, action_space) -> None:
    torch.manual_seed(0)
    cfg = yaml.safe_load((MODELS / name).read_text())["model"]
    model = build_model(cfg, obs_space, action_space)
    obs = torch.as_tensor(np.stack([obs_space.sample() for _ in range(64)]))
    with torch.no_grad():
        out = model(obs)
    assert out.policy.std(0).mean() > 0.01
    assert out.value.std() > 1e-3
