"""parse_model_config: the model: block validated once, without the spaces, into a frozen ModelConfig."""
from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from learner.models import ModelConfig, ModelConfigError, build_model, parse_model_config
from learner.models.dpnet_config import MLPConfig
from learner.models.plain_config import CNN_DEFAULTS, PlainCNNConfig, PlainMLPConfig

VEC = gym.spaces.Box(-1, 1, (10,), np.float32)
A = gym.spaces.Discrete(3)


@pytest.mark.parametrize("block, message", [
    ({"hidden": [8]}, "model: expected a mapping with an 'arch' key"),
    ({"arch": "transformer"}, "model.arch: unknown architecture 'transformer'"),
    ({"arch": "dpnet-mlp", "spn": 3}, "model.spn: unknown key (did you mean 'span'?)"),
    ({"arch": "dpnet-mlp", "span": "3"}, "model.span: expected an integer >= 0, got '3'"),
    ({"arch": "dpnet-cnn", "kernel": 4}, "model.kernel: expected an odd kernel size"),
    ({"arch": "cnn", "chanels": [8]}, "model.chanels: unknown key (did you mean 'channels'?)"),
    ({"arch": "cnn", "stride": 0}, "model.stride: expected an integer >= 1, got 0"),
    ({"arch": "cnn", "activation": "gelu"}, "model.activation: expected one of"),
    ({"arch": "mlp", "hidden": [8, "x"]}, "model.hidden: expected a list of integers"),
    ({"arch": "mlp", "mean_limit": -1}, "model.mean_limit: expected null or a positive number, got -1"),
    ({"arch": "mlp", "actor_obs": [[3, 2]]}, "model.actor_obs: expected N or a list of non-overlapping"),
    ({"arch": "mlp", "actor_obs": [[5, 9], [0, 6]]}, "model.actor_obs: expected N or a list of non-overlapping"),
    ({"arch": "mlp", "critic_obs": [[0, 10**30]]}, "model.critic_obs: range [0, 10000000000000000000000000000"),
    ({"arch": "mlp", "actor_obs": 10**30}, "model.actor_obs: range [0, 1000000000000000000000000000000] ends past"),
    ({"arch": {"mlp": 1}}, "model.arch: unknown architecture {'mlp': 1}"),
    ({"arch": ["mlp"]}, "model.arch: unknown architecture ['mlp']"),
    ({"arch": "mlp", "actor_obs": 3, "shared_trunk": True}, "model.shared_trunk: actor_obs / critic_obs need"),
    ({"arch": "mlp", "normalize_obs": "yes"}, "model.normalize_obs: expected true or false, got 'yes'"),
    ({"arch": "mlp", "normalize_clip": 0}, "model.normalize_clip: expected a positive number, got 0"),
])
def test_every_shape_free_error_is_found_without_spaces(block, message) -> None:
    with pytest.raises(ModelConfigError) as info:
        parse_model_config(block)
    assert str(info.value).startswith(message)


def test_errors_name_the_given_key_path() -> None:
    with pytest.raises(ModelConfigError) as info:
        parse_model_config({"arch": "dpnet-mlp", "init": {"proc_scal": 0.1}}, "defaults.model")
    assert info.value.key_path == "defaults.model.init.proc_scal"
    assert info.value.problem.startswith("unknown key (did you mean 'proc_scale'?)")


def test_model_config_is_typed_frozen_and_round_trips() -> None:
    block = {"arch": "dpnet-mlp", "hidden": [8, 8], "span": 1, "normalize_obs": True,
             "encoders": [{"name": "a", "start": 0, "size": 4, "hidden": [3]}]}
    cfg = parse_model_config(block)
    assert cfg.arch == "dpnet-mlp" and cfg.normalize_obs and cfg.normalize_clip == 10.0
    assert isinstance(cfg.spec, MLPConfig) and cfg.spec.hidden == (8, 8) and cfg.spec.branches.span == 1
    assert cfg.to_mapping() == block and cfg == block and cfg == parse_model_config(cfg.to_mapping())
    assert parse_model_config(cfg) is cfg
    out = cfg.to_mapping()
    out["hidden"].append(4)  # a copy: the config does not change
    cfg["hidden"].append(4)
    assert cfg["hidden"] == [8, 8] and dict(cfg)["encoders"][0]["hidden"] == [3]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.arch = "mlp"  # type: ignore[misc]
    assert hash(cfg) == hash(parse_model_config(block))
    assert "normalize_obs" not in cfg.arch_params() and "arch" not in cfg.arch_params()


def test_plain_specs_spell_out_the_defaults() -> None:
    cnn = parse_model_config({"arch": "cnn"}).spec
    assert isinstance(cnn, PlainCNNConfig) and cnn.channels == tuple(CNN_DEFAULTS["channels"])
    mlp = parse_model_config({"arch": "mlp", "actor_obs": 5, "critic_obs": [[0, 3], [5, 9]]}).spec
    assert isinstance(mlp, PlainMLPConfig) and mlp.actor_obs == ((0, 5),) and mlp.critic_obs == ((0, 3), (5, 9))


def test_build_model_takes_a_model_config_or_a_mapping_and_adds_the_shape_checks() -> None:
    block = {"arch": "mlp", "hidden": [8], "actor_obs": 4}
    a, b = build_model(parse_model_config(block), VEC, A), build_model(block, VEC, A)
    assert [p.shape for p in a.parameters()] == [p.shape for p in b.parameters()]
    with pytest.raises(ModelConfigError, match="model.actor_obs"):  # needs the observation size
        build_model({**block, "actor_obs": 11}, VEC, A)


def test_grown_merges_branch_keys_and_rejects_backbone_keys() -> None:
    plain = parse_model_config({"arch": "dpnet-mlp", "hidden": [8, 8], "span": 0, "backbone_gating": False})
    grown = plain.grown({"span": 2, "backbone_gating": True}, "s.grow_model")
    assert isinstance(grown, ModelConfig) and grown.spec.branches.span == 2 and grown["hidden"] == [8, 8]
    assert plain["span"] == 0  # unchanged
    for changes, message in (({"hidden": [4, 4]}, "s.grow_model.hidden: not a branch key; growth keeps"),
                             ({"spn": 2}, "s.grow_model.spn: not a branch key (did you mean 'span'?)"),
                             ({"gate_hidden": [4, 4, 4]}, "s.grow_model.gate_hidden: expected one integer or 2")):
        with pytest.raises(ModelConfigError) as info:
            plain.grown(changes, "s.grow_model")
        assert str(info.value).startswith(message)
    with pytest.raises(ModelConfigError, match="s.grow_model: growth needs a model of arch dpnet-mlp or dpnet-cnn"):
        parse_model_config({"arch": "mlp"}).grown({"span": 2}, "s.grow_model")
