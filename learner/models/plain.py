"""Plain baselines: a CNN (pixels or embedded glyph ids) and an MLP, with a categorical or Gaussian head.

The ``cnn`` defaults are the shared comparison model of the peer benchmarks: 9x9 glyph ids ->
Embedding(5977, 16) -> two valid 3x3 convolutions of 32 channels (ELU) -> FC 128 (ELU) -> policy and
value heads (213,209 parameters with 8 actions).

Config keys (``model:`` block):
    cnn: embedding_dim, num_embeddings, channels, kernel, stride, padding, pool, hidden, activation,
        shared_trunk, init_log_std, policy_head_gain, value_head_gain, core, glyph_map (the encoders of a
        ``glyph-map`` observation: the convs run on the full map; :mod:`learner.models.glyph_map`)
    mlp: hidden, activation, shared_trunk, init_log_std, policy_head_gain, value_head_gain, core, mean_limit
        (bound the Gaussian mean with a tanh), actor_obs / critic_obs (the observation values the policy /
        the critic reads: N for the first N, or a list of ``[start, end)`` ranges; default all. An
        asymmetric critic reads privileged values appended to the observation, e.g. the quadruped's
        ``privileged_obs``, that the policy does not; needs ``shared_trunk: false``; dpnet-mlp takes the same
        keys: :mod:`learner.models.obs_ranges`)

``policy_head_gain`` / ``value_head_gain``: orthogonal init of the policy / value head with this gain
(0: zeros) and zero bias, or null for PyTorch's default; the defaults are 0.01 / 0 for a Gaussian head
and null / null for a categorical one (``learner.models.base.default_head_gain``, ``default_value_gain``).

``core``: ``{kind: lstm, hidden: H}`` puts an LSTM between each trunk's feature vector and the heads
(one per trunk; :mod:`learner.models.core`); ``{kind: none}`` (the default) keeps the model feed-forward.
"""
from __future__ import annotations

import functools
from typing import Any, Mapping, Optional

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from learner.models.base import ActorCritic, ModelOutput, check_head_gain, init_heads
from learner.models.core import NO_CORE, CoreConfig, TrunkCoreActorCritic, parse_core
from learner.models.errors import ModelConfigError
from learner.models.glyph_map import build_plain_trunk, glyph_map_layout, parse_glyph_map, plain_conv_layers
from learner.models.inputs import ObservationInput, head_for
from learner.models.obs_ranges import check_obs_trunks
from learner.models.obs_select import ObsSelect, obs_select
from learner.models.plain_config import CNN_DEFAULTS, MLP_DEFAULTS

_ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}


def take(params: Mapping[str, Any], defaults: Mapping[str, Any], arch: str) -> dict[str, Any]:
    """Merge ``params`` over ``defaults``, rejecting unknown keys with a ModelConfigError."""
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise ModelConfigError(f"model.{unknown[0]}: unknown key for arch {arch!r}; expected one of {sorted(defaults)}")
    return {**defaults, **params}


def activation(name: str, key: str = "model.activation") -> type[nn.Module]:
    """The activation class called ``name``."""
    if name not in _ACTIVATIONS:
        raise ModelConfigError(f"{key}: expected one of {sorted(_ACTIVATIONS)}, got {name!r}")
    return _ACTIVATIONS[name]


class _Trunk(nn.Module):
    def __init__(self, adapter: ObservationInput, body: nn.Module) -> None:
        super().__init__()
        self.adapter, self.body = adapter, body

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.body(self.adapter(obs))


class PlainActorCritic(TrunkCoreActorCritic):
    """Actor-critic on one shared trunk, or two trunks of identical architecture (``shared_trunk: false``),
    with an optional recurrent core per trunk before the heads (``core``, :mod:`learner.models.core`)."""

    def __init__(self, make_trunk: Any, feature_dim: int, head: str, num_actions: int,
                 shared_trunk: bool, init_log_std: float, mean_limit: Any = None,
                 policy_head_gain: Any = "default", value_head_gain: Any = "default",
                 core: CoreConfig = NO_CORE) -> None:
        super().__init__()
        self.head, self.num_actions = head, num_actions
        self.mean_limit = None if mean_limit is None else float(mean_limit)
        self.actor_trunk = make_trunk()
        self.critic_trunk = None if shared_trunk else make_trunk()
        head_dim = self.attach_cores(core, feature_dim)
        self.policy_head = nn.Linear(head_dim, num_actions)
        self.value_head = nn.Linear(head_dim, 1)
        init_heads(self.policy_head, self.value_head, head, policy_head_gain, value_head_gain)
        self.log_std = nn.Parameter(torch.full((num_actions,), float(init_log_std))) if head == "gaussian" else None

    def trunk_features(self, obs: torch.Tensor, record: bool) -> tuple[torch.Tensor, Optional[torch.Tensor],
                                                                         dict[str, Any]]:
        feat = self.actor_trunk(obs)
        return feat, None if self.critic_trunk is None else self.critic_trunk(obs), {}

    def heads(self, feat: torch.Tensor, vfeat: torch.Tensor, record: dict[str, Any]) -> ModelOutput:
        policy = self.policy_head(feat)
        if self.mean_limit is not None:  # Gaussian mean bounded to [-limit, limit] (the samples are not)
            policy = self.mean_limit * torch.tanh(policy / self.mean_limit)
        return ModelOutput(policy=policy, value=self.value_head(vfeat).squeeze(-1), log_std=self.log_std)


