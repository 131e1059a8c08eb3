"""The values one trunk of an asymmetric actor-critic reads (``model.actor_obs`` / ``critic_obs``).

:func:`obs_select` checks a key's ranges against the observation size
(:mod:`learner.models.obs_ranges`) and returns an :class:`ObsSelect`, or None where the trunk reads the
whole vector, so a model without the keys runs exactly as before (no extra op, no extra state).
"""
from __future__ import annotations

from typing import Any, Optional

import torch
from torch import nn

from learner.models.obs_ranges import obs_index, parse_obs_ranges


class ObsSelect(nn.Module):
    """Keeps the listed ``[start, end)`` ranges of the last dimension, in order.

    One range is a slice, several are gathered with ``index_select``; either way the result is a new
    contiguous tensor, so a trunk computes bit for bit what it computes on those columns given alone
    (a strided view can round differently in the matrix products). ``index`` (the positions read) is a
    non-persistent buffer: it moves with the model and stays out of checkpoints.
    """

    def __init__(self, ranges: tuple[tuple[int, int], ...]) -> None:
        super().__init__()
        self.ranges = tuple((int(a), int(b)) for a, b in ranges)
        positions = obs_index(self.ranges)
        self.out_dim = len(positions)
        self.register_buffer("index", torch.tensor(positions, dtype=torch.int64), persistent=False)
        self._slice = slice(*self.ranges[0]) if len(self.ranges) == 1 else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [..., D]`` -> ``[..., out_dim]``."""
        if self._slice is not None:
            return x[..., self._slice].contiguous()
        return x.index_select(-1, self.index)

    def extra_repr(self) -> str:
        return ", ".join(f"[{a}, {b})" for a, b in self.ranges)


def obs_select(value: Any, key: str, in_dim: int) -> Optional[ObsSelect]:
    """The selection ``value`` (an ``actor_obs`` / ``critic_obs`` value or its parsed ranges) asks of
    an ``in_dim``-value observation; None when it reads every value in order.

    Raises:
        ModelConfigError: naming ``key``, when the value is malformed or a range passes ``in_dim``.
    """
    ranges = parse_obs_ranges(value, key, in_dim)
    if ranges is None or obs_index(ranges) == list(range(in_dim)):
        return None
    return ObsSelect(ranges)
