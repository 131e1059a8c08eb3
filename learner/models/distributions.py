"""Action distributions shared by the actors (sampling) and the learner (log-probabilities, entropy).

Two heads, as pure functions over tensors rather than ``torch.distributions`` objects, so that the actor
and the learner provably use the same arithmetic:

* **Masked categorical.** A task may expose only part of the union action space the head is sized for.
  ``mask`` is a bool tensor broadcastable to ``logits`` ``[..., A]`` with ``True`` = legal. Illegal logits
  are replaced by the most negative finite value of the dtype (not ``-inf``), so illegal actions get exactly
  zero probability, are never sampled, contribute exactly zero entropy, and receive exactly zero gradient --
  with no NaNs in the forward or the backward pass. (CORA slices logits only when sampling, so its entropy
  bonus pushes probability onto actions a task cannot take; dpnet masks in sampling, loss and entropy.)
  ``mask=None`` means every action is legal. A row with no legal action at all is a caller bug; it yields a
  uniform distribution over all actions (and zero entropy) rather than NaNs.
* **Diagonal Gaussian.** ``mean`` ``[..., A]`` and ``log_std`` broadcastable to it (``[A]`` for a
  state-independent std); log-probabilities and entropies are summed over the last (action) dimension.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _check_mask(logits: torch.Tensor, mask: torch.Tensor | None) -> None:
    if mask is None:
        return
    if mask.dtype != torch.bool:
        raise TypeError(f"mask: expected a bool tensor (True = legal), got dtype {mask.dtype}")
    try:
        broadcast = torch.broadcast_shapes(mask.shape, logits.shape)
    except RuntimeError:
        broadcast = None
    if broadcast != logits.shape:
        raise ValueError(f"mask: shape {tuple(mask.shape)} does not broadcast to logits {tuple(logits.shape)}")


def masked_logits(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """``logits`` with illegal actions set to the dtype's most negative finite value.

    Finite rather than ``-inf`` so that softmax stays NaN-free even for a row without legal actions.
    """
    _check_mask(logits, mask)
    if mask is None:
        return logits
    return logits.masked_fill(~mask, torch.finfo(logits.dtype).min)


def categorical_log_probs(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Log-probabilities of every action, ``[..., A]``; illegal actions get a huge negative number."""
    return torch.log_softmax(masked_logits(logits, mask), dim=-1)


def categorical_probs(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Probabilities of every action, ``[..., A]``; exactly zero for illegal actions."""
    return torch.softmax(masked_logits(logits, mask), dim=-1)


def categorical_log_prob(logits: torch.Tensor, mask: torch.Tensor | None, actions: torch.Tensor) -> torch.Tensor:
    """Log-probability of ``actions`` (integer, shape ``logits.shape[:-1]``) under the masked categorical.

    An illegal action gets a log-probability near the dtype's minimum; it is not checked here (that would
    force a device sync), so the actor must only ever emit legal actions.
    """
    if actions.shape != logits.shape[:-1]:
        raise ValueError(f"actions: expected shape {tuple(logits.shape[:-1])}, got {tuple(actions.shape)}")
    log_probs = categorical_log_probs(logits, mask)
    return log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)


def categorical_entropy(logits: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Entropy of the masked categorical, shape ``logits.shape[:-1]``, over legal actions only.

    ``0 * log 0`` is taken as 0 by zeroing the *log-probabilities* of illegal actions with ``where`` before the
    product, so they add exactly zero to the value and to the gradient even if ``log p`` overflowed to
    ``-inf`` (a ``where`` on the product instead would leak ``0 * -inf = NaN`` into the backward pass).
    """
    log_probs = categorical_log_probs(logits, mask)
    probs = log_probs.exp()
    if mask is not None:
        log_probs = torch.where(mask, log_probs, torch.zeros((), dtype=log_probs.dtype, device=log_probs.device))
    return -(probs * log_probs).sum(dim=-1)


@torch.no_grad()
def categorical_sample(
    logits: torch.Tensor, mask: torch.Tensor | None, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Sample actions (int64, shape ``logits.shape[:-1]``); illegal actions have zero probability and never come up.

    ``generator`` makes sampling reproducible (tests, evaluation) without touching the global RNG.
    """
    probs = categorical_probs(logits, mask)
    flat = probs.reshape(-1, probs.shape[-1])
    samples = torch.multinomial(flat, num_samples=1, generator=generator)
    return samples.reshape(probs.shape[:-1])


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """Log-density of ``actions`` ``[..., A]`` under ``N(mean, exp(log_std)^2)``, summed over the last dim."""
    if actions.shape != mean.shape:
        raise ValueError(f"actions: expected shape {tuple(mean.shape)} (that of mean), got {tuple(actions.shape)}")
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - _HALF_LOG_2PI).sum(dim=-1)


def gaussian_entropy(log_std: torch.Tensor, shape: Sequence[int] | None = None) -> torch.Tensor:
    """Entropy of the diagonal Gaussian, summed over the last dim, with batch shape ``shape[:-1]``.

    ``shape`` is the full ``[..., A]`` shape of the means/actions, so a state-independent ``log_std`` ``[A]``
    gives one entropy per sample; ``None`` uses ``log_std``'s own shape. The entropy does not depend on the mean.
    """
    per_dim = log_std + (0.5 + _HALF_LOG_2PI)
    if shape is not None:
        per_dim = per_dim.expand(*shape)
    return per_dim.sum(dim=-1)


@torch.no_grad()
def gaussian_sample(
    mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Sample actions ``mean + exp(log_std) * eps`` with ``eps ~ N(0, I)``, shape ``mean.shape``, without gradient.

    Not reparameterised on purpose: the learner re-scores stored actions with :func:`gaussian_log_prob`.
    """
    eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
    return mean + torch.exp(log_std) * eps


__all__ = [
    "categorical_entropy",
    "categorical_log_prob",
    "categorical_log_probs",
    "categorical_probs",
    "categorical_sample",
    "gaussian_entropy",
    "gaussian_log_prob",
    "gaussian_sample",
    "masked_logits",
]