def build_cnn(params: Mapping[str, Any], obs_space: gym.spaces.Box, action_space: gym.Space) -> ActorCritic:
    """The plain CNN (defaults: the peers' 213k-parameter glyph model)."""
    p = take(params, CNN_DEFAULTS, "cnn")
    act = activation(p["activation"])
    head, n = head_for(action_space)

    def make_trunk() -> nn.Module:
        adapter = ObservationInput(obs_space, int(p["embedding_dim"]), int(p["num_embeddings"]), cnn_arch="cnn")
        layers = plain_conv_layers(adapter.out_shape[0], p, act)
        layers.append(nn.Flatten())
        with torch.no_grad():
            flat = nn.Sequential(*layers)(torch.zeros(1, *adapter.out_shape)).shape[-1]
        for h in p["hidden"]:
            layers += [nn.Linear(flat, int(h)), act()]
            flat = int(h)
        trunk = _Trunk(adapter, nn.Sequential(*layers))
        trunk.out_dim = flat  # type: ignore[attr-defined]
        return trunk

    layout = glyph_map_layout(obs_space, parse_glyph_map(p["glyph_map"], "model.glyph_map"), "cnn")
    if layout is not None:  # env.observation: glyph-map: map, crop and blstats encoders
        make_trunk = functools.partial(build_plain_trunk, layout, p, act)  # type: ignore[assignment]
    feature_dim = make_trunk().out_dim
    return PlainActorCritic(make_trunk, feature_dim, head, n, bool(p["shared_trunk"]), float(p["init_log_std"]),
                            policy_head_gain=check_head_gain(p["policy_head_gain"], "model.policy_head_gain"),
                            value_head_gain=check_head_gain(p["value_head_gain"], "model.value_head_gain"),
                            core=parse_core(p["core"]))


def build_mlp(params: Mapping[str, Any], obs_space: gym.spaces.Box, action_space: gym.Space) -> ActorCritic:
    """A plain MLP on a flat observation vector (optionally an asymmetric critic, ``actor_obs``)."""
    p = take(params, MLP_DEFAULTS, "mlp")
    if p["mean_limit"] is not None and (head_for(action_space)[0] != "gaussian" or float(p["mean_limit"]) <= 0):
        raise ModelConfigError("model.mean_limit: a positive number, for a Gaussian head only")
    act = activation(p["activation"])
    head, n = head_for(action_space)
    in_dim = int(np.prod(obs_space.shape))
    actor_obs = obs_select(p["actor_obs"], "model.actor_obs", in_dim)
    critic_obs = obs_select(p["critic_obs"], "model.critic_obs", in_dim)
    selects = actor_obs is not None or critic_obs is not None
    check_obs_trunks(p["actor_obs"], p["critic_obs"], bool(p["shared_trunk"]))
    if selects and not p["hidden"]:
        raise ModelConfigError("model.actor_obs / critic_obs: need at least one hidden layer")

    def make_trunk(select: Optional[ObsSelect] = None) -> nn.Module:
        layers: list[nn.Module] = [nn.Flatten()] + ([select] if select is not None else [])
        d = in_dim if select is None else select.out_dim
        for h in p["hidden"]:
            layers += [nn.Linear(d, int(h)), act()]
            d = int(h)
        return _Trunk(ObservationInput(obs_space, 0), nn.Sequential(*layers))

    feature_dim = int(p["hidden"][-1]) if p["hidden"] else in_dim
    model = PlainActorCritic(make_trunk, feature_dim, head, n, bool(p["shared_trunk"]), float(p["init_log_std"]),
                             p["mean_limit"], check_head_gain(p["policy_head_gain"], "model.policy_head_gain"),
                             check_head_gain(p["value_head_gain"], "model.value_head_gain"), parse_core(p["core"]))
    if selects:  # trunks on their own inputs
        model.actor_trunk = make_trunk(actor_obs)
        model.critic_trunk = make_trunk(critic_obs)
    return model
