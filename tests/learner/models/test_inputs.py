"""The one observation adapter and head rule shared by the plain and DPNet models."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models.dpnet import build_dpnet_cnn
from learner.models.errors import ModelConfigError
from learner.models.inputs import ObservationInput, head_for
from learner.models.plain import build_cnn, build_mlp


def test_glyphs_are_embedded_channels_first() -> None:
    adapter = ObservationInput(gym.spaces.Box(0, 5976, (3, 4), np.int16), embedding_dim=5, num_embeddings=10)
    obs = torch.randint(0, 10, (2, 3, 4), dtype=torch.int16)
    out = adapter(obs)
    assert adapter.kind == "glyphs" and adapter.out_shape == (5, 3, 4) and out.shape == (2, 5, 3, 4)
    w = adapter.embed.weight.detach()
    for n, y, x in [(0, 0, 0), (1, 2, 3), (1, 1, 2)]:
        torch.testing.assert_close(out[n, :, y, x], w[int(obs[n, y, x])])


def test_pixels_are_scaled_and_floats_pass() -> None:
    pixels = ObservationInput(gym.spaces.Box(0, 255, (3, 2, 2), np.uint8), embedding_dim=0)
    obs = torch.tensor([[[[0, 255], [51, 102]]] * 3], dtype=torch.uint8)
    torch.testing.assert_close(pixels(obs), obs.float() / 255.0)
    floats = ObservationInput(gym.spaces.Box(-1, 1, (7,), np.float32), embedding_dim=0)
    x = torch.randn(4, 7)
    assert floats.kind == "float" and floats.out_shape == (7,)
    torch.testing.assert_close(floats(x), x)


@pytest.mark.parametrize("build, arch", [(build_cnn, "cnn"), (build_dpnet_cnn, "dpnet-cnn")])
def test_cnns_reject_flat_vectors_by_arch(build, arch) -> None:
    with pytest.raises(ModelConfigError, match=f"model: {arch} needs"):
        build({}, gym.spaces.Box(-1, 1, (9,), np.float32), gym.spaces.Discrete(3))


def test_mlp_reads_any_float_shape() -> None:
    model = build_mlp({"hidden": [8]}, gym.spaces.Box(-1, 1, (2, 3), np.float32), gym.spaces.Discrete(3))
    assert model(torch.zeros(5, 2, 3)).policy.shape == (5, 3)


def test_head_for() -> None:
    assert head_for(gym.spaces.Discrete(8)) == ("categorical", 8)
    assert head_for(gym.spaces.Box(-1, 1, (12,), np.float32)) == ("gaussian", 12)
    with pytest.raises(ModelConfigError, match="unsupported action space"):
        head_for(gym.spaces.Box(-1, 1, (2, 2), np.float32))
