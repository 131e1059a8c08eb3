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


@pytest.mark.parametrize("build, arch", [(build_cnn, "cnn"), (build_dpnet_cnn, "dpnet-cnn")])
@pytest.mark.parametrize("space", [gym.spaces.Box(0, 255, (3, 20, 20), np.uint8),
                                   gym.spaces.Box(0, 5976, (9, 9), np.int16)], ids=["pixels", "glyphs"])
def test_channels_last_features_give_the_nchw_outputs(build, arch, space, monkeypatch) -> None:
    """Image features are channels-last by default (NCHW shape, NHWC strides); the model's outputs and gradients
    are those of plain NCHW features, to float rounding."""
    import learner.models.inputs as inputs

    torch.manual_seed(0)
    model = build({"channels": [8, 8], "hidden": [16]} if arch == "cnn" else {}, space, gym.spaces.Discrete(4))
    high = 255 if space.dtype == np.uint8 else 5976
    obs = torch.randint(0, high, (6, *space.shape)).to(torch.uint8 if space.dtype == np.uint8 else torch.int16)
    adapter = ObservationInput(space, embedding_dim=4)
    assert adapter(obs).is_contiguous(memory_format=torch.channels_last)

    def run() -> tuple[torch.Tensor, list[torch.Tensor]]:
        model.zero_grad()
        out = model(obs)
        (out.policy.square().sum() + out.value.square().sum()).backward()
        return out.policy.detach().clone(), [p.grad.clone() for p in model.parameters() if p.grad is not None]

    logits_cl, grads_cl = run()
    monkeypatch.setattr(inputs, "IMAGE_MEMORY_FORMAT", torch.contiguous_format)
    assert adapter(obs).is_contiguous()
    logits, grads = run()
    torch.testing.assert_close(logits_cl, logits, rtol=1e-5, atol=1e-6)
    assert len(grads) == len(grads_cl)
    for a, b in zip(grads_cl, grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("space", [gym.spaces.Box(0, 255, (3, 20, 20), np.uint8),
                                   gym.spaces.Box(0, 5976, (9, 9), np.int16)], ids=["pixels", "glyphs"])
def test_the_vectorised_fisher_runs_on_channels_last_cnns(space) -> None:
    """EWC's per-state Fisher (``torch.func.vmap``) through a CNN trunk equals the looped reference: vmap
    cannot ask for channels-last, and the adapter leaves the format alone there."""
    from learner.algo.fisher import diagonal_fisher

    torch.manual_seed(1)
    model = build_cnn({"channels": [4, 4], "hidden": [8]}, space, gym.spaces.Discrete(3))
    params = {k: v.detach() for k, v in model.named_parameters()}
    high = 255 if space.dtype == np.uint8 else 5976
    obs = torch.randint(0, high, (5, *space.shape)).to(torch.uint8 if space.dtype == np.uint8 else torch.int16)

    def model_fn(p, x):
        return torch.func.functional_call(model, p, (x,)).policy

    fast = diagonal_fisher(model_fn, params, [obs], vectorise=True, chunk_size=2)
    slow = diagonal_fisher(model_fn, params, [obs], vectorise=False)
    assert fast.keys() == slow.keys()
    for k in fast:
        torch.testing.assert_close(fast[k], slow[k], rtol=1e-4, atol=1e-7)
