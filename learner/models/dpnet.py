"""Builders for the ``dpnet-mlp`` and ``dpnet-cnn`` architectures (registered in ``learner.models``).

The pieces live in their own modules: ``dpnet_config`` (keys and validation), ``dpnet_layers`` (gates,
processing modules, backbone layers), ``dpnet_stack`` (eq. 2-4 and 8-10), ``dpnet_mlp`` / ``dpnet_cnn``
(trunks), ``dpnet_model`` (heads), ``edd`` (Appendix F), ``growth`` (plain -> DPNet) and ``info``
(parameters and FLOPs).

Example blocks::

    model: {arch: dpnet-mlp, hidden: [402, 280, 295, 136, 94], span: 3, gating: light,
            gate_hidden: [80, 80, 80, 40, 40]}
    model: {arch: dpnet-cnn, channels: [32, 32, 32], pool: [3, 2], hidden: [512], span: 2}
    model: {arch: dpnet-mlp, hidden: [256, 128], actor_obs: [[0, 921]], critic_obs: [[0, 936]]}  # asymmetric critic
"""
from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from learner.models.dpnet_cnn import CNNTrunk
from learner.models.dpnet_config import parse_cnn, parse_mlp
from learner.models.dpnet_mlp import MLPTrunk
from learner.models.dpnet_model import DPNetActorCritic
from learner.models.errors import ModelConfigError
from learner.models.inputs import NUM_GLYPHS, head_for
from learner.models.obs_select import obs_select


def _box(obs_space: gym.Space) -> gym.spaces.Box:
    if not isinstance(obs_space, gym.spaces.Box):
        raise ModelConfigError(f"model: expected a gymnasium Box observation space, got {obs_space}")
    return obs_space


def build_dpnet_mlp(params: Mapping[str, Any], obs_space: gym.spaces.Box,
                    action_space: gym.Space) -> DPNetActorCritic:
    """DPNet-MLP actor-critic on a flat float observation vector (Appendix B)."""
    cfg = parse_mlp(params)
    box = _box(obs_space)
    if len(box.shape) != 1:
        raise ModelConfigError(f"model.arch: dpnet-mlp needs a flat observation vector, got shape {box.shape}")
    head_for(action_space)
    obs_dim = int(np.prod(box.shape))
    selects = {"actor": obs_select(cfg.actor_obs, "model.actor_obs", obs_dim),
               "critic": obs_select(cfg.critic_obs, "model.critic_obs", obs_dim)}
    in_dims = {role: obs_dim if sel is None else sel.out_dim for role, sel in selects.items()}
    return DPNetActorCritic(lambda role: MLPTrunk(cfg, in_dims[role]), cfg.shared_trunk, cfg.init_log_std,
                            {"arch": "dpnet-mlp", **params}, box, action_space, cfg.policy_head_gain,
                            cfg.value_head_gain, cfg.core, selects)


def build_dpnet_cnn(params: Mapping[str, Any], obs_space: gym.spaces.Box,
                    action_space: gym.Space) -> DPNetActorCritic:
    """DPNet-CNN actor-critic on pixels ``[C, H, W]`` or glyph ids ``[H, W]`` (Appendix D)."""
    cfg = parse_cnn(params, NUM_GLYPHS)
    box = _box(obs_space)
    head_for(action_space)
    return DPNetActorCritic(lambda role: CNNTrunk(cfg, box), cfg.shared_trunk, cfg.init_log_std,
                            {"arch": "dpnet-cnn", **params}, box, action_space, cfg.policy_head_gain,
                            cfg.value_head_gain, cfg.core)
