"""Observation normalisation with running statistics (for continuous-control observations).

``NormalizedActorCritic`` wraps any :class:`ActorCritic`: ``forward`` standardises observations with
a running mean and variance held in buffers, so they travel with ``state_dict()`` -- into the
checkpoint and, through the published parameters, to every actor. Only the learner calls
:meth:`update` (once per batch, before the loss), so actors and learner always normalise alike.
Enabled with ``normalize_obs: true`` in a ``model:`` block.
"""
from __future__ import annotations

import contextlib
from typing import Iterator, Optional

import torch
from torch import nn

from learner.models.base import ActorCritic, ModelOutput


class RunningMeanStd(nn.Module):
    """Running mean/variance over the leading dimension (Chan et al. parallel update), in float64."""

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(0.0, dtype=torch.float64))
        self.clip, self.eps = clip, eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``[N, *shape]`` into the statistics."""
        x = x.detach().to(torch.float64).reshape(-1, *self.mean.shape)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / total
        self.var.copy_((self.var * self.count + b_var * n + delta.pow(2) * self.count * n / total) / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``clip((x - mean) / sqrt(var + eps), -clip, clip)`` in the input's float dtype."""
        mean, std = self.mean.to(x.dtype), torch.sqrt(self.var + self.eps).to(x.dtype)
        return torch.clamp((x - mean) / std, -self.clip, self.clip)


class NormalizedActorCritic(ActorCritic):
    """An actor-critic whose observations are standardised by running statistics."""

    def __init__(self, inner: ActorCritic, obs_shape: tuple[int, ...], clip: float = 10.0) -> None:
        super().__init__()
        self.inner = inner
        self.obs_norm = RunningMeanStd(tuple(obs_shape), clip=clip)
        self.head, self.num_actions = inner.head, inner.num_actions
        self._given_normalized = False

    def update_normalizer(self, obs: torch.Tensor) -> None:
        """Learner only: fold a batch of raw observations into the statistics."""
        self.obs_norm.update(obs)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` standardised with the current statistics (what :meth:`forward` feeds the inner network)."""
        return self.obs_norm(obs.float())

    @contextlib.contextmanager
    def given_normalized(self) -> Iterator[None]:
        """Within the block every forward takes observations already passed through :meth:`normalize`: the
        learner standardises a batch once for all the epochs of an update instead of once per forward
        (the statistics do not change during an update, and the operation is elementwise, so the result is
        the same to the bit)."""
        before, self._given_normalized = self._given_normalized, True
        try:
            yield
        finally:
            self._given_normalized = before

    def _input(self, obs: torch.Tensor) -> torch.Tensor:
        return obs if self._given_normalized else self.obs_norm(obs.float())

    def forward(self, obs: torch.Tensor, record: bool = False) -> ModelOutput:
        return self.inner(self._input(obs), record=record)

    def core_shapes(self) -> dict[str, tuple[int, ...]]:
        return self.inner.core_shapes()

    def forward_sequence(self, obs: torch.Tensor, starts: Optional[torch.Tensor] = None,
                         state: Optional[dict[str, torch.Tensor]] = None,
                         record: bool = False) -> tuple[ModelOutput, dict[str, torch.Tensor]]:
        return self.inner.forward_sequence(self._input(obs), starts, state, record)

    def value_from_state(self, obs: torch.Tensor, state: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.inner.value_from_state(self._input(obs), state)
