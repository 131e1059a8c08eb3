"""What one EWC snapshot costs for the ten-task comparison's recurrent models, per Fisher estimator.

``benchmarks/compare.py``'s EWC arms take a snapshot at every task boundary (20 in a two-cycle run of ten
tasks): the diagonal Fisher over ``fisher_samples`` window steps (``learner.algo.fisher_seq``), each
window re-run from its stored core state. ``expected`` takes the gradient of every action's
log-probability at every step (T x A of them per window), ``sampled`` one sampled action's per step. This
builds the arms' networks exactly as the learner does (plain twin and DPNet, glyph-map + LSTM), feeds
windows of the run's shape (``fisher_samples / unroll_length`` windows of ``unroll_length`` steps; the
observation values do not change the cost) and measures process CPU seconds and wall seconds of one
snapshot per estimator, on one torch thread as the learner's default.

    python benchmarks/fisher_cost.py [--repeats 1]

Results: ``benchmarks/results/fisher_cost.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import torch
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import RESULTS, machine  # noqa: E402
from benchmarks.compare import DPNET_MODEL, PLAIN_MODEL, QUICK, arm_config, build_network, load_model_block  # noqa: E402


def arm_network(arm: str) -> tuple[Any, Any, Any]:
    """(network, run config, task-set info) of a comparison arm at its default models
    (:func:`benchmarks.compare.build_network`)."""
    with open(QUICK, encoding="utf-8") as f:
        base = yaml.safe_load(f)
    cfg = arm_config(base, arm, load_model_block(PLAIN_MODEL), load_model_block(DPNET_MODEL), 20_000, None,
                     "glyph-map", 1, 20_000, 20)
    return build_network(cfg)


def main() -> int:
    from learner.algo.fisher_seq import sequence_fisher

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--out", default=os.path.join(RESULTS, "fisher_cost.json"))
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    for arm, label in (("ewc", "plain twin"), ("dpnet", "DPNet")):
        model, rc, info = arm_network(arm)
        T = rc.actors.unroll_length
        n = max(1, rc.curriculum.regularizer.fisher_samples // T)
        windows = {"obs": torch.zeros((n, T, *info.obs_space.shape), dtype=torch.int16),
                   "starts": torch.zeros(n, T, dtype=torch.bool), "state": model.initial_state(n)}
        windows["starts"][:, 0] = True
        params = {k: v.detach() for k, v in model.named_parameters()}
        for est in ("expected", "sampled"):
            cpu, wall = [], []
            for _ in range(args.repeats):
                c0, w0 = time.process_time(), time.perf_counter()
                _, count = sequence_fisher(model, params, windows, estimator=est)
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
            row = {"model": label, "parameters": sum(v.numel() for v in params.values()), "estimator": est,
                   "windows": n, "steps": T, "states": count, "cpu_s": min(cpu), "wall_s": min(wall)}
            rows.append(row)
            print(f"{label:10s} {est:8s} {count} states in {n} windows: {row['cpu_s']:.1f} CPU-s, "
                  f"{row['wall_s']:.1f} s wall per snapshot", flush=True)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump({"machine": machine(), "date": time.strftime("%Y-%m-%d"), "rows": rows}, f, indent=1)
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
