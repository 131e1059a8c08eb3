"""DPNet forward passes against slow references of eq. 2-4 (full) and eq. 8-10 (lightweight).

Every combination of the four switches, both gating variants, MLP and CNN, and span N in {0, 1, 2, 3}
on 3-layer networks (so N = 3 reaches from F_0 to F_3), with random weights (so gates are far from
their initial values and processing outputs are far from zero), in float64.
"""
from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import build_model





SWITCHES = list(itertools.product([False, True], repeat=4))  # shortcuts, self_dilation, backbone_g, branch_g


def tiny_model(arch: str, gating: str, span: int, switches: tuple[bool, ...], shared: bool = False):
    sc, sd, bg, rg = switches
    common = {"gating": gating, "span": span, "shortcuts": sc, "self_dilation": sd, "backbone_gating": bg,
              "branch_gating": rg, "gate_hidden": 3, "shared_trunk": shared}
    if arch == "dpnet-mlp":
        cfg = {"arch": arch, "hidden": [4, 6, 3], **common}
        obs = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
    else:  # float maps 2x6x6; the pool makes F_1..F_3 3x3, so shortcuts from F_0 need a strided conv
        cfg = {"arch": arch, "channels": [3, 2, 3], "pool": [3, 2], "hidden": [5], "proc_layers": 2, **common}
        obs = gym.spaces.Box(-1.0, 1.0, (2, 6, 6), np.float32)
    model = build_model(cfg, obs, gym.spaces.Discrete(4))
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.6)
    return model, obs


def reference_stack(stack, x: torch.Tensor, gating: str, span: int, switches: tuple[bool, ...]) -> torch.Tensor:
    """F_L written out from the equations, one layer and one branch at a time."""
    sc, sd, bg, rg = switches
    has_sc, has_sd = span > 0 and sc, span > 0 and sd
    L = len(stack.backbone)
    F = [x]
    for i in range(1, L + 1):
        # self-dilation: F~_{i-1} = S_{i-1,0}(F_{i-1}) [* G^r_{i-1,0}(F_{i-1}) in the full variant] + F_{i-1}
        if has_sd:
            S0 = stack.dilations[i - 1](F[i - 1])
            if gating == "full" and rg:
                Ft = S0 * stack.dilation_gates[i - 1](F[i - 1]) + F[i - 1]
            else:
                Ft = S0 + F[i - 1]  # eq. 8 (lightweight), or full without branch gates
        else:
            Ft = F[i - 1]
        # eq. 3: M^b_i = G^b_i(F~_{i-1}) * B_i(F~_{i-1})
        B = stack.backbone[i - 1](Ft)
        Mb = stack.backbone_gates[i - 1](Ft) * B if bg else B
        Fi = Mb
        if has_sc and gating == "full":
            # eq. 4: F_i = M^b_i + sum_{n=1..N} M^r_{i-n,n}, eq. 2: M^r_{j,n} = S_{j,n}(F_j) * G^r_{j,n}(F_j)
            for n in range(1, span + 1):
                j = i - n
                if j < 0:
                    continue
                S = stack.shortcuts[f"{j}_{n}"](F[j])
                Fi = Fi + (S * stack.shortcut_gates[f"{j}_{n}"](F[j]) if rg else S)
        if has_sc and gating == "light":
            # eq. 9: M^r_i = sum_n S_{i-n,n}(F_{i-n}) * H^r_i(F~_{i-1}); eq. 10: F_i = M^b_i + M^r_i
            total = torch.zeros_like(Mb)
            for n in range(1, span + 1):
                j = i - n
                if j < 0:
                    continue
                total = total + stack.shortcuts[f"{j}_{n}"](F[j])
            Fi = Fi + (total * stack.layer_gates[i - 1](Ft) if rg else total)
        F.append(Fi)
    return F[L]


def expected_counts(gating: str, span: int, switches: tuple[bool, ...], L: int = 3) -> dict[str, int]:
    sc, sd, bg, rg = switches
    n_sc = sum(min(i, span) for i in range(1, L + 1)) if span > 0 and sc else 0
    return {
        "shortcuts": n_sc,
        "shortcut_gates": n_sc if gating == "full" and rg else 0,
        "dilations": L if span > 0 and sd else 0,
        "dilation_gates": L if span > 0 and sd and gating == "full" and rg else 0,
        "backbone_gates": L if bg else 0,
        "layer_gates": L if gating == "light" and rg and n_sc else 0,
    }


@pytest.mark.parametrize("span", [0, 1, 2, 3])
@pytest.mark.parametrize("gating", ["full", "light"])
@pytest.mark.parametrize("arch", ["dpnet-mlp", "dpnet-cnn"])
def test_stack_matches_equations_for_every_switch(arch: str, gating: str, span: int) -> None:
    torch.manual_seed(1000 * span + (gating == "light") * 10 + (arch == "dpnet-cnn"))
    for switches in SWITCHES:
        model, _ = tiny_model(arch, gating, span, switches)
        model.double()
        stack = model.actor_trunk.stack
        counts = {name: len(getattr(stack, name)) for name in expected_counts(gating, span, switches)}
        assert counts == expected_counts(gating, span, switches), switches
        x = torch.randn(7, *stack.shapes[0], dtype=torch.float64)
        got = stack(x)
        want = reference_stack(stack, x, gating, span, switches)
        assert got.shape == (7, *stack.shapes[-1])
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12, msg=f"{arch} {gating} N={span} {switches}")


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("arch", ["dpnet-mlp", "dpnet-cnn"])
def test_actor_critic_heads_read_the_trunk_features(arch: str, shared: bool) -> None:
    torch.manual_seed(3)
    switches = (True, True, True, True)
    model, obs_space = tiny_model(arch, "full", 2, switches, shared=shared)
    obs = torch.randn(6, *obs_space.shape)
    out = model(obs)
    trunk = model.actor_trunk
    if arch == "dpnet-mlp":
        x0 = obs
        feat = reference_stack(trunk.stack, x0, "full", 2, switches)
    else:
        feat = trunk.tail(reference_stack(trunk.stack, obs, "full", 2, switches))
    torch.testing.assert_close(out.policy, feat @ model.policy_head.weight.T + model.policy_head.bias)
    critic = model.actor_trunk if shared else model.critic_trunk
    assert (model.critic_trunk is None) == shared
    vfeat = critic(obs)
    torch.testing.assert_close(out.value, (vfeat @ model.value_head.weight.T + model.value_head.bias)[:, 0])
    assert out.log_std is None and model.head == "categorical" and model.num_actions == 4
    if not shared:  # two networks: the value does not come from the actor's features
        assert not torch.allclose(out.value, (feat @ model.value_head.weight.T + model.value_head.bias)[:, 0])
