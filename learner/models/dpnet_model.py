"""The DPNet actor-critic: policy and value heads on one or two DPNet trunks.

The paper uses separate actor and critic networks of identical architecture (Appendix B, D); that is
the default here. ``shared_trunk: true`` puts both heads on one trunk. With ``actor_obs`` /
``critic_obs`` (dpnet-mlp) each trunk reads its own columns of the observation (an
:class:`~learner.models.obs_select.ObsSelect` before it, e.g. an asymmetric critic that also reads
privileged values); without them the trunks read the observation as it comes.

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
from learner.models.obs_ranges import check_obs_trunks
from learner.models.obs_select import ObsSelect

CRITIC_RECORD_KEY = "dpnet_critic"


class DPNetActorCritic(TrunkCoreActorCritic):
    """Actor and critic DPNet trunks (or one shared trunk), an optional recurrent core per trunk
    (``core``, :mod:`learner.models.core`), and linear policy and value heads.

    Attributes kept for growth and model-info: ``config`` (the ``model:`` block, with ``arch``),
    ``obs_space``, ``action_space``, ``actor_select`` / ``critic_select`` (the columns each trunk reads:
    an :class:`~learner.models.obs_select.ObsSelect`, or None for the whole observation).

    ``make_trunk(role)`` builds the ``"actor"`` or the ``"critic"`` trunk; ``selects`` maps a role to
    its selection (a role left out reads everything). Selections hold no parameters or persistent
    buffers, so the state-dict keys are the same with or without them.
    """

    def __init__(self, make_trunk: Callable[[str], nn.Module], shared_trunk: bool, init_log_std: float,
                 config: Mapping[str, Any], obs_space: gym.spaces.Box, action_space: gym.Space,
                 policy_head_gain: float | str | None = "default",
                 value_head_gain: float | str | None = "default", core: CoreConfig = NO_CORE,
                 selects: Optional[Mapping[str, Optional[ObsSelect]]] = None) -> None:
        super().__init__()
        self.head, self.num_actions = head_for(action_space)
        self.config = dict(config)
        self.obs_space, self.action_space = obs_space, action_space
        selects = dict(selects or {})
        self.actor_select, self.critic_select = selects.get("actor"), selects.get("critic")
        check_obs_trunks(*(s.ranges if s is not None else None for s in (self.actor_select, self.critic_select)),
                         shared_trunk)
        self.actor_trunk = make_trunk("actor")
        self.critic_trunk = None if shared_trunk else make_trunk("critic")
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
        feat = self.actor_trunk(obs if self.actor_select is None else self.actor_select(obs), actor_rec)
        out: dict[str, Any] = {}
        vfeat = None
        if self.critic_trunk is not None:
            critic_rec: list[LayerRecord] | None = [] if record else None
            vobs = obs if self.critic_select is None else self.critic_select(obs)
            vfeat = self.critic_trunk(vobs, critic_rec)
            if record:
                out[CRITIC_RECORD_KEY] = critic_rec
        if record:
            out[RECORD_KEY] = actor_rec
        return feat, vfeat, out

    def heads(self, feat: torch.Tensor, vfeat: torch.Tensor, record: dict[str, Any]) -> ModelOutput:
        """Policy logits or means ``[N, A]`` and values ``[N]`` (the records passed along)."""
        return ModelOutput(policy=self.policy_head(feat), value=self.value_head(vfeat).squeeze(-1),
                           log_std=self.log_std, record=record)
