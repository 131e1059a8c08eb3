"""Effective decision depth (EDD, Appendix F, eq. 16-18), per sample, from a recorded forward pass.

A DPNet forward with ``record=True`` stores, for every branched backbone layer i = 1..L, a
:class:`LayerRecord`: one :class:`ModuleStat` for the backbone module B_i, one for the self-dilation
branch feeding it (S_{i-1,0}, or None), and one per shortcut branch into F_i, ordered j = 1..k (source
F_{i-j}). Each stat holds the per-sample mean gate output (None when the module is not gated), the
per-sample mean absolute module output, and the module's depth.

The sweep (C_0 = 0), with ``cost(m) = depth(m) * (E[gate(m)] if m is gated else E[|m(x)|])``
(Appendix F: "if the module is gated, its EDD is the mean gate activation multiplied by the module's
depth; if not gated, ... the mean absolute activation"; eq. 16 multiplies that by the depth too)::

    C~b_i = C_{i-1} + cost(B_i) + cost(S_{i-1,0})                      (eq. 16; 0 without self-dilation)
    C~s_i = sum_{j=1..k} (cost(S_{i-j,j}) + C_{i-j})                    (eq. 17)
    C_i   = (C~b_i + C~s_i) / (k + 1)                                    (eq. 18)

where k is the number of shortcut branches into F_i (min(i, N), or 0 without shortcuts).

Mapping the two gating variants onto eq. 17 (written for the lightweight gate H^r_i):
* lightweight: every shortcut into F_i is gated by the same H^r_i, so cost(S_{i-j,j}) uses E[H^r_i];
  the self-dilation branch is ungated (eq. 8), so it costs E[|S_{i-1,0}|] * D (eq. 16 exactly).
* full: shortcut S_{i-j,j} has its own gate, so E[H^r_i] is replaced by E[G^r_{i-j,j}]; the
  self-dilation branch is gated by G^r_{i-1,0}, so it costs E[G^r_{i-1,0}] * D.
* with branch gating switched off the branches are ungated and cost E[|S|] * D; with backbone gating
  off, B_i costs E[|B_i(F~_{i-1})|] * 1.

Depths: a backbone layer (one linear layer, or one CNN block) has depth 1 (``D^b_i = 1``, Appendix F);
a processing module has depth = its number of linear or convolution layers. Eq. 16 writes the
self-dilation module of layer i as S_{i,0}; we use the branch that feeds layer i (S_{i-1,0} in eq. 3's
notation), which is what "its self-dilation auxiliary branch" means there. Only the branched layers
count: encoders and the CNN's unbranched MLP tail add the same constant to every sample and are left out.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import torch

RECORD_KEY = "dpnet"


@dataclass(frozen=True)
class ModuleStat:
    """What a forward pass recorded about one module, per sample.

    Attributes:
        gate: ``[N]`` mean output of the module's gate, or None if the module is not gated.
        abs_mean: ``[N]`` mean absolute output of the module (before gating).
        depth: number of layers of the module (1 for a backbone layer).
    """

    gate: torch.Tensor | None
    abs_mean: torch.Tensor
    depth: int

    def cost(self) -> torch.Tensor:
        """The module's EDD contribution: depth times mean gate, or times mean |output| if ungated."""
        use = self.gate if self.gate is not None else self.abs_mean
        return use * float(self.depth)


@dataclass(frozen=True)
class LayerRecord:
    """The modules that compute one branched feature F_i (see the module docstring)."""

    backbone: ModuleStat
    self_dilation: ModuleStat | None
    shortcuts: tuple[ModuleStat, ...]


def layer_records(record: Mapping[str, Any], key: str = RECORD_KEY) -> Sequence[LayerRecord]:
    """The per-layer records a DPNet forward stored under ``record[key]`` (actor network by default)."""
    if key not in record:
        raise KeyError(f"record has no {key!r} entry; run the model with record=True (got keys {sorted(record)})")
    return record[key]


def edd_from_layers(layers: Sequence[LayerRecord]) -> torch.Tensor:
    """EDD ``[N]`` of the last feature, by the bottom-up sweep of eq. 16-18."""
    if not layers:
        raise ValueError("no branched layers recorded")
    zero = torch.zeros_like(layers[0].backbone.abs_mean)
    depths = [zero]  # C_0 = 0
    for i, layer in enumerate(layers, start=1):
        base = depths[i - 1] + layer.backbone.cost()
        if layer.self_dilation is not None:
            base = base + layer.self_dilation.cost()
        skip = zero
        for j, shortcut in enumerate(layer.shortcuts, start=1):
            skip = skip + shortcut.cost() + depths[i - j]
        depths.append((base + skip) / (len(layer.shortcuts) + 1))
    return depths[-1]


def effective_decision_depth(record: Mapping[str, Any], key: str = RECORD_KEY) -> torch.Tensor:
    """Per-sample effective decision depth ``[N]`` of the policy network from a ``record=True`` forward.

    Why: Sec. 4.2 compares the depth DPNet chooses on different tasks; the learner logs its mean per
    task. ``key="dpnet_critic"`` gives the critic's (separate-trunk models only).
    """
    return edd_from_layers(layer_records(record, key))


def edd_by_task(edd: torch.Tensor, task_ids: torch.Tensor) -> dict[int, float]:
    """Mean EDD per task id, for logging: ``{task_id: mean over the samples of that task}``."""
    edd, task_ids = edd.reshape(-1).detach(), task_ids.reshape(-1)
    if edd.shape != task_ids.shape:
        raise ValueError(f"edd and task_ids differ in size: {tuple(edd.shape)} vs {tuple(task_ids.shape)}")
    return {int(t): float(edd[task_ids == t].mean()) for t in torch.unique(task_ids).tolist()}
