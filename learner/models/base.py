"""The seam every policy network plugs into.

A model maps a batch of observations ``[N, *obs_shape]`` to a :class:`ModelOutput`: the policy's
distribution parameters (logits for a categorical head, means for a Gaussian head), the state value,
and -- when asked with ``record=True`` -- what the forward pass recorded for analysis (DPNet gate
activations and module outputs for effective decision depth, Appendix F).

The learner, the actors and the analysis tools only ever talk to this interface, so DPNet, the plain
baselines and any later architecture are interchangeable through the ``model:`` config block.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from learner.models.settings import check_head_gain  # noqa: F401  (torch-free; re-exported, its old home)


@dataclass
class ModelOutput:
    """What one forward pass returns.

    Attributes:
        policy: ``[N, A]`` logits (categorical head) or means (Gaussian head).
        value: ``[N]`` state values.
        log_std: ``[A]`` or ``[N, A]`` log standard deviations for a Gaussian head, else ``None``.
        record: analysis records of the forward pass (empty unless ``record=True`` was asked); a
            sequence forward records over its ``T * B`` samples flattened time-major.
        core: a recurrent model's sequence forward: the core state after every step, ``{name: [T, B, ...]}``
            (empty otherwise).
    """

    policy: torch.Tensor
    value: torch.Tensor
    log_std: torch.Tensor | None = None
    record: dict[str, Any] = field(default_factory=dict)
    core: dict[str, torch.Tensor] = field(default_factory=dict)


class ActorCritic(nn.Module):
    """Abstract actor-critic: subclasses implement :meth:`forward`.

    ``head`` is ``"categorical"`` or ``"gaussian"``; ``num_actions`` is the size of the (union) action
    space for a categorical head or the action dimension for a Gaussian head.

    The sequence API is one for every model: :meth:`forward_sequence` runs a time-major ``[T, B]``
    sequence from an initial state, zeroing the state where ``starts`` is true. A feed-forward model has
    no state (:meth:`core_shapes` is empty) and its sequence forward is its one-step forward over the
    flattened ``T * B`` observations; a recurrent model (``model.core``, :mod:`learner.models.core`)
    steps its core and has no one-step forward.
    """

    head: str = "categorical"
    num_actions: int = 0

    def forward(self, obs: torch.Tensor, record: bool = False) -> ModelOutput:  # pragma: no cover
        raise NotImplementedError

    def core_shapes(self) -> dict[str, tuple[int, ...]]:
        """The recurrent state per name, without the batch axis (empty: a feed-forward model)."""
        return {}

    @property
    def recurrent(self) -> bool:
        """Whether the model carries a state from step to step."""
        return bool(self.core_shapes())

    def initial_state(self, batch_size: int, device: torch.device | None = None,
                      dtype: torch.dtype | None = None) -> dict[str, torch.Tensor]:
        """The state before a column's first episode: zeros ``{name: [batch_size, ...]}``."""
        ref = next(self.parameters(), None)
        device = device if device is not None else (ref.device if ref is not None else None)
        dtype = dtype if dtype is not None else (ref.dtype if ref is not None else torch.float32)
        return {k: torch.zeros(batch_size, *s, device=device, dtype=dtype) for k, s in self.core_shapes().items()}

    def forward_sequence(self, obs: torch.Tensor, starts: torch.Tensor | None = None,
                         state: dict[str, torch.Tensor] | None = None,
                         record: bool = False) -> tuple[ModelOutput, dict[str, torch.Tensor]]:
        """Outputs ``[T, B, ...]`` of ``obs [T, B, ...]`` and the state after the last step.

        ``starts [T, B]`` bool marks the steps where a new episode starts (the state is zeroed before
        them); ``state`` is the state before obs[0] (None: :meth:`initial_state`). This feed-forward
        version ignores both and returns an empty state.
        """
        T, B = obs.shape[:2]
        out = self(obs.reshape(T * B, *obs.shape[2:]), record=record)
        log_std = out.log_std
        if log_std is not None and log_std.dim() > 1:
            log_std = log_std.reshape(T, B, *log_std.shape[1:])
        return ModelOutput(policy=out.policy.reshape(T, B, *out.policy.shape[1:]), value=out.value.reshape(T, B),
                           log_std=log_std, record=out.record), {}

    def value_from_state(self, obs: torch.Tensor, state: dict[str, torch.Tensor]) -> torch.Tensor:
        """Values ``[N]`` of ``obs [N, ...]``, each stepped from its row of ``state`` without a reset (a
        feed-forward model ignores the state)."""
        return self(obs).value


def default_head_gain(head: str) -> float | None:
    """The default ``policy_head_gain``: 0.01 for a Gaussian head, ``None`` (PyTorch's init) otherwise.

    A small Gaussian mean head makes the initial policy "hold the default pose plus exploration noise"
    (CleanRL's practice for continuous PPO). Measured on Go1 start observations with locomotion-quick's
    128x128 MLP: mean |a| 0.06 (max 0.14) with PyTorch's init, 5e-4 (max 2e-3) with gain 0.01.
    """
    return 0.01 if head == "gaussian" else None


def default_value_gain(head: str) -> float | None:
    """The default ``value_head_gain``: 0 (a constant critic at init) for a Gaussian head, else ``None``.

    A random critic is a random function of the next observation, which for joint-position control holds
    the joints the action just moved, so ``A_t = r_t + gamma V(x_{t+1}) - V(x_t)`` correlates with the
    action noise in a fixed direction until the critic has learnt something. A zero value head removes
    that bias at the start (CleanRL-style small-output init for the critic).
    """
    return 0.0 if head == "gaussian" else None


def init_heads(policy_head: nn.Linear, value_head: nn.Linear, head: str, policy_gain: float | str | None,
               value_gain: float | str | None) -> None:
    """Initialise both heads with their gains ("default": by head, see the two ``default_*`` functions)."""
    p_gain = default_head_gain(head) if policy_gain == "default" else policy_gain
    v_gain = default_value_gain(head) if value_gain == "default" else value_gain
    init_policy_head(policy_head, p_gain)  # type: ignore[arg-type]
    init_policy_head(value_head, v_gain)  # type: ignore[arg-type]


def init_policy_head(layer: nn.Linear, gain: float | None) -> None:
    """Orthogonal weights with ``gain`` (zeros for 0) and zero bias; ``gain=None`` keeps PyTorch's init."""
    if gain is None:
        return
    with torch.no_grad():
        if gain == 0:
            layer.weight.zero_()
        else:
            nn.init.orthogonal_(layer.weight, gain=float(gain))
        layer.bias.zero_()

