"""``dpnet model-info``: parameter counts, FLOPs per forward pass and structure."""
from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from learner.models import build_model
from learner.models.info import count_params, describe, forward_flops, model_info_main

MODELS = Path(__file__).resolve().parents[3] / "curricula" / "models"




def test_flops_of_a_tiny_network_counted_by_hand() -> None:
    obs, act = gym.spaces.Box(-1, 1, (3,), np.float32), gym.spaces.Discrete(2)
    plain = build_model({"arch": "dpnet-mlp", "hidden": [4], "span": 0, "backbone_gating": False}, obs, act)
    # actor 3*4 + head 4*2, critic 3*4 + head 4*1 multiply-adds; 2 FLOPs each
    assert forward_flops(plain, obs) == 2 * (12 + 8 + 12 + 4)
    gated = build_model({"arch": "dpnet-mlp", "hidden": [4], "span": 1, "gating": "light", "gate_hidden": 5,
                         "proc_layers": 2, "proc_hidden": 6, "self_dilation": False}, obs, act)
    # + per trunk: G^b_1 3*5 + 5*4, S_0,1 3*6 + 6*4, H^r_1 3*5 + 5*4
    assert forward_flops(gated, obs) == 2 * (36 + 2 * (35 + 42 + 35))
    text = describe(gated.config, obs, act)
    assert f"parameters: {count_params(gated):,}" in text
    assert f"FLOPs per forward (1 sample, actor + critic): {2 * (36 + 2 * 112):,}" in text
    # parameters: B_1 3*4+4, gates 3*5+5 + 5*4+4, S_0,1 3*6+6 + 6*4+4
    assert "F_1 [4]: B_1 16, G^b_1 44, S_0,1 (from F_0) 52, H^r_1 44" in text


def test_model_info_of_the_paper_configurations() -> None:
    text = model_info_main([str(MODELS / "minihack-paper-cnn.yaml")])
    assert "F_1 [32, 42, 42]" in text and "tail [512]: 28,901,888" in text  # 32*42*42*512 + 512
    params = int(re.search(r"^parameters: ([\d,]+)", text, re.M).group(1).replace(",", ""))
    assert 55e6 < params < 60e6  # two networks of ~29M (the 32x42x42 -> 512 layer dominates)
    text = model_info_main([str(MODELS / "locomotion-paper-mlp.yaml"), "--continuous", "12"])
    assert "gaussian head with 12 actions" in text
    assert "F_5 [94]" in text and "H^r_5" in text and "S_2,3 (from F_2)" in text
    params = int(re.search(r"^parameters: ([\d,]+)", text, re.M).group(1).replace(",", ""))
    assert 5e6 < params < 10e6


def test_command_line_spaces_override_the_file(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("model: {arch: dpnet-mlp, hidden: [8], span: 1}\n")
    text = model_info_main([str(path), "--obs-shape", "5", "--discrete", "7"])
    assert "obs (5,) float32, categorical head with 7 actions" in text
