"""The branched part of a DPNet: backbone layers B_1..B_L plus auxiliary branches and gates.

Features F_0 (the stack's input), F_1, ..., F_L. For each layer i = 1..L:

full variant (Sec. 3.2, eq. 2-4)::

    F~_{i-1} = S_{i-1,0}(F_{i-1}) * G^r_{i-1,0}(F_{i-1}) + F_{i-1}          (self-dilation)
    M^b_i    = G^b_i(F~_{i-1}) * B_i(F~_{i-1})                               (eq. 3)
    M^r_{j,n} = S_{j,n}(F_j) * G^r_{j,n}(F_j)                                (eq. 2)
    F_i      = M^b_i + sum_{n=1..N, i-n >= 0} M^r_{i-n,n}                    (eq. 4)

lightweight variant (Appendix C, eq. 8-10)::

    F~_{i-1} = S_{i-1,0}(F_{i-1}) + F_{i-1}                                  (eq. 8)
    M^r_i    = sum_{n=1..N, i-n >= 0} S_{i-n,n}(F_{i-n}) * H^r_i(F~_{i-1})   (eq. 9)
    F_i      = M^b_i + M^r_i                                                 (eq. 10)

Indexing: the prose of Sec. 3.2 says the shortcuts into F_i come from F_{i-2} ... F_{i-N-1}, but eq. 4,
eq. 9 and eq. 17 sum over F_{i-1} ... F_{i-N}; we implement the equations, so the n = 1 shortcut runs
parallel to the backbone layer B_i, and the input F_0 is a shortcut source (k = min(i, N) in eq. 17).

Switches: no self-dilation -> F~_{i-1} = F_{i-1}; no backbone gating -> M^b_i = B_i(F~_{i-1}); no branch
gating -> the G^r / H^r factors are dropped; no shortcuts -> F_i = M^b_i; span 0 removes every branch.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from learner.models.dpnet_config import BranchConfig
from learner.models.edd import LayerRecord, ModuleStat

Shape = tuple[int, ...]
ModuleFactory = Callable[[Shape, Shape, int], nn.Module]  # (source shape, target shape, target index i)


def _per_sample(x: torch.Tensor) -> torch.Tensor:
    return x.detach().flatten(1).mean(dim=1)


class DPNetStack(nn.Module):
    """Backbone layers with DPNet branches.

    Submodules (absent ones are simply not created, so a span-0 ungated stack holds only ``backbone``):
        backbone[i-1]          B_i
        backbone_gates[i-1]    G^b_i
        dilations[j]           S_{j,0}  (feeds layer j+1)
        dilation_gates[j]      G^r_{j,0} (full variant)
        shortcuts["j_n"]       S_{j,n}  (F_j -> F_{j+n})
        shortcut_gates["j_n"]  G^r_{j,n} (full variant)
        layer_gates[i-1]       H^r_i     (lightweight variant)
    """

    def __init__(self, shapes: list[Shape], backbone: list[nn.Module], cfg: BranchConfig,
                 make_proc: ModuleFactory, make_gate: Callable[[Shape, Shape, int, float], nn.Module]) -> None:
        super().__init__()
        if len(shapes) != len(backbone) + 1:
            raise ValueError("need one shape per feature F_0..F_L")
        self.cfg, self.shapes = cfg, [tuple(s) for s in shapes]
        self.num_layers = len(backbone)
        self.backbone = nn.ModuleList(backbone)
        full, light = cfg.gating == "full", cfg.gating == "light"
        init = cfg.init
        L, N = self.num_layers, cfg.span
        self.backbone_gates = nn.ModuleList(
            [make_gate(shapes[i - 1], shapes[i], i, init.backbone_gate) for i in range(1, L + 1)]
            if cfg.backbone_gating else [])
        self.dilations = nn.ModuleList(
            [make_proc(shapes[j], shapes[j], j + 1) for j in range(L)] if cfg.has_self_dilation else [])
        self.dilation_gates = nn.ModuleList(
            [make_gate(shapes[j], shapes[j], j + 1, init.branch_gate) for j in range(L)]
            if cfg.has_self_dilation and cfg.branch_gating and full else [])
        pairs = [(j, n) for n in range(1, N + 1) for j in range(L) if j + n <= L] if cfg.has_shortcuts else []
        self.shortcuts = nn.ModuleDict({f"{j}_{n}": make_proc(shapes[j], shapes[j + n], j + n) for j, n in pairs})
        self.shortcut_gates = nn.ModuleDict(
            {f"{j}_{n}": make_gate(shapes[j], shapes[j + n], j + n, init.branch_gate) for j, n in pairs}
            if cfg.branch_gating and full else {})
        self.layer_gates = nn.ModuleList(
            [make_gate(shapes[i - 1], shapes[i], i, init.branch_gate) for i in range(1, L + 1)]
            if cfg.has_shortcuts and cfg.branch_gating and light else [])

    @property
    def out_shape(self) -> Shape:
        """Shape of F_L (without the batch dimension)."""
        return self.shapes[-1]

    def incoming(self, i: int) -> list[int]:
        """The offsets n of the shortcuts into F_i (sources F_{i-n}), in order n = 1..k."""
        return [n for n in range(1, min(i, self.cfg.span) + 1) if f"{i - n}_{n}" in self.shortcuts]

    def forward(self, x: torch.Tensor, records: list[LayerRecord] | None = None) -> torch.Tensor:
        """F_L for input F_0 = ``x``; appends one :class:`LayerRecord` per layer to ``records`` if given."""
        feats = [x]
        for i in range(1, self.num_layers + 1):
            prev = feats[i - 1]
            sd_stat = None
            if len(self.dilations):
                s0 = self.dilations[i - 1](prev)
                g0 = self.dilation_gates[i - 1](prev) if len(self.dilation_gates) else None
                tilde = prev + (s0 * g0 if g0 is not None else s0)
                if records is not None:
                    sd_stat = ModuleStat(None if g0 is None else _per_sample(g0), _per_sample(s0.abs()),
                                         self.dilations[i - 1].depth)
            else:
                tilde = prev
            b = self.backbone[i - 1](tilde)
            gb = self.backbone_gates[i - 1](tilde) if len(self.backbone_gates) else None
            out = b * gb if gb is not None else b
            light_gate = self.layer_gates[i - 1](tilde) if len(self.layer_gates) else None
            stats: list[ModuleStat] = []
            branch_sum = None
            for n in self.incoming(i):
                key = f"{i - n}_{n}"
                s = self.shortcuts[key](feats[i - n])
                g = self.shortcut_gates[key](feats[i - n]) if key in self.shortcut_gates else light_gate
                if self.cfg.gating == "light":
                    branch_sum = s if branch_sum is None else branch_sum + s
                else:
                    out = out + (s * g if g is not None else s)
                if records is not None:
                    stats.append(ModuleStat(None if g is None else _per_sample(g), _per_sample(s.abs()),
                                            self.shortcuts[key].depth))
            if branch_sum is not None:
                out = out + (branch_sum * light_gate if light_gate is not None else branch_sum)
            if records is not None:
                records.append(LayerRecord(
                    backbone=ModuleStat(None if gb is None else _per_sample(gb), _per_sample(b.abs()),
                                        self.backbone[i - 1].depth),
                    self_dilation=sd_stat, shortcuts=tuple(stats)))
            feats.append(out)
        return feats[-1]
