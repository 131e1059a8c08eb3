"""A recurrent core between a trunk's feature vector and the heads: encoder -> LSTM -> heads (IMPALA,
the MiniHack baselines).

``model.core``: ``{kind: none}`` (the default: a feed-forward model, exactly as without the key) or
``{kind: lstm, hidden: H}`` (``hidden`` defaults to 256). Every architecture (``cnn``, ``mlp``,
``dpnet-cnn``, ``dpnet-mlp``) takes it.

One core per trunk: a model with separate actor and critic trunks (the DPNet default, the plain MLP's
default and its ``actor_obs`` / ``critic_obs``) gets an actor core feeding the policy head and a critic
core feeding the value head, so the critic's privileged inputs never reach the policy through a shared
state; a shared trunk has one core feeding both heads. The state names (each ``[H]`` per column):
``h``, ``c`` for the actor's (or the shared) core, ``critic_h``, ``critic_c`` for the critic's.

State rules (the same in the actor and the learner, so the learner re-runs exactly what the actor did):
* ``forward_sequence(obs [T, B, ...], starts [T, B], state)`` zeroes a column's state *before* step t
  where ``starts[t]`` is true (a new episode starts with obs[t]), then steps the core.
* The state a step leaves (``h_t, c_t``) feeds the next step. ``ModelOutput.core`` keeps these post-step
  states ``[T, B, H]``; the learner reads the value of a truncated episode's last observation with the
  state the column had after its last step, before the reset (``value_from_state``).
* A recurrent model's one-step ``forward(obs)`` raises: without a state it has no meaning.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Optional

import torch
import torch.nn.functional as F
from torch import nn

from learner.models.base import ActorCritic, ModelOutput
from learner.models.errors import ModelConfigError
# the core block's parsing is torch-free (config loading needs it); re-exported here, its old home
from learner.models.settings import CORE_KINDS, DEFAULT_HIDDEN, NO_CORE, CoreConfig, parse_core, read_core  # noqa: F401

CRITIC_PREFIX = "critic_"


class LSTMCore(nn.Module):
    """An LSTM cell stepped over time with per-step resets (PyTorch's ``LSTMCell`` equations and init,
    written out with plain ops so ``torch.func`` transforms and every caller compute it the same way)."""

    def __init__(self, in_dim: int, hidden: int) -> None:
        super().__init__()
        self.in_dim, self.hidden, self.out_dim = int(in_dim), int(hidden), int(hidden)
        self.weight_ih = nn.Parameter(torch.empty(4 * hidden, in_dim))
        self.weight_hh = nn.Parameter(torch.empty(4 * hidden, hidden))
        self.bias_ih = nn.Parameter(torch.empty(4 * hidden))
        self.bias_hh = nn.Parameter(torch.empty(4 * hidden))
        k = 1.0 / math.sqrt(hidden)
        for p in self.parameters():
            nn.init.uniform_(p, -k, k)

    def forward(self, x: torch.Tensor, starts: torch.Tensor, h: torch.Tensor,
                c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [T, B, D]``, ``starts [T, B]`` bool, initial ``h, c [B, H]`` -> the post-step states
        ``hs, cs [T, B, H]`` (``hs`` is the core's output)."""
        xs = F.linear(x, self.weight_ih, self.bias_ih)
        hs, cs = [], []
        for t in range(x.shape[0]):
            keep = (~starts[t]).unsqueeze(-1).to(x.dtype)
            h, c = h * keep, c * keep
            i, f, g, o = (xs[t] + F.linear(h, self.weight_hh, self.bias_hh)).chunk(4, -1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            hs.append(h)
            cs.append(c)
        return torch.stack(hs), torch.stack(cs)


def build_core(cfg: CoreConfig, in_dim: int) -> Optional[nn.Module]:
    """The core module ``cfg`` describes on ``in_dim`` features (None for ``kind: none``)."""
    if cfg.kind == "lstm":
        return LSTMCore(in_dim, cfg.hidden)
    if cfg.kind == "none":
        return None
    raise ModelConfigError(f"model.core.kind: unknown core {cfg.kind!r}")


def _flat(x: torch.Tensor) -> torch.Tensor:
    return x.reshape(x.shape[0] * x.shape[1], *x.shape[2:])


def _split(x: torch.Tensor, T: int, B: int) -> torch.Tensor:
    return x.reshape(T, B, *x.shape[1:])


class TrunkCoreActorCritic(ActorCritic):
    """An actor-critic of an actor trunk, an optional critic trunk, optional cores and two heads.

    Subclasses build ``actor_trunk`` / ``critic_trunk``, call :meth:`attach_cores` (which returns the
    heads' input width) and implement :meth:`trunk_features` and :meth:`heads`.
    """

    actor_core: Optional[nn.Module]
    critic_core: Optional[nn.Module]

    def attach_cores(self, cfg: CoreConfig, feature_dim: int) -> int:
        """Add one core per trunk (``cfg``; none for ``kind: none``); returns the heads' input width."""
        self.core_config = cfg
        self.actor_core = build_core(cfg, feature_dim)
        separate = getattr(self, "critic_trunk", None) is not None
        self.critic_core = build_core(cfg, feature_dim) if separate else None
        return cfg.hidden if cfg.recurrent else feature_dim

    def trunk_features(self, obs: torch.Tensor, record: bool) -> tuple[torch.Tensor, Optional[torch.Tensor],
                                                                         dict[str, Any]]:
        """``(actor feature [N, F], critic feature [N, F] or None for a shared trunk, records)``."""
        raise NotImplementedError  # pragma: no cover

    def heads(self, feat: torch.Tensor, vfeat: torch.Tensor, record: dict[str, Any]) -> ModelOutput:
        """The policy and value heads on the (core) features."""
        raise NotImplementedError  # pragma: no cover

    def core_shapes(self) -> dict[str, tuple[int, ...]]:
        out: dict[str, tuple[int, ...]] = {}
        for prefix, core in (("", self.actor_core), (CRITIC_PREFIX, self.critic_core)):
            if core is not None:
                out[prefix + "h"] = out[prefix + "c"] = (int(core.hidden),)
        return out

    def forward(self, obs: torch.Tensor, record: bool = False) -> ModelOutput:
        if self.actor_core is not None:
            raise TypeError("a recurrent model (model.core) has no one-step forward: use "
                            "forward_sequence(obs [T, B, ...], starts, state)")
        feat, vfeat, rec = self.trunk_features(obs, record)
        return self.heads(feat, feat if vfeat is None else vfeat, rec)

    def forward_sequence(self, obs: torch.Tensor, starts: Optional[torch.Tensor] = None,
                         state: Optional[Mapping[str, torch.Tensor]] = None,
                         record: bool = False) -> tuple[ModelOutput, dict[str, torch.Tensor]]:
        if self.actor_core is None:
            return super().forward_sequence(obs, starts, state, record)
        T, B = obs.shape[:2]
        feat, vfeat, rec = self.trunk_features(_flat(obs), record)
        state = dict(state) if state is not None else self.initial_state(B, feat.device, feat.dtype)
        starts = torch.zeros(T, B, dtype=torch.bool, device=feat.device) if starts is None else starts.bool()
        states: dict[str, torch.Tensor] = {}
        outs = []
        for prefix, core, x in (("", self.actor_core, feat), (CRITIC_PREFIX, self.critic_core, vfeat)):
            if core is None:
                continue
            hs, cs = core(_split(x, T, B), starts, state[prefix + "h"].to(x.dtype), state[prefix + "c"].to(x.dtype))
            states[prefix + "h"], states[prefix + "c"] = hs, cs
            outs.append(hs)
        y = outs[0]
        out = self.heads(_flat(y), _flat(outs[-1]), rec)
        out = _reshape_output(out, T, B)
        out.core = states
        return out, {k: v[-1] for k, v in states.items()}

    def value_from_state(self, obs: torch.Tensor, state: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Values ``[N]`` of observations ``[N, ...]`` stepped from the given per-row states (no reset):
        the truncation bootstrap of a recurrent model."""
        out, _ = self.forward_sequence(obs.unsqueeze(0), None, state)
        return out.value[0]


def _reshape_output(out: ModelOutput, T: int, B: int) -> ModelOutput:
    log_std = out.log_std
    if log_std is not None and log_std.dim() > 1:
        log_std = _split(log_std, T, B)
    return ModelOutput(policy=_split(out.policy, T, B), value=_split(out.value, T, B), log_std=log_std,
                       record=out.record)


def step_once(model: ActorCritic, obs: torch.Tensor, state: Optional[Mapping[str, torch.Tensor]],
              record: bool = False) -> tuple[ModelOutput, Optional[dict[str, torch.Tensor]]]:
    """One step of any model on ``obs [N, ...]``: a feed-forward one's ``forward`` (state stays None), a
    recurrent one's core from ``state`` (None: zeros; no reset) -> (outputs ``[N, ...]``, the new state)."""
    if not model.recurrent:
        return model(obs, record=record), None
    out, new = model.forward_sequence(obs.unsqueeze(0), None, state, record=record)
    log_std = out.log_std[0] if out.log_std is not None and out.log_std.dim() > 2 else out.log_std
    return ModelOutput(policy=out.policy[0], value=out.value[0], log_std=log_std, record=out.record), new


def reset_ended(state: Optional[Mapping[str, torch.Tensor]], ended: Any) -> Optional[dict[str, torch.Tensor]]:
    """``state`` with the rows where ``ended [N]`` (bool array) is true zeroed: the next observation there
    starts a new episode."""
    if state is None:
        return None
    keep = ~torch.as_tensor(ended, dtype=torch.bool)
    return {k: v * keep.unsqueeze(-1).to(v.dtype) for k, v in state.items()}

