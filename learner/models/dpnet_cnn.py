"""DPNet-CNN trunk: input adapter, branched CNN blocks, an unbranched MLP tail (Appendix D, Fig. S5).

Features: F_0 is the adapted observation (pixels / 255, or embedded glyph ids), F_i the output of CNN
block i. Only the CNN blocks carry branches (Appendix D); the MLP tail (``hidden``, 512 in the paper)
follows the flattened F_L. Processing modules are ``proc_layers`` 'same'-padded convolutions, the first
one strided when the source is larger than the target (F_0 at 84x84 -> F_2 at 42x42); gates average
the source map over space and output one gate per target channel.

On a ``glyph-map`` observation (:mod:`learner.models.glyph_map`) the branched CNN blocks run on the
embedded full 21x79 map: that trunk holds the branches because it carries nearly all of the convolution
work and, of the parts in front of the tail, most parameters (``dpnet model-info`` prints each part).
The crop encoder (plain valid convs) and the blstats MLP are unbranched; their codes are concatenated
with the flattened (optionally ``map_pool``-ed) F_L before the unbranched MLP tail.
"""
from __future__ import annotations

import gymnasium as gym
import torch
from torch import nn

from learner.models.dpnet_config import CNNConfig
from learner.models.dpnet_layers import (ConvBlock, Gate, ProcessingConv, default_init, he_init, make_activation,
                                         stride_for)
from learner.models.dpnet_stack import DPNetStack, Shape
from learner.models.edd import LayerRecord
from learner.models.errors import ModelConfigError
from learner.models.glyph_map import GlyphMapInput, glyph_map_layout, map_reducer
from learner.models.inputs import ObservationInput


class CNNTrunk(nn.Module):
    """Image or glyph observation -> feature vector through a DPNet stack of CNN blocks."""

    def __init__(self, cfg: CNNConfig, obs_space: gym.spaces.Box) -> None:
        super().__init__()
        b = cfg.branches
        self.glyph_map = glyph_map_layout(obs_space, cfg.glyph_map, "dpnet-cnn")
        self.input: nn.Module
        if self.glyph_map is not None:  # map -> the branched blocks; crop, blstats -> plain encoders
            self.input = GlyphMapInput(self.glyph_map, cfg.embedding_dim, cfg.num_embeddings,
                                       type(make_activation(cfg.activation)))
        else:
            self.input = ObservationInput(obs_space, cfg.embedding_dim, cfg.num_embeddings, cnn_arch="dpnet-cnn")
        shapes: list[Shape] = [self.input.out_shape]
        backbone: list[nn.Module] = []
        for k, ch in enumerate(cfg.channels):
            block = ConvBlock(shapes[-1][0], ch, cfg.block_convs, cfg.kernel, cfg.activation,
                              cfg.pool if k == 0 else None)
            with torch.no_grad():
                shapes.append(tuple(block(torch.zeros(1, *shapes[-1])).shape[1:]))
            if min(shapes[-1][1:]) < 1:
                raise ModelConfigError(f"model.pool: CNN block {k + 1} leaves an empty feature map")
            backbone.append(block)

        def make_proc(src: Shape, dst: Shape, target: int) -> nn.Module:
            sh, sw = stride_for(src[1], dst[1]), stride_for(src[2], dst[2])
            if sh is None or sh != sw:
                raise ModelConfigError(f"model.span: no strided convolution maps a {src} feature to {dst}")
            return ProcessingConv(src[0], dst[0], b.proc_hidden or dst[0], b.proc_layers, cfg.kernel, sh,
                                  cfg.activation, b.init.proc_scale)

        def make_gate(src: Shape, dst: Shape, target: int, init_value: float) -> nn.Module:
            return Gate(src[0], dst[0], b.gate_width(target), b.gate_layers, cfg.activation, init_value,
                        b.init.gate_scale, spatial=True)

        self.stack = DPNetStack(shapes, backbone, b, make_proc, make_gate)
        flat = 1
        for s in shapes[-1]:
            flat *= int(s)
        tail: list[nn.Module] = [nn.Flatten()]
        if self.glyph_map is not None:
            self.reduce = map_reducer(self.glyph_map)
            with torch.no_grad():
                flat = int(self.reduce(torch.zeros(1, *shapes[-1])).shape[-1]) + self.input.side_dim
            tail = []
            for enc in (self.input.crop_encoder, self.input.blstats_encoder):  # the backbone path's init
                if b.init.backbone == "default":
                    default_init(enc)
                else:
                    he_init(enc)
        for h in cfg.hidden:
            tail += [nn.Linear(flat, h), make_activation(cfg.activation)]
            flat = h
        self.tail = he_init(nn.Sequential(*tail))
        self.out_dim = flat
        if b.init.backbone == "default":
            default_init(self.stack.backbone)
            default_init(self.tail)

    def forward(self, obs: torch.Tensor, records: list[LayerRecord] | None = None) -> torch.Tensor:
        """Trunk feature for ``obs``; fills ``records`` with the stack's per-layer records if given."""
        if self.glyph_map is None:
            return self.tail(self.stack(self.input(obs), records))
        grid, side = self.input(obs)
        return self.tail(torch.cat([self.reduce(self.stack(grid, records)), side], dim=1))
