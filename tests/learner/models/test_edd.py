"""Effective decision depth (Appendix F, eq. 16-18) on hand-set networks whose answer is worked out by hand.

Gates and modules are pinned by zeroing the weights of their last layer and setting its bias: a gate
bias of +40 / -40 / 0 gives exactly 1 / 0 / 0.5; a processing module or a backbone layer then outputs
its bias. Networks have L = 3 branched layers, processing modules of depth 3, backbone depth 1.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import build_model
from learner.models.dpnet_layers import last_layer
from learner.models.edd import edd_by_task, effective_decision_depth

ON, OFF, HALF = 40.0, -40.0, 0.0  # gate biases: sigmoid = 1, 0, 0.5




def pin(module: torch.nn.Module, bias) -> None:
    """Make ``module`` output a constant: last layer weight 0, bias = ``bias`` (scalar or per unit)."""
    layer = last_layer(module)
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.copy_(torch.as_tensor(bias, dtype=layer.bias.dtype).expand_as(layer.bias))


def mlp_model(gating: str, span: int = 2, **switches):
    cfg = {"arch": "dpnet-mlp", "hidden": [4, 4, 4], "span": span, "gating": gating, "proc_layers": 3,
           "gate_hidden": 5, **switches}
    return build_model(cfg, gym.spaces.Box(-1, 1, (4,), np.float32), gym.spaces.Discrete(3))


def edd_of(model, batch: int = 5) -> torch.Tensor:
    torch.manual_seed(0)
    out = model(torch.randn(batch, *model.obs_space.shape), record=True)
    edd = effective_decision_depth(out.record)
    assert edd.shape == (batch,)
    return edd


def pin_all(stack, backbone_gate, branch_gate, proc_out=0.5) -> None:
    for g in stack.backbone_gates:
        pin(g, backbone_gate)
    for m in [*stack.dilations, *stack.shortcuts.values()]:
        pin(m, proc_out)
    for g in [*stack.dilation_gates, *stack.shortcut_gates.values(), *stack.layer_gates]:
        pin(g, branch_gate)


@pytest.mark.parametrize("gating, expected", [
    # Branch gates 0, backbone gates 1, N = 2. Full: every branch costs 0.
    #   C1 = (C0 + 1 + [0 + C0]) / 2 = 1/2
    #   C2 = (C1 + 1 + [0 + C1] + [0 + C0]) / 3 = 2/3
    #   C3 = (C2 + 1 + [0 + C2] + [0 + C1]) / 3 = (2/3 + 1 + 2/3 + 1/2) / 3 = 17/18
    ("full", 17 / 18),
    # Light: the self-dilation branch is ungated (eq. 8) and costs E|S| * 3 = 0.5 * 3 = 1.5 in every layer.
    #   C1 = (0 + 1 + 1.5 + [0 + 0]) / 2 = 5/4
    #   C2 = (5/4 + 2.5 + [5/4] + [0]) / 3 = 5/3
    #   C3 = (5/3 + 2.5 + [5/3] + [5/4]) / 3 = 85/36
    ("light", 85 / 36),
])
def test_branch_gates_closed_backbone_open(gating: str, expected: float) -> None:
    model = mlp_model(gating)
    pin_all(model.actor_trunk.stack, ON, OFF)
    torch.testing.assert_close(edd_of(model), torch.full((5,), expected))


@pytest.mark.parametrize("gating, expected", [
    # All gates 1, N = 2. Full: backbone 1, self-dilation 1 * 3, each shortcut 1 * 3.
    #   C1 = (0 + 1 + 3 + [3 + 0]) / 2 = 7/2
    #   C2 = (7/2 + 4 + [3 + 7/2] + [3 + 0]) / 3 = 17/3
    #   C3 = (17/3 + 4 + [3 + 17/3] + [3 + 7/2]) / 3 = 149/18
    ("full", 149 / 18),
    # Light: the self-dilation costs 0.5 * 3 = 1.5 (ungated), shortcuts E[H] * 3 = 3.
    #   C1 = (0 + 1 + 1.5 + [3]) / 2 = 11/4
    #   C2 = (11/4 + 2.5 + [3 + 11/4] + [3 + 0]) / 3 = 14/3
    #   C3 = (14/3 + 2.5 + [3 + 14/3] + [3 + 11/4]) / 3 = 247/36
    ("light", 247 / 36),
])
def test_all_gates_open(gating: str, expected: float) -> None:
    model = mlp_model(gating)
    pin_all(model.actor_trunk.stack, ON, ON)
    torch.testing.assert_close(edd_of(model), torch.full((5,), expected))


def test_mixed_full_variant() -> None:
    model = mlp_model("full")
    s = model.actor_trunk.stack
    pin_all(s, ON, ON)
    pin(s.backbone_gates[1], [ON, OFF, ON, OFF])            # G^b_2 mean 0.5
    pin(s.dilation_gates[0], OFF)                           # G^r_{0,0} = 0
    pin(s.dilation_gates[2], HALF)                          # G^r_{2,0} = 0.5
    pin(s.shortcut_gates["1_1"], OFF)                       # F_1 -> F_2 closed
    pin(s.shortcut_gates["2_1"], HALF)                      # F_2 -> F_3 half
    pin(s.shortcut_gates["1_2"], OFF)                       # F_1 -> F_3 closed
    # C1 = (0 + 1 + 0*3 + [1*3 + 0]) / 2 = 2
    # C2 = (2 + 0.5 + 1*3 + [0*3 + 2] + [1*3 + 0]) / 3 = 10.5 / 3 = 3.5
    # C3 = (3.5 + 1 + 0.5*3 + [0.5*3 + 3.5] + [0*3 + 2]) / 3 = 13 / 3
    torch.testing.assert_close(edd_of(model), torch.full((5,), 13 / 3))


def test_mixed_light_variant() -> None:
    model = mlp_model("light")
    s = model.actor_trunk.stack
    pin_all(s, ON, ON)
    pin(s.backbone_gates[1], [ON, OFF, ON, OFF])                    # G^b_2 mean 0.5
    for j, signed in enumerate([[0.2, -0.2, 0.2, -0.2], [0.4, -0.4, 0.4, -0.4], [0.6, -0.6, 0.6, -0.6]]):
        pin(s.dilations[j], signed)                                  # E|S_{j,0}| = 0.2, 0.4, 0.6 (mean 0)
    pin(s.layer_gates[1], OFF)                                       # H^r_2 = 0
    pin(s.layer_gates[2], HALF)                                      # H^r_3 = 0.5
    # C1 = (0 + 1 + 0.2*3 + [1*3 + 0]) / 2 = 2.3
    # C2 = (2.3 + 0.5 + 0.4*3 + [0*3 + 2.3] + [0*3 + 0]) / 3 = 2.1
    # C3 = (2.1 + 1 + 0.6*3 + [0.5*3 + 2.1] + [0.5*3 + 2.3]) / 3 = 4.1
    torch.testing.assert_close(edd_of(model), torch.full((5,), 4.1))


def test_ungated_modules_cost_their_mean_absolute_output() -> None:
    model = mlp_model("full", span=1, backbone_gating=False, branch_gating=False)
    s = model.actor_trunk.stack
    for layer, b in zip(s.backbone, [2.0, 1.0, 0.5]):
        pin(layer, b)                                               # ReLU(b) = b: E|B_i| = 2, 1, 0.5
    for j, c in enumerate([0.1, 0.2, 0.3]):
        pin(s.dilations[j], [c, -c, c, -c])                          # E|S_{j,0}| = c
    for m in s.shortcuts.values():
        pin(m, -0.1)                                                 # E|S_{j,1}| = 0.1
    # C1 = (0 + 2 + 0.1*3 + [0.1*3 + 0]) / 2 = 1.3
    # C2 = (1.3 + 1 + 0.2*3 + [0.3 + 1.3]) / 2 = 2.25
    # C3 = (2.25 + 0.5 + 0.3*3 + [0.3 + 2.25]) / 2 = 3.1
    torch.testing.assert_close(edd_of(model), torch.full((5,), 3.1))


def test_cnn_records_channel_gates_like_the_mlp() -> None:
    cfg = {"arch": "dpnet-cnn", "channels": [4, 4, 4], "pool": [3, 2], "hidden": [8], "span": 2, "proc_layers": 3,
           "gating": "full"}
    model = build_model(cfg, gym.spaces.Box(0, 255, (3, 8, 8), np.uint8), gym.spaces.Discrete(3))
    pin_all(model.actor_trunk.stack, ON, ON)
    torch.manual_seed(0)
    out = model(torch.randint(0, 256, (4, 3, 8, 8), dtype=torch.uint8), record=True)
    torch.testing.assert_close(effective_decision_depth(out.record), torch.full((4,), 149 / 18))


def test_edd_is_per_sample_and_batch_independent() -> None:
    torch.manual_seed(1)
    model = mlp_model("light", span=3)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.8)
    obs = torch.randn(6, 4)
    edd = effective_decision_depth(model(obs, record=True).record)
    assert edd.unique().numel() == 6                      # gates depend on the input
    for k in range(6):
        single = effective_decision_depth(model(obs[k:k + 1], record=True).record)
        torch.testing.assert_close(single, edd[k:k + 1])
    assert not effective_decision_depth(model(obs, record=True).record, key="dpnet_critic").equal(edd)


def test_edd_by_task_and_missing_record() -> None:
    means = edd_by_task(torch.tensor([1.0, 2.0, 3.0, 5.0]), torch.tensor([0, 1, 0, 1]))
    assert means == {0: 2.0, 1: 3.5}
    model = mlp_model("full")
    with pytest.raises(KeyError, match="record=True"):
        effective_decision_depth(model(torch.randn(2, 4)).record)
