"""Initialisation (Sec. 3.2): processing outputs near zero, backbone gates near one, branch gates near zero."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import build_model

MLP = ({"arch": "dpnet-mlp", "hidden": [64, 48, 32], "span": 3}, gym.spaces.Box(-1, 1, (20,), np.float32))
CNN = ({"arch": "dpnet-cnn", "channels": [8, 8, 8], "pool": [3, 2], "hidden": [16], "span": 2},
       gym.spaces.Box(0, 255, (3, 12, 12), np.uint8))




def stack_inputs(stack, n: int = 64) -> list[torch.Tensor]:
    """Unit-scale random features F_0..F_L (as the modules see them)."""
    return [torch.randn(n, *shape).abs() if len(shape) == 3 else torch.randn(n, *shape) for shape in stack.shapes]


@pytest.mark.parametrize("gating", ["full", "light"])
@pytest.mark.parametrize("spec", [MLP, CNN], ids=["mlp", "cnn"])
def test_default_initialisation(spec, gating: str) -> None:
    torch.manual_seed(0)
    cfg, obs = spec
    stack = build_model({**cfg, "gating": gating}, obs, gym.spaces.Discrete(4)).actor_trunk.stack
    reference = build_model({**cfg, "gating": gating, "init": {"proc_scale": 1.0}}, obs,
                            gym.spaces.Discrete(4)).actor_trunk.stack
    F = stack_inputs(stack)
    with torch.no_grad():
        procs = [(stack.dilations[j], reference.dilations[j], F[j]) for j in range(len(stack.dilations))]
        procs += [(stack.shortcuts[k], reference.shortcuts[k], F[int(k.split("_")[0])]) for k in stack.shortcuts]
        assert len(procs) > 0
        for mod, ref, x in procs:
            out, ref_out = mod(x).abs().mean(), ref(x).abs().mean()
            assert out < 0.02 * ref_out and out < 0.01  # ~proc_scale of a default-initialised module
        for i, g in enumerate(stack.backbone_gates, start=1):
            assert (g(F[i - 1]) - 0.99).abs().max() < 0.003
        branch_gates = [*stack.dilation_gates, *stack.shortcut_gates.values(), *stack.layer_gates]
        assert len(branch_gates) > 0
        for g in branch_gates:
            inputs = [x for x in F if x.shape[1] == g.net[0].in_features]
            assert (g(inputs[0]) - 0.01).abs().max() < 0.001


def test_initial_values_are_configurable() -> None:
    torch.manual_seed(0)
    cfg, obs = MLP
    init = {"proc_scale": 0.5, "gate_scale": 0.0, "backbone_gate": 0.9, "branch_gate": 0.25}
    model = build_model({**cfg, "gating": "full", "init": init}, obs, gym.spaces.Discrete(4))
    torch.manual_seed(0)
    default = build_model({**cfg, "gating": "full"}, obs, gym.spaces.Discrete(4))
    x = torch.randn(32, 20)
    out, out_default = model(x, record=True), default(x, record=True)
    for layer, layer_default in zip(out.record["dpnet"], out_default.record["dpnet"]):
        torch.testing.assert_close(layer.backbone.gate, torch.full((32,), 0.9))
        torch.testing.assert_close(layer.self_dilation.gate, torch.full((32,), 0.25))
        for s, s_default in zip(layer.shortcuts, layer_default.shortcuts):
            torch.testing.assert_close(s.gate, torch.full((32,), 0.25))
            ratio = s.abs_mean.mean() / s_default.abs_mean.mean()
            assert 20 < ratio < 80  # proc_scale 0.5 vs 0.01 (features differ a little: other gates)


def test_gaussian_head_log_std_parameter() -> None:
    cfg, obs = MLP
    model = build_model({**cfg, "init_log_std": -0.5}, obs, gym.spaces.Box(-1, 1, (6,), np.float32))
    out = model(torch.randn(3, 20))
    assert model.head == "gaussian" and model.num_actions == 6
    assert out.policy.shape == (3, 6) and out.value.shape == (3,)
    assert isinstance(model.log_std, torch.nn.Parameter) and out.log_std is model.log_std
    torch.testing.assert_close(out.log_std.detach(), torch.full((6,), -0.5))


@pytest.mark.parametrize("arch, obs_space", [
    ("dpnet-cnn", gym.spaces.Box(0, 255, (3, 12, 12), np.uint8)),
    ("dpnet-mlp", gym.spaces.Box(-1, 1, (64,), np.float32)),
])
def test_backbone_init_kaiming_or_pytorch_default(arch, obs_space) -> None:
    """Kaiming normal has std sqrt(2 / fan_in) and zero bias; PyTorch's default is U(+-1/sqrt(fan_in))
    (std 1/sqrt(3 fan_in)) with a non-zero bias; branches and gates are initialised alike in both."""
    cfg = {"arch": arch, "span": 1}
    if arch == "dpnet-cnn":
        cfg.update(channels=[64, 64], block_convs=1, hidden=[64])
    else:
        cfg.update(hidden=[256, 256])
    stds = {}
    for mode in ("kaiming", "default"):
        torch.manual_seed(0)
        model = build_model({**cfg, "init": {"backbone": mode}}, obs_space, gym.spaces.Discrete(4))
        layer = model.actor_trunk.stack.backbone[1]
        weight = next(p for n, p in layer.named_parameters() if n.endswith("weight"))
        bias = next(p for n, p in layer.named_parameters() if n.endswith("bias"))
        fan_in = weight[0].numel()
        stds[mode] = (weight.std().item() * np.sqrt(fan_in), bool(torch.count_nonzero(bias)))
    assert stds["kaiming"][0] == pytest.approx(np.sqrt(2), rel=0.1) and not stds["kaiming"][1]
    assert stds["default"][0] == pytest.approx(1 / np.sqrt(3), rel=0.1) and stds["default"][1]
    with pytest.raises(Exception, match="backbone"):
        build_model({**cfg, "init": {"backbone": "xavier"}}, obs_space, gym.spaces.Discrete(4))
