"""Growth: a plain network and the DPNet grown from it agree within the claimed bound, and the grown
network's branches train."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import ModelConfigError, build_model
from learner.models.growth import grow_dpnet, growth_deviation_bound, is_branch_key

MLP = ("dpnet-mlp", gym.spaces.Box(-1, 1, (24,), np.float32), {"hidden": [48, 32, 40, 24, 32]})
CNN = ("dpnet-cnn", gym.spaces.Box(0, 5976, (9, 9), np.int64), {"channels": [16, 16, 16], "pool": [3, 2],
                                                                 "hidden": [32], "embedding_dim": 8})




def plain_model(spec, action_space=gym.spaces.Discrete(5), weight_scale: float = 1.0):
    arch, obs, keys = spec
    model = build_model({"arch": arch, **keys, "span": 0, "backbone_gating": False}, obs, action_space)
    with torch.no_grad():  # stand-in for trained weights, at two scales
        for p in model.parameters():
            p.mul_(weight_scale).add_(0.05 * weight_scale * torch.randn_like(p))
    return model


def sample_obs(spec, n: int = 128) -> torch.Tensor:
    return torch.randn(n, 24) if spec[0] == "dpnet-mlp" else torch.randint(0, 5977, (n, 9, 9))


def test_plain_config_is_a_plain_network() -> None:
    for spec in (MLP, CNN):
        stack = plain_model(spec).actor_trunk.stack
        branch_modules = [stack.backbone_gates, stack.dilations, stack.dilation_gates, stack.shortcuts,
                          stack.shortcut_gates, stack.layer_gates]
        assert all(len(m) == 0 for m in branch_modules)


@pytest.mark.parametrize("weight_scale", [1.0, 2.0])
@pytest.mark.parametrize("gating", ["full", "light"])
@pytest.mark.parametrize("spec", [MLP, CNN], ids=["mlp", "cnn"])
def test_grown_outputs_within_claimed_bound(spec, gating: str, weight_scale: float) -> None:
    torch.manual_seed(7)
    plain = plain_model(spec, weight_scale=weight_scale)
    grown = grow_dpnet(plain, {"span": 3, "gating": gating, "backbone_gating": True})
    stack = grown.actor_trunk.stack
    assert len(stack.backbone_gates) == (5 if spec is MLP else 3)
    assert len(stack.shortcuts) > 0 and len(stack.dilations) > 0
    bound = growth_deviation_bound(grown)
    assert 0.05 < bound < 0.25  # defaults: 2 ((1 - 0.99^L) + L * beta), about 0.1 to 0.2
    obs = sample_obs(spec)
    with torch.no_grad():
        a, b = plain(obs), grown(obs)
    for name in ("policy", "value"):
        ya, yb = getattr(a, name), getattr(b, name)
        dev = (ya - yb).abs().max() / ya.abs().max()
        assert dev <= bound, (name, float(dev), bound)
        assert dev > 1e-4  # the gates do act: the grown network is not a copy in disguise


def test_limit_of_the_initialisation_reproduces_the_plain_network() -> None:
    for spec in (MLP, CNN):
        torch.manual_seed(2)
        plain = plain_model(spec)
        init = {"proc_scale": 0.0, "gate_scale": 0.0, "backbone_gate": 1 - 1e-7, "branch_gate": 0.5}
        grown = grow_dpnet(plain, {"span": 2, "gating": "full", "backbone_gating": True, "init": init})
        obs = sample_obs(spec, 16)
        with torch.no_grad():
            torch.testing.assert_close(grown(obs).policy, plain(obs).policy, rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(grown(obs).value, plain(obs).value, rtol=1e-5, atol=1e-5)


def test_weights_are_copied_and_the_plain_model_is_untouched() -> None:
    plain = plain_model(MLP, action_space=gym.spaces.Box(-1, 1, (3,), np.float32))
    before = {k: v.clone() for k, v in plain.state_dict().items()}
    grown = grow_dpnet(plain, {"span": 2, "gating": "light"})
    after = grown.state_dict()
    for key, value in before.items():
        assert torch.equal(after[key], value), key
        assert after[key].data_ptr() != plain.state_dict()[key].data_ptr()  # new tensors, new optimizer
    assert all(is_branch_key(k) for k in after if k not in before)
    assert grown.head == "gaussian" and grown.log_std is not None
    for key, value in plain.state_dict().items():
        assert torch.equal(value, before[key])


def test_training_the_grown_network_moves_the_branches() -> None:
    torch.manual_seed(3)
    plain = plain_model(MLP)
    grown = grow_dpnet(plain, {"span": 3, "gating": "full", "backbone_gating": True})
    branch = {k: p.detach().clone() for k, p in grown.named_parameters() if is_branch_key(k)}
    assert branch
    opt = torch.optim.Adam(grown.parameters(), lr=1e-3)
    obs, target = sample_obs(MLP, 64), torch.randn(64, 5)
    for _ in range(2):
        out = grown(obs)
        loss = ((out.policy - target) ** 2).mean() + (out.value ** 2).mean()
        opt.zero_grad()
        loss.backward()
        for name, p in grown.named_parameters():
            if name in branch:
                assert p.grad is not None and p.grad.abs().sum() > 0, name
        opt.step()
    for name, p in grown.named_parameters():
        if name in branch:
            assert not torch.equal(p.detach(), branch[name]), name


def test_growth_rejects_a_changed_backbone() -> None:
    plain = plain_model(MLP)
    with pytest.raises(ModelConfigError, match="shape"):
        grow_dpnet(plain, {"hidden": [48, 32, 40, 24, 16], "span": 2})
    with pytest.raises(ModelConfigError, match="grow.arch"):
        grow_dpnet(plain, {"arch": "dpnet-cnn"})
