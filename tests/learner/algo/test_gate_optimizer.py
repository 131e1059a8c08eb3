"""DPNet's gate networks can train at a learning rate and eps of their own (``optimizer.gate_lr_scale``,
``optimizer.gate_eps``): the groups, their settings, the schedules keeping the ratios, and the default of
one group as before."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.algo.update import is_gate_parameter, make_optimizer, set_base_lr
from learner.models import build_model
from learner.models.config import parse_model_config

OBS = gym.spaces.Box(-1.0, 1.0, (12,), np.float32)
ACT = gym.spaces.Discrete(4)


def _dpnet(shared: bool = True) -> torch.nn.Module:
    cfg = parse_model_config({"arch": "dpnet-mlp", "hidden": [16, 16], "span": 1, "gating": "full",
                              "shared_trunk": shared}, "<test>")
    return build_model(cfg, OBS, ACT)


def _groups(opt: torch.optim.Optimizer, model: torch.nn.Module) -> list[tuple[set[str], dict]]:
    names = {id(p): n for n, p in model.named_parameters()}
    return [({names[id(p)] for p in g["params"]}, g) for g in opt.param_groups]


def test_gate_parameters_are_found_by_name() -> None:
    model = _dpnet()
    gates = [n for n, _ in model.named_parameters() if is_gate_parameter(n)]
    assert gates and all("gates." in n for n in gates)
    assert not any(is_gate_parameter(n) for n, _ in model.named_parameters() if "gates." not in n)
    assert not is_gate_parameter("actor_trunk.stack.layers.0.weight")
    assert is_gate_parameter("actor_trunk.stack.backbone_gates.0.net.2.bias")


def test_default_is_one_group() -> None:
    model = _dpnet()
    opt = make_optimizer(model, "rmsprop", 3e-4, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0)
    assert len(opt.param_groups) == 1


@pytest.mark.parametrize("name", ["rmsprop", "adam"])
def test_gates_get_their_own_lr_and_eps(name: str) -> None:
    model = _dpnet(shared=False)
    opt = make_optimizer(model, name, 1e-3, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0, critic_lr_scale=2.0,
                         gate_lr_scale=10.0, gate_eps=1e-8)
    seen: set[str] = set()
    for names, g in _groups(opt, model):
        assert not names & seen
        seen |= names
        gate = {is_gate_parameter(n) for n in names}
        critic = {("critic_trunk." in n or "value_head." in n) for n in names}
        assert len(gate) == 1 and len(critic) == 1  # each group is one kind
        expected = (2.0 if critic.pop() else 1.0) * (10.0 if gate.pop() else 1.0)
        assert g["lr"] == pytest.approx(1e-3 * expected) and g["lr_scale"] == pytest.approx(expected)
        assert g["eps"] == (1e-8 if any(is_gate_parameter(n) for n in names) else 0.01)
    assert seen == {n for n, _ in model.named_parameters()}
    assert not any(is_gate_parameter(n) for n in _groups(opt, model)[0][0])  # group 0: the actor's lr
    set_base_lr(opt, 5e-4)
    for _, g in _groups(opt, model):
        assert g["lr"] == pytest.approx(5e-4 * g["lr_scale"])


def test_a_gate_moves_by_its_own_step() -> None:
    """With the gates' eps small, one RMSProp step moves a gate parameter by about lr x scale, whatever the
    size of its gradient; with eps 0.01 and a tiny gradient it barely moves."""
    def step(gate_lr_scale: float, gate_eps: float | None) -> float:
        torch.manual_seed(0)
        model = _dpnet()
        opt = make_optimizer(model, "rmsprop", 1e-3, 0.01, 0.99, 0.0, (0.9, 0.999), 0.0,
                             gate_lr_scale=gate_lr_scale, gate_eps=gate_eps)
        name, gate = next((n, p) for n, p in model.named_parameters() if is_gate_parameter(n) and n.endswith("bias"))
        before = gate.detach().clone()
        for p in model.parameters():
            p.grad = torch.zeros_like(p)
        gate.grad = torch.full_like(gate, 1e-5)
        opt.step()
        return float((gate.detach() - before).abs().max())

    frozen = step(1.0, None)
    free = step(10.0, 1e-12)
    assert frozen < 1e-5
    assert free == pytest.approx(1e-3 * 10.0 / np.sqrt(1 - 0.99), rel=1e-3)
