"""Effective decision depth and gate statistics, per task, from recorded DPNet forward passes.

Every ``every`` updates the learner runs its update forward with ``record=True``; this module turns
the record into metrics (``dpnet/<task>/edd``, ``dpnet/gates/layer<i>/{backbone,branch}``) and keeps a
bounded reservoir of per-sample EDD values per task for the report's boxplots (``edd.json``).
"""
from __future__ import annotations

import json
import os
import random
from collections import defaultdict
from typing import Any, Mapping, Optional, Sequence

import torch

from learner.models.edd import RECORD_KEY, effective_decision_depth


class DepthStats:
    """Per-task EDD means for metrics and a reservoir of samples for ``edd.json``."""

    def __init__(self, reservoir: int = 4000, seed: int = 0) -> None:
        self.reservoir = reservoir
        self.samples: dict[str, list[float]] = defaultdict(list)
        self.seen: dict[str, int] = defaultdict(int)
        self.latest: dict[str, float] = {}
        self._rng = random.Random(seed)

    def add(self, record: Mapping[str, Any], tasks: Sequence[str], steps_per_column: int) -> bool:
        """Fold one recorded forward over ``[steps_per_column, B]`` samples (column b has task ``tasks[b]``).

        Returns False (and records nothing) when the model recorded no DPNet layers (a plain network).
        """
        if RECORD_KEY not in record or not record[RECORD_KEY]:
            return False
        edd = effective_decision_depth(record).detach().float().reshape(steps_per_column, len(tasks))
        gates = _gate_means(record[RECORD_KEY])
        self.latest = {f"dpnet/gates/{k}": v for k, v in gates.items()}
        by_task: dict[str, list[torch.Tensor]] = defaultdict(list)
        for b, task in enumerate(tasks):
            by_task[task].append(edd[:, b])
        for task, cols in by_task.items():
            values = torch.cat(cols)
            self.latest[f"dpnet/{task}/edd"] = float(values.mean())
            for v in values.tolist():  # reservoir sampling keeps an unbiased sample of bounded size
                self.seen[task] += 1
                bucket = self.samples[task]
                if len(bucket) < self.reservoir:
                    bucket.append(v)
                else:
                    j = self._rng.randrange(self.seen[task])
                    if j < self.reservoir:
                        bucket[j] = v
        return True

    def write(self, run_dir: Optional[str]) -> None:
        """Write ``edd.json`` ({task: [per-sample EDD]}) if anything was recorded."""
        if run_dir and self.samples:
            with open(os.path.join(run_dir, "edd.json"), "w", encoding="utf-8") as f:
                json.dump({t: v for t, v in self.samples.items()}, f)

    def state_dict(self) -> dict[str, Any]:
        """For checkpoints."""
        return {"samples": dict(self.samples), "seen": dict(self.seen)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.samples = defaultdict(list, {k: list(v) for k, v in state.get("samples", {}).items()})
        self.seen = defaultdict(int, dict(state.get("seen", {})))


def _gate_means(layers: Sequence[Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for i, layer in enumerate(layers, start=1):
        if layer.backbone.gate is not None:
            out[f"layer{i}/backbone"] = float(layer.backbone.gate.mean())
        branch = [s.gate for s in layer.shortcuts if s.gate is not None]
        if layer.self_dilation is not None and layer.self_dilation.gate is not None:
            branch.append(layer.self_dilation.gate)
        if branch:
            out[f"layer{i}/branch"] = float(torch.stack([g.mean() for g in branch]).mean())
    return out
