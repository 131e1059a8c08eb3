"""The glyph-map encoders and the cnn / dpnet-cnn models on real packed MiniHack observations."""
from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

from actors.envs import make_env
from actors.envs import observations as preset_side
from learner.models import build_model, parse_model_config
from learner.models import glyph_map as model_side
from learner.models.errors import ModelConfigError
from learner.models.glyph_map import GlyphMapConfig, GlyphMapInput
from learner.models.info import count_params

REPO = Path(__file__).resolve().parents[3]
DPNET = REPO / "curricula" / "models" / "minihack-quick-glyph-map.yaml"
PLAIN = REPO / "curricula" / "models" / "ablations" / "minihack-quick-glyph-map-plain.yaml"
SPACE = preset_side.get_preset("glyph-map").space
ACTIONS = gym.spaces.Discrete(8)


def _block(path: Path) -> dict:
    return yaml.safe_load(path.read_text())["model"]


@pytest.fixture(scope="module")
def batch() -> torch.Tensor:
    """12 real packed observations: 6 steps of Room-Random-5x5 and 6 of Corridor-R2."""
    rows = []
    for env_id in ("MiniHack-Room-Random-5x5-v0", "MiniHack-Corridor-R2-v0"):
        with make_env(env_id, "glyph-map", {}, seed=4) as env:
            obs = env.reset()
            for k in range(6):
                rows.append(obs)
                obs, _, term, trunc, _ = env.step(k % env.num_actions)
                if term or trunc:
                    obs = env.reset()
    return torch.as_tensor(np.stack(rows))


def test_the_model_side_layout_agrees_with_the_preset() -> None:
    layout = GlyphMapConfig()
    assert layout.map == preset_side.MAP_SHAPE and layout.crop == (preset_side.CROP_SIZE,) * 2
    assert layout.blstats == preset_side.BLSTATS_SIZE and layout.size == preset_side.GLYPH_MAP_SIZE
    assert model_side.BLSTATS_ONE == preset_side.BLSTATS_ONE


def test_encoders_output_shapes_and_values(batch: torch.Tensor) -> None:
    layout = GlyphMapConfig(crop_channels=(8, 8), crop_out=4, blstats_hidden=(16,))
    enc = GlyphMapInput(layout, embedding_dim=5, num_embeddings=5977, activation=torch.nn.ELU)
    grid, side = enc(batch)
    n = batch.shape[0]
    assert enc.out_shape == (5, 21, 79) and grid.shape == (n, 5, 21, 79)
    assert enc.crop_dim == 4 * 5 * 5 and enc.blstats_dim == 16 and side.shape == (n, 100 + 16)
    ids = batch[:, :21 * 79].reshape(n, 21, 79).long()
    w = enc.embed.weight.detach()
    for i, y, x in [(0, 0, 0), (3, 10, 40), (n - 1, 20, 78)]:
        torch.testing.assert_close(grid[i, :, y, x], w[ids[i, y, x]])
    crop = w[batch[:, 1659:1740].long()].reshape(n, 9, 9, 5).permute(0, 3, 1, 2)
    torch.testing.assert_close(side[:, :100], enc.crop_encoder(crop))
    blstats = batch[:, 1740:].float() / 8192
    assert 0.0 <= float(blstats.min()) and float(blstats.max()) <= 1.0
    torch.testing.assert_close(side[:, 100:], enc.blstats_encoder(blstats))


@pytest.mark.parametrize("path", [DPNET, PLAIN], ids=["dpnet-cnn", "cnn"])
def test_shipped_models_build_and_train_on_real_observations(path: Path, batch: torch.Tensor) -> None:
    model = build_model(parse_model_config(_block(path)), SPACE, ACTIONS)
    out = model(batch, record=True)
    assert out.policy.shape == (batch.shape[0], 8) and out.value.shape == (batch.shape[0],)
    assert torch.isfinite(out.policy).all() and torch.isfinite(out.value).all()
    (out.policy.logsumexp(-1).sum() + out.value.sum()).backward()
    trunk = model.actor_trunk
    encoder = trunk.input if hasattr(trunk, "stack") else trunk.adapter
    for part in (encoder.embed, encoder.crop_encoder, encoder.blstats_encoder):
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in part.parameters())


