"""The DPNet actor-critic: policy and value heads on one or two DPNet trunks.

The paper uses separate actor and critic networks of identical architecture (Appendix B, D); that is
the default here. ``shared_trunk: true`` puts both heads on one trunk.

Heads (usable by the V-trace learner through :class:`~learner.models.base.ModelOutput`):
* categorical: ``policy`` = logits ``[N, A]`` over the task set's union action space; the legal-action
  mask is applied outside the model (``learner.models.distributions.masked_logits``).
* gaussian: ``policy`` = means ``[N, A]``; ``log_std`` = a learned state-independent ``[A]`` parameter
  starting at ``init_log_std``.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Optional

import gymnasium as gym
import torch
from torch import nn

from learner.models.base import ModelOutput, init_heads
from learner.models.core import NO_CORE, CoreConfig, TrunkCoreActorCritic
from learner.models.edd import RECORD_KEY, LayerRecord
from learner.models.inputs import head_for

CRITIC_RECORD_KEY = "dpnet_critic"


class DPNetActorCritic(TrunkCoreActorCritic):
    """Actor and critic DPNet trunks (or one shared trunk), an optional recurrent core per trunk
    (``core``, :mod:`learner.models.core`), and linear policy and value heads.

    Attributes kept for growth and model-info: ``config`` (the ``model:`` block, with ``arch``),
    ``obs_space``, ``action_space``.
    """

    def __init__(self, make_trunk: Callable[[], nn.Module], shared_trunk: bool, init_log_std: float,
                 config: Mapping[str, Any], obs_space: gym.spaces.Box, action_space: gym.Space,
                 policy_head_gain: float | str | None = "default",
                 value_head_gain: float | str | None = "default", core: CoreConfig = NO_CORE) -> None:
        super().__init__()
        self.head, self.num_actions = head_for(action_space)
        self.config = dict(config)
        self.obs_space, self.action_space = obs_space, action_space
        self.actor_trunk = make_trunk()
        self.critic_trunk = None if shared_trunk else make_trunk()
        feat = self.attach_cores(core, int(self.actor_trunk.out_dim))
        self.policy_head = nn.Linear(feat, self.num_actions)
        self.value_head = nn.Linear(feat, 1)
        init_heads(self.policy_head, self.value_head, self.head, policy_head_gain, value_head_gain)
        self.log_std = (nn.Parameter(torch.full((self.num_actions,), float(init_log_std)))
                        if self.head == "gaussian" else None)

    def trunk_features(self, obs: torch.Tensor, record: bool) -> tuple[torch.Tensor, Optional[torch.Tensor],
                                                                         dict[str, Any]]:
        """Trunk features; with ``record`` the per-layer records of the actor (``record["dpnet"]``) and,
        for a separate critic, of the critic (``"dpnet_critic"``) that
        :func:`learner.models.edd.effective_decision_depth` reads."""
        actor_rec: list[LayerRecord] | None = [] if record else None
        feat = self.actor_trunk(obs, actor_rec)
        out: dict[str, Any] = {}
        vfeat = None
        if self.critic_trunk is not None:
            critic_rec: list[LayerRecord] | None = [] if record else None
            vfeat = self.critic_trunk(obs, critic_rec)
            if record:
                out[CRITIC_RECORD_KEY] = critic_rec
        if record:
            out[RECORD_KEY] = actor_rec
        return feat, vfeat, out

    def heads(self, feat: torch.Tensor, vfeat: torch.Tensor, record: dict[str, Any]) -> ModelOutput:
        """Policy logits or means ``[N, A]`` and values ``[N]`` (the records passed along)."""
        return ModelOutput(policy=self.policy_head(feat), value=self.value_head(vfeat).squeeze(-1),
                           log_std=self.log_std, record=record)
