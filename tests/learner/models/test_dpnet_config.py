"""DPNet config validation, slice encoders, the shipped model YAML files and the ablation files."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

from learner.models import ModelConfigError, build_model
from learner.models.info import spaces_from_spec

MODELS = Path(__file__).resolve().parents[3] / "curricula" / "models"
VEC = gym.spaces.Box(-1, 1, (10,), np.float32)
IMG = gym.spaces.Box(0, 255, (3, 8, 8), np.uint8)
A = gym.spaces.Discrete(3)




@pytest.mark.parametrize("block, space, message", [
    ({"gating": "x"}, VEC, "model.gating: expected 'full' or 'light', got 'x'"),
    ({"span": -1}, VEC, "model.span: expected an integer >= 0, got -1"),
    ({"shortcuts": "yes"}, VEC, "model.shortcuts: expected true or false"),
    ({"colour": 3}, VEC, "model.colour: unknown key"),
    ({"init": {"backbone_gate": 1.5}}, VEC, "model.init.backbone_gate: expected a number strictly between 0 and 1"),
    ({"init": {"bias": 1}}, VEC, "model.init.bias: unknown key"),
    ({"hidden": [8, 8], "gate_hidden": [4, 4, 4]}, VEC, "model.gate_hidden: expected one integer or 2"),
    ({"activation": "gelu"}, VEC, "model.activation: expected one of"),
    ({"encoders": [{"name": "a", "start": 0, "size": 6, "hidden": [4]},
                   {"name": "b", "start": 4, "size": 3, "hidden": [4]}]}, VEC, "encoders 'a' and 'b' overlap"),
    ({"encoders": [{"name": "a", "start": 8, "size": 6, "hidden": [4]}]}, VEC, r"model.encoders\[0\]: slice"),
    ({"encoders": [{"name": "a", "start": 0, "hidden": [4]}]}, VEC, r"model.encoders\[0\].size: required"),
    ({}, IMG, "dpnet-mlp needs a flat observation vector"),
])
def test_mlp_config_errors_name_the_key(block, space, message) -> None:
    with pytest.raises(ModelConfigError, match=message):
        build_model({"arch": "dpnet-mlp", **block}, space, A)


@pytest.mark.parametrize("block, space, message", [
    ({"pool": [3]}, IMG, "model.pool: expected null or"),
    ({"kernel": 2}, IMG, "model.kernel: expected an odd kernel size"),
    ({"channels": []}, IMG, "model.channels: expected a list of integers"),
    ({}, VEC, "dpnet-cnn needs"),
])
def test_cnn_config_errors_name_the_key(block, space, message) -> None:
    with pytest.raises(ModelConfigError, match=message):
        build_model({"arch": "dpnet-cnn", **block}, space, A)


def test_slice_encoders_encode_their_slices_and_pass_the_rest_through() -> None:
    torch.manual_seed(0)
    cfg = {"arch": "dpnet-mlp", "hidden": [6], "span": 0, "backbone_gating": False, "activation": "tanh",
           "encoders": [{"name": "scan", "start": 4, "size": 4, "hidden": [5, 2]},
                        {"name": "joints", "start": 0, "size": 3, "hidden": [4], "out": 3}]}
    model = build_model(cfg, VEC, A)
    enc = model.actor_trunk.encoders
    assert enc.out_dim == 2 + 3 + 3 and model.actor_trunk.stack.shapes[0] == (8,)
    x = torch.randn(5, 10)
    scan, joints = enc.nets["scan"], enc.nets["joints"]
    s = torch.tanh(scan[2](torch.tanh(scan[0](x[:, 4:8]))))              # 4 -> 5 -> 2, tanh after each
    j = torch.tanh(joints[2](torch.tanh(joints[0](x[:, 0:3]))))          # 3 -> 4 -> 3
    rest = x[:, [3, 8, 9]]
    torch.testing.assert_close(enc(x), torch.cat([s, j, rest], dim=1))
    layer = model.actor_trunk.stack.backbone[0].linear
    torch.testing.assert_close(model.actor_trunk(x), torch.tanh(layer(enc(x))))


def model_files() -> list[Path]:
    return sorted(MODELS.glob("*.yaml")) + sorted((MODELS / "ablations").glob("*.yaml"))


@pytest.mark.parametrize("path", model_files(), ids=lambda p: str(p.relative_to(MODELS)))
def test_shipped_model_files_build_and_run(path: Path) -> None:
    doc = yaml.safe_load(path.read_text())
    obs_space, action_space = spaces_from_spec(doc["example_spaces"])
    model = build_model(doc["model"], obs_space, action_space)
    obs = torch.as_tensor(np.stack([obs_space.sample() for _ in range(2)]))
    with torch.no_grad():  # a recurrent model runs as a sequence of one step
        if model.recurrent:
            seq = model.forward_sequence(obs.unsqueeze(0), None, model.initial_state(2), record=True)[0]
            out = dataclasses.replace(seq, policy=seq.policy[0], value=seq.value[0])
        else:
            out = model(obs, record=True)
    assert out.policy.shape == (2, model.num_actions) and out.value.shape == (2,)
    assert torch.isfinite(out.policy).all() and torch.isfinite(out.value).all()


def test_paper_files_match_the_paper() -> None:
    doc = yaml.safe_load((MODELS / "minihack-paper-cnn.yaml").read_text())
    model = build_model(doc["model"], *spaces_from_spec(doc["example_spaces"]))
    stack = model.actor_trunk.stack
    assert stack.shapes == [(3, 84, 84)] + [(32, 42, 42)] * 3 and stack.cfg.span == 2
    assert model.actor_trunk.out_dim == 512 and model.critic_trunk is not None
    doc = yaml.safe_load((MODELS / "locomotion-paper-mlp.yaml").read_text())
    model = build_model(doc["model"], *spaces_from_spec(doc["example_spaces"]))
    stack = model.actor_trunk.stack
    assert [s[0] for s in stack.shapes[1:]] == [402, 280, 295, 136, 94]
    assert stack.cfg.span == 3 and stack.cfg.gating == "light" and len(stack.layer_gates) == 5
    assert stack.shapes[0] == (20 + 32 + 9 + 24,)  # codes + commands, IMU, last actions
    assert model.head == "gaussian" and model.critic_trunk is not None


TABLE2 = {  # file -> (span, shortcuts, self_dilation, backbone_gating, branch_gating), Table 2 of the paper
    "table2-mlp": (0, None, None, False, None),
    "table2-branches": (3, True, True, False, False),
    "table2-branches-bgate": (3, True, True, True, False),
    "table2-no-self-dilation": (3, True, False, True, True),
    "table2-dpnet": (3, True, True, True, True),
}


@pytest.mark.parametrize("base", ["locomotion-paper", "locomotion-quick"])
def test_ablation_files_cover_table2_and_the_span_study(base: str) -> None:
    for name, (span, sc, sd, bg, rg) in TABLE2.items():
        block = yaml.safe_load((MODELS / "ablations" / f"{base}-{name}.yaml").read_text())["model"]
        assert block["span"] == span and block["backbone_gating"] == bg, name
        if span:
            assert (block["shortcuts"], block["self_dilation"], block["branch_gating"]) == (sc, sd, rg), name
    for n in range(4):
        block = yaml.safe_load((MODELS / "ablations" / f"{base}-span{n}.yaml").read_text())["model"]
        assert block["span"] == n and block["backbone_gating"] and block["branch_gating"]


@pytest.mark.parametrize("name", ["locomotion-paper-mlp", "locomotion-quick-mlp"])
def test_locomotion_encoders_follow_the_quadruped_observation_layout(name: str) -> None:
    layout = pytest.importorskip("actors.envs.quadruped.observations")
    doc = yaml.safe_load((MODELS / f"{name}.yaml").read_text())
    slices = layout.obs_layout()
    assert doc["example_spaces"]["observation"]["shape"] == [layout.OBS_SIZE]
    encoders = {e["name"]: slice(e["start"], e["start"] + e["size"]) for e in doc["model"]["encoders"]}
    assert encoders == {"scandots": slices["scandots"], "past_joints": slices["joint_pos"]}