def test_the_branches_sit_in_the_map_trunk_which_holds_the_most_parameters() -> None:
    dpnet = build_model(_block(DPNET), SPACE, ACTIONS)
    plain = build_model(_block(PLAIN), SPACE, ACTIONS)
    n_dpnet, n_plain = count_params(dpnet), count_params(plain)
    assert (n_dpnet, n_plain) == (270_785, 258_337)
    assert 213_000 <= n_dpnet <= 274_121 and abs(n_plain - n_dpnet) <= 0.1 * n_dpnet
    trunk = dpnet.actor_trunk
    parts = {"map": count_params(trunk.stack), "tail": count_params(trunk.tail),
             "crop": count_params(trunk.input.crop_encoder), "blstats": count_params(trunk.input.blstats_encoder)}
    assert max(parts, key=parts.get) == "map"
    assert len(trunk.stack.shortcuts) > 0 and trunk.stack.shapes[0] == (16, 21, 79)
    # no branch outside the map's stack: every gate and processing module is under actor_trunk.stack
    names = [n for n, _ in dpnet.named_modules() if n.split(".")[-1] in ("shortcuts", "dilations", "backbone_gates")]
    assert names and all(n.startswith("actor_trunk.stack.") for n in names)


def test_layout_errors_name_the_key() -> None:
    with pytest.raises(ModelConfigError, match="model.glyph_map: a flat integer observation of 100 values"):
        build_model({"arch": "cnn"}, gym.spaces.Box(0, 5976, (100,), np.int16), ACTIONS)
    with pytest.raises(ModelConfigError, match="is not a flat glyph-map vector"):
        build_model({"arch": "dpnet-cnn", "glyph_map": {}}, gym.spaces.Box(0, 5976, (9, 9), np.int16), ACTIONS)
    with pytest.raises(ModelConfigError, match=r"model.glyph_map.map_pol: unknown key"):
        parse_model_config({"arch": "dpnet-cnn", "glyph_map": {"map_pol": [2, 2]}})
    with pytest.raises(ModelConfigError, match=r"model.glyph_map.crop_channels"):
        parse_model_config({"arch": "cnn", "glyph_map": {"crop_channels": [4, 4, 4, 4, 4]}})
    small = {"map": [3, 4], "crop": [3, 3], "blstats": 2, "crop_channels": [2], "blstats_hidden": [3]}
    model = build_model({"arch": "cnn", "channels": [2], "padding": 1, "hidden": [5], "glyph_map": small},
                        gym.spaces.Box(0, 9, (12 + 9 + 2,), np.int32), ACTIONS)
    assert model(torch.zeros(2, 23, dtype=torch.int32)).policy.shape == (2, 8)


LSTM_DPNET = REPO / "curricula" / "models" / "minihack-quick-glyph-map-lstm.yaml"
LSTM_PLAIN = REPO / "curricula" / "models" / "ablations" / "minihack-quick-glyph-map-lstm-plain.yaml"


def test_map_input_pool_max_pools_the_embedded_map_before_the_trunk(batch: torch.Tensor) -> None:
    layout = GlyphMapConfig(map_input_pool=(3, 3))
    enc = GlyphMapInput(layout, embedding_dim=4, num_embeddings=5977, activation=torch.nn.ELU)
    grid, _ = enc(batch)
    n = batch.shape[0]
    assert enc.out_shape == (4, 7, 26) and grid.shape == (n, 4, 7, 26)
    full = enc.embed.weight.detach()[batch[:, :21 * 79].long()].reshape(n, 21, 79, 4).permute(0, 3, 1, 2)
    for y, x in [(0, 0), (3, 12), (6, 25)]:  # each cell: the channel-wise max over its 3x3 window
        window = full[:, :, 3 * y:3 * y + 3, 3 * x:3 * x + 3].amax(dim=(2, 3))
        torch.testing.assert_close(grid[:, :, y, x], window)
    with pytest.raises(ModelConfigError, match="map_input_pool"):
        GlyphMapInput(GlyphMapConfig(map_input_pool=(30, 30)), 4, 5977, torch.nn.ELU)


def test_the_lstm_comparison_models_match_in_parameters_and_run_as_sequences(batch: torch.Tensor) -> None:
    actions = gym.spaces.Discrete(11)
    dpnet = build_model(_block(LSTM_DPNET), SPACE, actions)
    plain = build_model(_block(LSTM_PLAIN), SPACE, actions)
    n_dpnet, n_plain = count_params(dpnet), count_params(plain)
    assert (n_dpnet, n_plain) == (405_396, 411_412)
    assert abs(n_plain - n_dpnet) <= 0.1 * n_dpnet  # the comparison's fairness rule
    for model in (dpnet, plain):
        assert model.recurrent and dict(model.core_shapes()) == {"h": (128,), "c": (128,)}
        obs = batch.reshape(2, 6, -1)  # [T, B, 1767]
        out, state = model.forward_sequence(obs, None, model.initial_state(6))
        assert out.policy.shape == (2, 6, 11) and state["h"].shape == (6, 128)
