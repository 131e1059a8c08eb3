"""Slice encoders in front of a DPNet-MLP stack (the image adapter is ``learner.models.inputs``).

:class:`SliceEncoders` encodes slices of a flat observation vector with small MLPs (Appendix B: the
  scandot encoder with hidden 64, 20 and the past-joint encoder 64 -> 32) and concatenates the codes
with the untouched remainder of the vector (commands, IMU, ...), which then feeds the policy block.
DPNet branches only on the policy block, not inside the encoders.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from learner.models.dpnet_config import EncoderConfig
from learner.models.dpnet_layers import he_init, mlp
from learner.models.errors import ModelConfigError


class SliceEncoders(nn.Module):
    """Encodes ``obs[:, start:start+size]`` per encoder and concatenates codes with the other dims.

    Each encoder is an MLP through ``hidden`` (and ``out`` if given) with the activation after every
    layer. The output order is: encoders in config order, then the pass-through dims in index order.
    """

    def __init__(self, in_dim: int, encoders: tuple[EncoderConfig, ...], activation: str) -> None:
        super().__init__()
        self.slices: list[tuple[str, int, int]] = []
        used = np.zeros(in_dim, dtype=bool)
        nets: dict[str, nn.Module] = {}
        for k, enc in enumerate(encoders):
            if enc.start + enc.size > in_dim:
                raise ModelConfigError(f"model.encoders[{k}]: slice [{enc.start}, {enc.start + enc.size}) does not "
                                       f"fit the observation vector of size {in_dim}")
            if enc.name in nets or "." in enc.name:
                raise ModelConfigError(f"model.encoders[{k}].name: {enc.name!r} is repeated or contains '.'")
            widths = [enc.size, *enc.hidden] + ([enc.out] if enc.out is not None else [])
            nets[enc.name] = he_init(mlp(widths, activation, final_activation=True))
            self.slices.append((enc.name, enc.start, enc.size))
            used[enc.start:enc.start + enc.size] = True
        self.nets = nn.ModuleDict(nets)
        self.register_buffer("rest", torch.as_tensor(np.flatnonzero(~used), dtype=torch.long), persistent=False)
        self.out_dim = sum(e.out_dim for e in encoders) + int((~used).sum())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The policy block's input F_0."""
        if not self.slices:
            return x
        parts = [self.nets[name](x[:, start:start + size]) for name, start, size in self.slices]
        if self.rest.numel():
            parts.append(x.index_select(1, self.rest))
        return torch.cat(parts, dim=1)
