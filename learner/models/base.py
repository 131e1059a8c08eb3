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


@dataclass
class ModelOutput:
    """What one forward pass returns.

    Attributes:
        policy: ``[N, A]`` logits (categorical head) or means (Gaussian head).
        value: ``[N]`` state values.
        log_std: ``[A]`` or ``[N, A]`` log standard deviations for a Gaussian head, else ``None``.
        record: analysis records of the forward pass (empty unless ``record=True`` was asked).
    """

    policy: torch.Tensor
    value: torch.Tensor
    log_std: torch.Tensor | None = None
    record: dict[str, Any] = field(default_factory=dict)


class ActorCritic(nn.Module):
    """Abstract actor-critic: subclasses implement :meth:`forward`.

    ``head`` is ``"categorical"`` or ``"gaussian"``; ``num_actions`` is the size of the (union) action
    space for a categorical head or the action dimension for a Gaussian head.
    """

    head: str = "categorical"
    num_actions: int = 0

    def forward(self, obs: torch.Tensor, record: bool = False) -> ModelOutput:  # pragma: no cover
        raise NotImplementedError
