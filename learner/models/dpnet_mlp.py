"""DPNet-MLP trunk: slice encoders, then the branched MLP policy block (Appendix B, Fig. S2).

Features: F_0 is the encoded observation (encoder codes + pass-through dims), F_i the output of hidden
layer i (``hidden[i-1]`` units). Processing modules are ``proc_layers``-layer MLPs whose hidden width is
the target feature's width unless ``proc_hidden`` says otherwise; gates are ``gate_layers``-layer MLPs.
"""
from __future__ import annotations

import torch
from torch import nn

from learner.models.dpnet_config import MLPConfig
from learner.models.dpnet_layers import Gate, LinearLayer, ProcessingMLP, default_init
from learner.models.dpnet_stack import DPNetStack, Shape
from learner.models.edd import LayerRecord
from learner.models.encoders import SliceEncoders


class MLPTrunk(nn.Module):
    """Flat observation ``[N, D]`` -> feature ``[N, hidden[-1]]`` through a DPNet stack."""

    def __init__(self, cfg: MLPConfig, obs_dim: int) -> None:
        super().__init__()
        b = cfg.branches
        self.encoders = SliceEncoders(obs_dim, cfg.encoders, cfg.activation)
        widths = [self.encoders.out_dim, *cfg.hidden]
        shapes: list[Shape] = [(w,) for w in widths]
        backbone = [LinearLayer(a, c, cfg.activation) for a, c in zip(widths[:-1], widths[1:])]

        def make_proc(src: Shape, dst: Shape, target: int) -> nn.Module:
            return ProcessingMLP(src[0], dst[0], b.proc_hidden or dst[0], b.proc_layers, cfg.activation,
                                 b.init.proc_scale)

        def make_gate(src: Shape, dst: Shape, target: int, init_value: float) -> nn.Module:
            return Gate(src[0], dst[0], b.gate_width(target), b.gate_layers, cfg.activation, init_value,
                        b.init.gate_scale, spatial=False)

        self.stack = DPNetStack(shapes, backbone, b, make_proc, make_gate)
        self.out_dim = widths[-1]
        if b.init.backbone == "default":
            default_init(self.stack.backbone)
            default_init(self.encoders)

    def forward(self, obs: torch.Tensor, records: list[LayerRecord] | None = None) -> torch.Tensor:
        """Trunk feature for ``obs``; fills ``records`` with the stack's per-layer records if given."""
        return self.stack(self.encoders(obs.float().flatten(1)), records)
